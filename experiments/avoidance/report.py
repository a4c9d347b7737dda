"""The settling report: per condition (a run, or each point of a sweep) what the final
evaluation says, with intervals, and realistic vs idealized sonar as effect sizes (the library
of ``python -m experiments.report``).

Per condition, over its seeds: the fraction **learned at the end** (final evaluation, mean
action, test world; 95 % Wilson interval) and with sampled actions; the fraction whose periodic
checks ended in a **lasting** pass (every check from some trial on met the criterion) and the
quartiles of that trial count, when the run made checks; the final evaluation's speed and
collisions per 100 m (median and quartiles over seeds, mean action, test world); the hand-coded
wanderer under the same protocol (same episodes); the fractions diverged and trapped (a run of
>= 20 trials of at most two steps), each with a Wilson interval; units used; and the training
records' speed and collisions per 100 m over the last 10 % of trials.

Realistic vs idealized, for conditions that differ only in the sonar (same seeds, trials and
other grid values): the difference of the learned-at-end fractions with a bootstrap interval,
the probability that a seed of the realistic condition has fewer collisions per 100 m than one
of the idealized condition (with its interval; 0.5 = no difference), a Mann-Whitney test on
collisions per 100 m, and the seeds per condition a two-sided test at 5 % would need for 80 %
power to detect the observed difference in the learned fraction.
"""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np

from dcsjax.stats import (
    difference_ci,
    mann_whitney,
    probability_of_improvement,
    seeds_needed,
    wilson_interval,
)
from experiments.avoidance.compare import markdown_table
from experiments.avoidance.results import load

TRAPPED_RUN = 20  # trials of <= 2 steps in a row (summary.trapped_runs)
BOOT_SEED = 20261215


def conditions(path: Path) -> list[tuple[dict, object]]:
    """``[(label, dataset with dims (seed, …))]``: one entry for a run, one per grid point for
    a sweep (its grid coordinates in the label)."""
    ds = load(path)
    cfg = json.loads(ds.attrs["config"])
    base = {"run": Path(path).name, "sonar": cfg["sim"]["sonar"]}
    base["progress"] = cfg["reward"]["progress"]
    grid = [d for d in ds["learned_at_end"].dims if d != "seed"]
    out = []
    for values in itertools.product(*(ds[d].values.tolist() for d in grid)):
        sel = dict(zip(grid, values))
        out.append(({**base, **sel}, ds.sel(sel) if sel else ds))
    return out


def _frac(x: np.ndarray) -> dict:
    x = np.asarray(x, bool)
    lo, hi = wilson_interval(int(x.sum()), x.size)
    return {"k": int(x.sum()), "n": int(x.size), "fraction": float(x.mean()), "wilson95": [lo, hi]}


def _q(x: np.ndarray) -> list[float] | None:
    x = np.asarray(x, np.float64)
    x = x[np.isfinite(x)]
    return np.percentile(x, [25, 50, 75]).tolist() if x.size else None


