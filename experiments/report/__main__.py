"""The settling report of finished runs and sweeps: one row per condition (a run, or each grid
point of a sweep) from the final evaluation, and realistic vs idealized sonar as effect sizes
(:mod:`experiments.report`).

    python -m experiments.report runs/p256r runs/p256i runs/sw96 --json runs/report.json
    python -m experiments.report runs/prior_rules runs/prior_pre --versus runs/best128r
    python -m experiments.report runs/g96 --checks 10   # and the periodic checks
    python -m experiments.report runs/dcs32 runs/ppo32 --curves runs/curves.png
    python -m experiments.report runs/g96 --interim     # a sweep still running
    python -m experiments.report runs/best128r --archive best128r --use confirmation \
        --what "the best setting, realistic sonar"      # results/best128r/ and the ledger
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
    LASTING_CHECKS,
    interim,
    interim_markdown,
    report,
)
from experiments.report.archive import USES, archive_run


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
        "--profiles",
        type=Path,
        metavar="PNG",
        help="also draw the conditions' threshold profiles (the fraction useful over the speed "
        "and the collision threshold) into this file",
    )
    ap.add_argument(
        "--curves",
        type=Path,
        metavar="PNG",
        help="also draw the conditions' learning curves against env steps (the fraction of "
        "seeds passing the periodic check, the training collisions so far) into this file",
    )
    ap.add_argument(
        "--lasting-checks",
        type=int,
        default=LASTING_CHECKS,
        metavar="K",
        help="a lasting pass: the last K periodic checks or more all meet the criterion "
        f"(default {LASTING_CHECKS})",
    )
    ap.add_argument(
        "--interim",
        action="store_true",
        help="report runs and sweeps that have not finished (still running, or stopped to be "
        "resumed) from their checkpoints: trials done and the periodic checks so far "
        "(up to --checks of them per condition, 10 if not given)",
    )
    ap.add_argument(
        "--archive",
        metavar="NAME",
        help="store the run's record in ARCHIVE/NAME/ (its config.json and summary.json, this "
        "report's JSON) and enter it in ARCHIVE/ledger.json (one run; needs --use and --what)",
    )
    ap.add_argument("--use", choices=list(USES), help="the run's use, for the ledger")
    ap.add_argument("--what", help="what the run is, in a line, for the ledger")
    ap.add_argument(
        "--archive-dir",
        type=Path,
        default=Path("results"),
        metavar="ARCHIVE",
        help="the archive (default results/)",
    )
    args = ap.parse_args(argv)
    try:
        if args.archive is not None:
            if len(args.runs) != 1 or args.interim:
                raise ConfigError("--archive stores one finished run: give one, without --interim")
            if not args.use or not args.what:
                raise ConfigError("--archive needs --use and --what (the ledger's entry)")
        check_real("--goal-speed", args.goal_speed, lo=0.0, hi=10.0)
        check_real("--goal-collisions", args.goal_collisions, lo=0.0, hi=1e6)
        check_int("--checks", args.checks, lo=0, hi=100_000)
        check_int("--lasting-checks", args.lasting_checks, lo=1, hi=100_000)
        if args.interim:
            if args.versus is not None:
                raise ConfigError("--versus compares final evaluations: not with --interim")
            rows = [r for p in args.runs for r in interim(p, args.goal_speed, args.goal_collisions)]
            text, record = interim_markdown(rows, args.checks or 10), {"interim": rows}
        else:
            text, record = report(
                args.runs,
                args.versus,
                args.goal_speed,
                args.goal_collisions,
                args.checks,
                args.lasting_checks,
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
    if args.profiles is not None and record.get("conditions"):
        from experiments.report.drawing import write_profiles

        print(f"threshold profiles: {write_profiles(record['conditions'], args.profiles)}")
    if args.curves is not None and record.get("conditions"):
        from experiments.report.drawing import write_curves

        print(f"learning curves: {write_curves(record['conditions'], args.curves)}")
    if args.archive is not None:
        try:
            warnings = archive_run(
                args.runs[0],
                args.archive,
                record,
                use=args.use,
                what=args.what,
                archive=args.archive_dir,
            )
        except ConfigError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        for w in warnings:
            print(w, file=sys.stderr)
        where = args.archive_dir
        print(f"archived in {where / args.archive}/ and {where / 'ledger.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
