"""The settling report of finished runs and sweeps: one row per condition (a run, or each grid
point of a sweep) from the final evaluation, and realistic vs idealized sonar as effect sizes
(:mod:`experiments.report`).

    python -m experiments.report runs/p256r runs/p256i runs/sw96 --json runs/report.json
    python -m experiments.report runs/prior_rules runs/prior_pre --versus runs/best128r
    python -m experiments.report runs/g96 --checks 10   # and the periodic checks
    python -m experiments.report runs/g96 --interim     # a sweep still running
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from dcsjax.results import ResultsError
from dcsjax.validation import ConfigError, check_int, check_real
from experiments.report import (
    GOAL_COLLISIONS,
    GOAL_SPEED,
    interim,
    interim_markdown,
    report,
)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m experiments.report",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("runs", nargs="+", type=Path, help="results directories (runs or sweeps)")
    ap.add_argument("--json", type=Path, help="also write the numbers as JSON here")
    ap.add_argument(
        "--versus",
        type=Path,
        help="a reference run (e.g. learning from scratch): every condition is compared with it",
    )
    ap.add_argument(
        "--goal-speed",
        type=float,
        default=GOAL_SPEED,
        help=f"m/s a useful policy drives at least (default {GOAL_SPEED})",
    )
    ap.add_argument(
        "--goal-collisions",
        type=float,
        default=GOAL_COLLISIONS,
        help=f"collisions per 100 m a useful policy has at most (default {GOAL_COLLISIONS})",
    )
    ap.add_argument(
        "--checks",
        type=int,
        default=0,
        metavar="N",
        help="also print up to N periodic checks per condition (evenly spaced from the first "
        "to the last; default 0: none)",
    )
    ap.add_argument(
        "--interim",
        action="store_true",
        help="report runs and sweeps that have not finished (still running, or stopped to be "
        "resumed) from their checkpoints: trials done and the periodic checks so far "
        "(up to --checks of them per condition, 10 if not given)",
    )
    args = ap.parse_args(argv)
    try:
        check_real("--goal-speed", args.goal_speed, lo=0.0, hi=10.0)
        check_real("--goal-collisions", args.goal_collisions, lo=0.0, hi=1e6)
        check_int("--checks", args.checks, lo=0, hi=100_000)
        if args.interim:
            if args.versus is not None:
                raise ConfigError("--versus compares final evaluations: not with --interim")
            rows = [r for p in args.runs for r in interim(p, args.goal_speed, args.goal_collisions)]
            text, record = interim_markdown(rows, args.checks or 10), {"interim": rows}
        else:
            text, record = report(
                args.runs, args.versus, args.goal_speed, args.goal_collisions, args.checks
            )
    except (ConfigError, ResultsError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyError as e:
        print(
            f"error: a run has no {e.args[0]!r}: the report needs the final evaluation "
            "(evaluation.episodes > 0)",
            file=sys.stderr,
        )
        return 2
    print(text)
    if args.json:
        args.json.write_text(json.dumps(record, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