def row(label: dict, ds) -> dict:
    """The statistics of one condition (see the module docstring)."""
    fs = ds["final_speed"]
    fc = ds["final_collisions_per_100m"]
    n_trials = ds.sizes["trial"]
    last = slice(n_trials - max(1, n_trials // 10), n_trials)
    dist = np.nansum(ds["distance"].values[:, last], axis=1)
    coll = np.nansum(ds["collided"].values[:, last], axis=1)
    steps = np.nansum(ds["steps"].values[:, last], axis=1)
    speed_w = np.nansum((ds["speed"] * ds["steps"]).values[:, last], axis=1)
    out = {
        **label,
        "seeds": int(ds.sizes["seed"]),
        "trials": int(n_trials),
        "learned_at_end": _frac(ds["learned_at_end"].values),
        "learned_sampled": _frac(ds["final_meets"].sel(condition="test_sample").values),
        "speed": _q(fs.sel(condition="test_mean").values),
        "collisions_per_100m": _q(fc.sel(condition="test_mean").values),
        "wanderer": {
            "speed": _q(fs.sel(condition="wanderer_test").values),
            "collisions_per_100m": _q(fc.sel(condition="wanderer_test").values),
            "meets": _frac(ds["final_meets"].sel(condition="wanderer_test").values),
        },
        "diverged": _frac(ds["diverged"].values),
        "trapped": _frac(ds["max_trapped_run"].values >= TRAPPED_RUN),
        "units": _q(ds["final_units"].values),
        "train_last10": {
            "speed": _q(speed_w / np.maximum(steps, 1.0)),
            "collisions_per_100m": _q(100.0 * coll / np.maximum(dist, 1.0)),
        },
    }
    if "trials_to_lasting_check" in ds:
        t = ds["trials_to_lasting_check"].values
        out["lasting"] = _frac(t >= 0)
        out["trials_to_lasting_check"] = _q(np.where(t >= 0, t, np.nan))
    return out


def effect(a: tuple[dict, object], b: tuple[dict, object]) -> dict:
    """Condition ``a`` vs ``b`` (e.g. realistic vs idealized sonar), see the module docstring."""
    (la, da), (lb, db) = a, b
    xa = da["learned_at_end"].values.astype(np.float64)
    xb = db["learned_at_end"].values.astype(np.float64)
    diff = difference_ci(xa, xb, statistic="mean", seed=BOOT_SEED)
    ca = da["final_collisions_per_100m"].sel(condition="test_mean").values
    cb = db["final_collisions_per_100m"].sel(condition="test_mean").values
    fewer = probability_of_improvement(-ca, -cb, seed=BOOT_SEED)
    mw = mann_whitney(ca, cb)
    pa, pb = float(xa.mean()), float(xb.mean())
    need = seeds_needed(test="proportions", p1=pa, p2=pb) if 0 < abs(pa - pb) else None
    return {
        "a": la,
        "b": lb,
        "learned_difference": [float(diff.value), float(diff.low), float(diff.high)],
        "p_fewer_collisions": [float(fewer.value), float(fewer.low), float(fewer.high)],
        "mann_whitney_p": float(mw.pvalue),
        "seeds_needed_for_learned": need,
    }


def pairs(conds: list[tuple[dict, object]], dim: str = "sonar", a="realistic", b="ideal"):
    """Conditions that differ only in ``dim`` (``a`` vs ``b``), with the same seeds and trials."""

    def key(label, ds):
        rest = {k: v for k, v in label.items() if k not in ("run", dim)}
        return json.dumps([rest, ds.sizes["seed"], ds.sizes["trial"]], sort_keys=True)

    by = {}
    for label, ds in conds:
        by.setdefault(key(label, ds), {})[label[dim]] = (label, ds)
    return [(g[a], g[b]) for g in by.values() if a in g and b in g]


def _pct(f: dict) -> str:
    """``12 % [8, 17]``; one decimal below 10 % (1 of 256 seeds is 0.4 %, not 0 %)."""
    lo, hi = f["wilson95"]
    nd = 1 if 0 < f["fraction"] < 0.1 or 0 < hi < 0.1 else 0
    return f"{100 * f['fraction']:.{nd}f} % [{100 * lo:.{nd}f}, {100 * hi:.{nd}f}]"


def _med(q, fmt="{:.2f}") -> str:
    return "—" if q is None else (fmt + " [" + fmt + ", " + fmt + "]").format(q[1], q[0], q[2])


def markdown(rows: list[dict], effects: list[dict]) -> str:
    head = [
        "condition",
        "seeds × trials",
        "learned at end (mean action)",
        "sampled actions",
        "lasting check; trials to it (q25/median/q75)",
        "speed m/s, median [IQR]",
        "collisions / 100 m, median [IQR]",
        "wanderer: speed, collisions / 100 m",
        "diverged",
        "trapped",
        "units",
        "training, last 10 %: speed, collisions / 100 m",
    ]
    body = []
    for r in rows:
        name = f"{r['run']}: {r['sonar']}, progress {r['progress']:g}"
        if "lasting" in r:
            q = r["trials_to_lasting_check"]
            tq = "—" if q is None else "/".join(f"{x:.0f}" for x in q)
            lasting = f"{_pct(r['lasting'])}; {tq}"
        else:
            lasting = "—"
        w = r["wanderer"]
        t = r["train_last10"]
        body.append(
            [
                name,
                f"{r['seeds']} × {r['trials']}",
                _pct(r["learned_at_end"]),
                _pct(r["learned_sampled"]),
                lasting,
                _med(r["speed"]),
                _med(r["collisions_per_100m"], "{:.1f}"),
                f"{w['speed'][1]:.2f}, {w['collisions_per_100m'][1]:.1f}",
                _pct(r["diverged"]),
                _pct(r["trapped"]),
                f"{r['units'][1]:.0f}",
                f"{t['speed'][1]:.2f}, {t['collisions_per_100m'][1]:.1f}",
            ]
        )
    text = markdown_table(head, body)
    if effects:
        lines = []
        for e in effects:
            d, p = e["learned_difference"], e["p_fewer_collisions"]
            lines.append(
                [
                    f"{e['a']['run']} vs {e['b']['run']}, progress {e['a']['progress']:g}",
                    f"{100 * d[0]:+.0f} points [{100 * d[1]:+.0f}, {100 * d[2]:+.0f}]",
                    f"{p[0]:.2f} [{p[1]:.2f}, {p[2]:.2f}]",
                    f"{e['mann_whitney_p']:.2g}",
                    "—"
                    if e["seeds_needed_for_learned"] is None
                    else str(e["seeds_needed_for_learned"]),
                ]
            )
        text += "\n\n" + markdown_table(
            [
                "realistic vs idealized",
                "learned at end: difference (95 % bootstrap)",
                "P(fewer collisions / 100 m)",
                "Mann-Whitney p",
                "seeds per condition for 80 % power",
            ],
            lines,
        )
    return text


def report(paths: list[Path]) -> tuple[str, dict]:
    """The Markdown report and its JSON record for the runs and sweeps in ``paths``."""
    conds = [c for p in paths for c in conditions(Path(p))]
    rows = [row(label, ds) for label, ds in conds]
    effects = [effect(a, b) for a, b in pairs(conds)]
    return markdown(rows, effects), {"conditions": rows, "realistic_vs_ideal": effects}
