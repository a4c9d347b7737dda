"""Compare avoidance runs: a Markdown table of the seed statistics, and a realistic-vs-idealized
test when two runs are given (:mod:`experiments.avoidance.compare`).

    python -m experiments.summarize_runs runs/r64_realistic runs/r64_ideal
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from dcsjax.validation import ConfigError
from experiments.avoidance.compare import compare, stats_of, table


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m experiments.summarize_runs",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("runs", nargs="+", type=Path, help="results directories")
    args = ap.parse_args(argv)
    try:
        rows = [stats_of(p) for p in args.runs]
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(table(rows))
    if len(rows) == 2:
        print()
        print(compare(rows[0], rows[1]))
    print()
    print("commits: " + ", ".join(f"{r['name']} {r['commit']}" for r in rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
