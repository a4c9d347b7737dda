"""Comparing runs of the experiment: the seed statistics of each run as a Markdown table, and
a two-run comparison when two runs are given (realistic vs idealized, say).

    python -m experiments.report.compare runs/r64_realistic runs/r64_ideal

(also the console script ``dcsjax-summarize``). Per run: seeds and trials, the fraction of
seeds that learned (final evaluation) and that ever met the criterion, each with a 95 % Wilson
interval, the quartiles of trials-to-criterion (over seeds that met it), the fraction diverged,
units used, seeds trapped (a run of >= 20 one- or two-step trials), the final evaluation's
median speed and collisions per 100 m, the collision rate over the last 10 % of trials, and the
wall time. With two runs: the difference of the ever-met fractions (with a normal-approximation
95 % interval) and a Mann-Whitney U test (:func:`dcsjax.stats.mann_whitney`) on
trials-to-criterion (seeds that never met it count as the run's trial budget, i.e. censored at
the end).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from dcsjax.stats import mann_whitney, wilson_interval
from dcsjax.validation import ConfigError
from experiments.avoidance.datasets import load
from experiments.avoidance.summary import markdown_table
from experiments.report.tables import TRAPPED_RUN


def _final(x: np.ndarray) -> np.ndarray:
    """Each seed's last evaluation (its evaluations end when its trials do; NaN after)."""
    ok = np.isfinite(x)
    last = np.where(ok.any(1), x.shape[1] - 1 - ok[:, ::-1].argmax(1), 0)
    return x[np.arange(x.shape[0]), last]


def _final_median(ds, name: str) -> float:
    """The median over seeds of the last per-chunk evaluation; NaN for a run without them
    (``run.eval_steps = 0``)."""
    return float(np.median(_final(ds[name].values))) if name in ds else float("nan")


def stats_of(path: Path) -> dict:
    """The seed statistics of the run in ``path`` (see the module docstring)."""
    path = Path(path)
    ds = load(path)
    cfg = json.loads(ds.attrs["config"])
    n = ds.sizes["seed"]
    trials = ds.sizes["trial"]
    summary = json.loads((path / "summary.json").read_text())
    learned = ds.learned.values.astype(bool)
    ttc = ds.trials_to_criterion.values
    ever = ttc >= 0
    div = ds.diverged.values.astype(bool)
    last = max(1, trials // 10)
    coll_last = np.nanmean(ds.collided.values[:, -last:], axis=1)
    return {
        "name": path.name,
        "sonar": cfg["sim"]["sonar"],
        "seeds": n,
        "trials": trials,
        "learned": (learned.mean(), wilson_interval(int(learned.sum()), n)),
        "ever": (ever.mean(), wilson_interval(int(ever.sum()), n)),
        "ttc_quartiles": np.percentile(ttc[ever], [25, 50, 75]) if ever.any() else None,
        "ttc_censored": np.where(ever, ttc, trials),
        "diverged": (div.mean(), wilson_interval(int(div.sum()), n)),
        "units": (float(np.median(ds.final_units.values)), int(ds.final_units.values.max())),
        "trapped": int((ds.max_trapped_run.values >= TRAPPED_RUN).sum()),
        "speed": _final_median(ds, "eval_speed"),
        "coll100": _final_median(ds, "eval_collisions_per_100m"),
        "coll_last": float(np.median(coll_last)),
        "train_speed_first_last": (
            float(np.nanmedian(np.nanmean(ds.speed.values[:, :last], axis=1))),
            float(np.nanmedian(np.nanmean(ds.speed.values[:, -last:], axis=1))),
        ),
        "wall": summary["wall_seconds"],
        "commit": ds.attrs.get("git_commit", "?"),
    }


def _pct(v):
    p, (lo, hi) = v
    return f"{100 * p:.0f} % [{100 * lo:.0f}, {100 * hi:.0f}]"


def table(rows: list[dict]) -> str:
    """The Markdown table of :func:`stats_of`'s rows, one line per run."""
    head = [
        "run",
        "sonar",
        "seeds × trials",
        "learned (final eval)",
        "ever met criterion",
        "trials to criterion (q25/median/q75)",
        "diverged",
        "units (median/max)",
        "trapped seeds",
        "final eval: speed, collisions/100 m",
        "collision rate, last 10 % of trials",
        "training speed first → last 10 %",
        "wall time",
    ]
    body = []
    for r in rows:
        s0, s1 = r["train_speed_first_last"]
        q = r["ttc_quartiles"]
        qs = "—" if q is None else "/".join(f"{x:.0f}" for x in q)
        body.append(
            [
                r["name"],
                r["sonar"],
                f"{r['seeds']} × {r['trials']}",
                _pct(r["learned"]),
                _pct(r["ever"]),
                qs,
                _pct(r["diverged"]),
                f"{r['units'][0]:.0f}/{r['units'][1]}",
                str(r["trapped"]),
                "—" if np.isnan(r["speed"]) else f"{r['speed']:.2f} m/s, {r['coll100']:.1f}",
                f"{r['coll_last']:.3f}",
                f"{s0:.2f} → {s1:.2f} m/s",
                f"{r['wall'] / 60:.1f} min",
            ]
        )
    return markdown_table(head, body)


def compare(a: dict, b: dict) -> str:
    """Run ``a`` vs run ``b`` (rows of :func:`stats_of`) in one line (see the module
    docstring)."""
    u = mann_whitney(a["ttc_censored"], b["ttc_censored"])
    pa, pb = a["ever"][0], b["ever"][0]
    se = np.sqrt(pa * (1 - pa) / a["seeds"] + pb * (1 - pb) / b["seeds"])
    return (
        f"{a['name']} vs {b['name']}: ever-met fraction {100 * pa:.0f} % vs {100 * pb:.0f} % "
        f"(difference {100 * (pa - pb):+.0f} points, 95 % CI ±{196 * se:.0f}); trials to "
        f"criterion (never = {a['trials']}) median {np.median(a['ttc_censored']):.0f} vs "
        f"{np.median(b['ttc_censored']):.0f}, Mann-Whitney U = {u.statistic:.0f}, "
        f"p = {u.pvalue:.3g}"
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m experiments.report.compare",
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
