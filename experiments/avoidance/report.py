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

**Useful at the end** (the science issue's goal, stricter than the criterion): the mean-action
controller drives at least ``goal_speed`` (0.2 m/s) with at most ``goal_collisions`` (5)
collisions per 100 m in the test world on the final evaluation; *and lasting*: useful at the
end and its periodic checks ended in a lasting pass.

**The cost of learning** (what a real robot pays): per seed, the training collisions over the
whole run, and until its first passing check (seeds that never passed one are counted over the
whole run and reported as censored).

**Against a reference condition** (``versus``, e.g. learning from scratch vs starting from
prior knowledge; only conditions with the reference's seeds and trials): the differences of the
learned-at-end and useful fractions with bootstrap intervals, the median difference of the
whole run's collisions with its interval, the probability that a seed of the condition pays
fewer collisions than one of the reference, and a Mann-Whitney test.

**The periodic checks** (when the run made them): per check, over the seeds still training at
it, the median trial count, the fractions meeting the criterion and useful (the goal above, on
the check's episodes) with Wilson intervals, and the median and quartiles of speed and
collisions per 100 m; ``python -m experiments.report --checks N`` prints up to ``N`` of them per
condition (evenly spaced from the first to the last), the JSON record holds them all.

Realistic vs idealized, for conditions that differ only in the sonar (same seeds, trials and
other grid values): the differences of the learned-at-end and useful-at-end fractions and of
the median speed and collisions per 100 m (mean action, test world), each with a bootstrap
interval, the probability that a seed of the realistic condition has fewer collisions per
100 m than one of the idealized condition (with its interval; 0.5 = no difference), a
Mann-Whitney test on collisions per 100 m, and the seeds per condition a two-sided test at 5 %
would need for 80 % power to detect the observed difference in the learned and in the useful
fraction.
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
from dcsjax.validation import ConfigError
from experiments.avoidance.compare import markdown_table
from experiments.avoidance.results import load
from experiments.avoidance.streams import SEEDS

TRAPPED_RUN = 20  # trials of <= 2 steps in a row (summary.trapped_runs)
# the science issue's goal: a useful policy, faster than the criterion's 0.1 m/s
GOAL_SPEED = 0.2  # m/s, mean action, test world, final evaluation
GOAL_COLLISIONS = 5.0  # per 100 m
BOOT_SEED = SEEDS["bootstrap"]


def conditions(path: Path) -> list[tuple[dict, object]]:
    """``[(label, dataset with dims (seed, …))]``: one entry for a run, one per grid point for
    a sweep (its grid coordinates in the label)."""
    ds = load(path)
    base = _label(Path(path).name, json.loads(ds.attrs["config"]))
    grid = [d for d in ds["learned_at_end"].dims if d != "seed"]
    out = []
    for values in itertools.product(*(ds[d].values.tolist() for d in grid)):
        sel = dict(zip(grid, values))
        out.append(({**base, **sel}, ds.sel(sel) if sel else ds))
    return out


def _label(run: str, cfg: dict) -> dict:
    """A condition's label before its grid values: the run's name, sonar, progress, init."""
    return {
        "run": run,
        "sonar": cfg["sim"]["sonar"],
        "progress": cfg["reward"]["progress"],
        "init": cfg["controller"].get("init", "eq16"),
    }


def interim(
    path: Path, goal_speed: float = GOAL_SPEED, goal_collisions: float = GOAL_COLLISIONS
) -> list[dict]:
    """Per condition of a run or sweep that has not finished (still running, or stopped to be
    resumed), from its ``config.json`` and its checkpoints: the trials done so far (min,
    median, max over seeds), the last chunk, and the periodic checks so far
    (:func:`check_progress`; ``evaluation.check_episodes`` > 0). The final evaluation comes
    only with the results; a sweep split into programs run one after the other has checks
    only for the programs that have started."""
    import xarray as xr

    from dcsjax.results import ResultsError, load_meta, pad_last_axis, read_json_object
    from experiments.avoidance.config import with_defaults
    from experiments.avoidance.grid import Axis, grid_configs
    from experiments.avoidance.summary import check_table, eval_table

    path = Path(path)
    if not (path / "config.json").exists():
        raise ResultsError(f"{path} holds no config.json: not a run or sweep directory")
    rec = read_json_object(path / "config.json", "a run's configuration")
    base = with_defaults(rec["config"])  # an older run's: the keys added since at their defaults
    trials = int(base["run"]["trials"])
    sweep = rec.get("sweep")
    if sweep is None:
        cfgs, names = [(base, {})], ["checkpoint"]
    else:
        # the sweep's own grid: the same configurations, in the same order, as it ran
        axes = [
            Axis(a["name"], *a["key"].split("."), values=tuple(a["values"])) for a in sweep["axes"]
        ]
        grid = grid_configs(base, axes)
        cfgs = [
            (grid[g], {a.name: grid[g][a.section][a.key] for a in axes}) for g in sweep["points"]
        ]
        # one program: "checkpoint"; several: "checkpoint-<k>", in program order
        names = sorted(
            (f.stem for f in path.glob("checkpoint*.json")),
            key=lambda n: int(n.rsplit("-", 1)[1]) if "-" in n else -1,
        )
    metas = [load_meta(path / n) for n in names if (path / f"{n}.json").exists()]
    if not metas:
        raise ResultsError(f"{path} holds no checkpoint yet")
    # the programs cover the runs in order (point-major, seed-minor); a program not started
    # yet has no checkpoint
    tables, done, chunks = [], [], []
    for m in metas:
        n = len(m["evals"][0]["trials"]) if m["evals"] else 0
        if n == 0:
            continue
        at, keep, _ = eval_table(m["evals"], n, trials)
        tables.append(check_table(m["evals"], at, keep))
        done.append(at[:, -1])
        chunks.append(int(m["chunk"]))
    if not tables:
        raise ResultsError(f"{path}: its checkpoints hold no evaluation yet")
    width = max(t["check_trials"].shape[1] for t in tables)
    table = {k: np.concatenate([pad_last_axis(t[k], width) for t in tables]) for k in tables[0]}
    done = np.concatenate(done)
    seeds = int(base["run"]["seeds"])
    out = []
    for g, (cfg, point) in enumerate(cfgs):
        rows = slice(g * seeds, (g + 1) * seeds)
        if rows.start >= done.size:
            break
        label = {**_label(path.name, cfg), **point}
        ds = xr.Dataset({k: (("seed", "check"), x[rows]) for k, x in table.items()})
        out.append(
            {
                **label,
                "label": dict(label),
                "seeds": int(ds.sizes["seed"]),
                "trials": trials,
                "trials_done": np.percentile(done[rows], [0, 50, 100]).tolist(),
                "chunk": max(chunks),
                "checks": check_progress(ds, goal_speed, goal_collisions),
            }
        )
    return out


def _est(e) -> list[float]:
    """``[value, low, high]`` of a :class:`dcsjax.stats` estimate with its interval."""
    return [float(e.value), float(e.low), float(e.high)]


def _frac(x: np.ndarray) -> dict:
    x = np.asarray(x, bool)
    lo, hi = wilson_interval(int(x.sum()), x.size)
    return {"k": int(x.sum()), "n": int(x.size), "fraction": float(x.mean()), "wilson95": [lo, hi]}


def _q(x: np.ndarray) -> list[float] | None:
    x = np.asarray(x, np.float64)
    x = x[np.isfinite(x)]
    return np.percentile(x, [25, 50, 75]).tolist() if x.size else None


def useful(ds, goal_speed: float = GOAL_SPEED, goal_collisions: float = GOAL_COLLISIONS):
    """Per seed: the final mean-action controller is useful in the test world (see the module
    docstring)."""
    sp = ds["final_speed"].sel(condition="test_mean").values
    c = ds["final_collisions_per_100m"].sel(condition="test_mean").values
    return (sp >= goal_speed) & (c <= goal_collisions)


def collision_cost(ds) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per seed: training collisions over the whole run, until the first passing check (the
    whole run where none passed) and whether one passed."""
    coll = np.nan_to_num(ds["collided"].values.astype(np.float64))
    total = coll.sum(axis=1)
    if "trials_to_first_check" not in ds:
        return total, total, np.zeros(total.shape, bool)
    t = ds["trials_to_first_check"].values
    passed = t >= 0
    upto = np.arange(coll.shape[1])[None, :] < np.where(passed, t, coll.shape[1])[:, None]
    return total, (coll * upto).sum(axis=1), passed


def row(
    label: dict, ds, goal_speed: float = GOAL_SPEED, goal_collisions: float = GOAL_COLLISIONS
) -> dict:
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
        "label": dict(label),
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
    good = useful(ds, goal_speed, goal_collisions)
    out["goal"] = {"speed": goal_speed, "collisions_per_100m": goal_collisions}
    out["useful_at_end"] = _frac(good)
    total, upto, passed = collision_cost(ds)
    out["collisions_total"] = _q(total)
    out["collisions_to_first_check"] = _q(upto[passed]) if passed.any() else None
    out["first_check_passed"] = _frac(passed)
    if "trials_to_lasting_check" in ds:
        t = ds["trials_to_lasting_check"].values
        out["lasting"] = _frac(t >= 0)
        out["trials_to_lasting_check"] = _q(np.where(t >= 0, t, np.nan))
        out["useful_and_lasting"] = _frac(good & (t >= 0))
    if "check_trials" in ds:
        out["checks"] = check_progress(ds, goal_speed, goal_collisions)
    return out


def check_progress(
    ds, goal_speed: float = GOAL_SPEED, goal_collisions: float = GOAL_COLLISIONS
) -> list[dict]:
    """Per periodic check, over the seeds still training at it (``check_trials`` >= 0): the
    median trial count, the fractions meeting the criterion and useful, speed and collisions
    per 100 m (see the module docstring)."""
    at = ds["check_trials"].values
    out = []
    for j in range(at.shape[1]):
        kept = at[:, j] >= 0
        if not kept.any():
            continue
        sp = ds["check_speed"].values[kept, j]
        c = ds["check_collisions_per_100m"].values[kept, j]
        out.append(
            {
                "check": j,
                "trials_median": float(np.median(at[kept, j])),
                "meets": _frac(ds["check_meets"].values[kept, j]),
                "useful": _frac((sp >= goal_speed) & (c <= goal_collisions)),
                "speed": _q(sp),
                "collisions_per_100m": _q(c),
            }
        )
    return out


def effect(
    a: tuple[dict, object],
    b: tuple[dict, object],
    goal_speed: float = GOAL_SPEED,
    goal_collisions: float = GOAL_COLLISIONS,
) -> dict:
    """Condition ``a`` vs ``b`` (e.g. realistic vs idealized sonar), see the module docstring."""
    (la, da), (lb, db) = a, b
    xa = da["learned_at_end"].values.astype(np.float64)
    xb = db["learned_at_end"].values.astype(np.float64)
    diff = difference_ci(xa, xb, statistic="mean", seed=BOOT_SEED)
    ua, ub = (useful(d, goal_speed, goal_collisions).astype(np.float64) for d in (da, db))
    ca = da["final_collisions_per_100m"].sel(condition="test_mean").values
    cb = db["final_collisions_per_100m"].sel(condition="test_mean").values
    sa = da["final_speed"].sel(condition="test_mean").values
    sb = db["final_speed"].sel(condition="test_mean").values
    fewer = probability_of_improvement(-ca, -cb, seed=BOOT_SEED)
    mw = mann_whitney(ca, cb)

    def need(x, y):
        p1, p2 = float(x.mean()), float(y.mean())
        return seeds_needed(test="proportions", p1=p1, p2=p2) if p1 != p2 else None

    return {
        "a": la,
        "b": lb,
        "learned_difference": _est(diff),
        "useful_difference": _est(difference_ci(ua, ub, statistic="mean", seed=BOOT_SEED)),
        "speed_median_difference": _est(difference_ci(sa, sb, statistic="median", seed=BOOT_SEED)),
        "collisions_median_difference": _est(
            difference_ci(ca, cb, statistic="median", seed=BOOT_SEED)
        ),
        "p_fewer_collisions": _est(fewer),
        "mann_whitney_p": float(mw.pvalue),
        "seeds_needed_for_learned": need(xa, xb),
        "seeds_needed_for_useful": need(ua, ub),
    }


def versus(a: tuple[dict, object], ref: tuple[dict, object], **goal) -> dict:
    """Condition ``a`` against the reference ``ref`` (see the module docstring)."""
    (la, da), (lr, dr) = a, ref

    def diff(x, y, statistic="mean"):
        return _est(difference_ci(x, y, statistic=statistic, seed=BOOT_SEED))

    ta, tr = collision_cost(da)[0], collision_cost(dr)[0]
    fewer = probability_of_improvement(-ta, -tr, seed=BOOT_SEED)
    f = lambda ds: ds["learned_at_end"].values.astype(np.float64)  # noqa: E731
    g = lambda ds: useful(ds, **goal).astype(np.float64)  # noqa: E731
    return {
        "a": la,
        "reference": lr,
        "learned_difference": diff(f(da), f(dr)),
        "useful_difference": diff(g(da), g(dr)),
        "collisions_total_median_difference": diff(ta, tr, "median"),
        "p_fewer_collisions_total": _est(fewer),
        "mann_whitney_p": float(mann_whitney(ta, tr).pvalue),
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


def pct(f: dict) -> str:
    """``12 % [8, 17]``; one decimal below 10 % (1 of 256 seeds is 0.4 %, not 0 %)."""
    lo, hi = f["wilson95"]
    nd = 1 if 0 < f["fraction"] < 0.1 or 0 < hi < 0.1 else 0
    return f"{100 * f['fraction']:.{nd}f} % [{100 * lo:.{nd}f}, {100 * hi:.{nd}f}]"


def _points(d) -> str:
    """A difference of fractions ``[value, low, high]`` in percentage points."""
    return f"{100 * d[0]:+.0f} points [{100 * d[1]:+.0f}, {100 * d[2]:+.0f}]"


def _interval(e, fmt="{:.2f}") -> str:
    """``value [low, high]`` of ``[value, low, high]``."""
    return (fmt + " [" + fmt + ", " + fmt + "]").format(*e)


def _med(q, fmt="{:.2f}") -> str:
    return "—" if q is None else (fmt + " [" + fmt + ", " + fmt + "]").format(q[1], q[0], q[2])


def name(label: dict) -> str:
    """``run: sonar, progress p[, init][, other grid values]`` (``label``: a condition's label
    or its row)."""
    label = label.get("label", label)
    out = f"{label['run']}: {label['sonar']}, progress {label['progress']:g}"
    if label.get("init", "eq16") != "eq16":
        out += f", {label['init']}"
    rest = [
        f"{k} {v:g}" if isinstance(v, float) else f"{k} {v}"
        for k, v in label.items()
        if k not in ("run", "sonar", "progress", "init")
    ]
    return ", ".join([out, *rest])


def pick_checks(n: int, at_most: int) -> list[int]:
    """Up to ``at_most`` of ``n`` checks' indices, evenly spaced from the first to the last."""
    if at_most <= 0 or n == 0:
        return []
    if at_most == 1:
        return [n - 1]
    return sorted({int(i) for i in np.round(np.linspace(0, n - 1, min(n, at_most)))})


def checks_markdown(rows: list[dict], at_most: int = 10) -> str:
    """The periodic checks of each condition that made them, up to ``at_most`` per condition
    (:func:`pick_checks`); empty when none did."""
    body = []
    for r in rows:
        cs = r.get("checks") or []
        for i in pick_checks(len(cs), at_most):
            c = cs[i]
            body.append(
                [
                    name(r),
                    f"{c['check']} ({c['trials_median']:,.0f})",
                    f"{c['meets']['n']}",
                    pct(c["meets"]),
                    pct(c["useful"]),
                    _med(c["speed"]),
                    _med(c["collisions_per_100m"], "{:.1f}"),
                ]
            )
    if not body:
        return ""
    head = [
        "condition",
        "check (median trial)",
        "seeds",
        "criterion met",
        "useful",
        "speed m/s, median [IQR]",
        "collisions / 100 m, median [IQR]",
    ]
    return markdown_table(head, body)


def interim_markdown(rows: list[dict], at_most: int = 10) -> str:
    """The trials done and up to ``at_most`` periodic checks per condition of :func:`interim`'s
    rows."""
    body = [
        [
            name(r),
            f"{r['seeds']}",
            "/".join(f"{x:,.0f}" for x in r["trials_done"]) + f" of {r['trials']:,}",
            f"{r['chunk']}",
        ]
        for r in rows
    ]
    text = "*Interim* (not finished: no final evaluation yet; from the checkpoints):\n\n"
    text += markdown_table(
        ["condition", "seeds", "trials done (min/median/max)", "last chunk"], body
    )
    table = checks_markdown(rows, at_most)
    text += "\n\n" + (
        "*Periodic checks so far* (mean action, test world, the seeds still training):\n\n" + table
        if table
        else "No periodic checks (evaluation.check_episodes = 0)."
    )
    return text


def _pair_name(a: dict, b: dict) -> str:
    """``run: realistic vs ideal, progress p[, …]`` (``run_a vs run_b: …`` for two runs)."""
    runs = a["run"] if a["run"] == b["run"] else f"{a['run']} vs {b['run']}"
    return name({**a, "run": runs, "sonar": f"{a['sonar']} vs {b['sonar']}"})


def markdown(
    rows: list[dict], effects: list[dict], versus_rows: list[dict] = (), checks: int = 0
) -> str:
    head = [
        "condition",
        "seeds × trials",
        "learned at end (mean action)",
        "sampled actions",
        "useful at end",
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
        if "lasting" in r:
            q = r["trials_to_lasting_check"]
            tq = "—" if q is None else "/".join(f"{x:.0f}" for x in q)
            lasting = f"{pct(r['lasting'])}; {tq}"
        else:
            lasting = "—"
        w = r["wanderer"]
        t = r["train_last10"]
        body.append(
            [
                name(r),
                f"{r['seeds']} × {r['trials']}",
                pct(r["learned_at_end"]),
                pct(r["learned_sampled"]),
                pct(r["useful_at_end"]),
                lasting,
                _med(r["speed"]),
                _med(r["collisions_per_100m"], "{:.1f}"),
                f"{w['speed'][1]:.2f}, {w['collisions_per_100m'][1]:.1f}",
                pct(r["diverged"]),
                pct(r["trapped"]),
                f"{r['units'][1]:.0f}",
                f"{t['speed'][1]:.2f}, {t['collisions_per_100m'][1]:.1f}",
            ]
        )
    text = markdown_table(head, body)
    g = rows[0]["goal"] if rows else {"speed": GOAL_SPEED, "collisions_per_100m": GOAL_COLLISIONS}
    text += (
        f"\n\n*Useful*: mean action, test world, >= {g['speed']:g} m/s and <= "
        f"{g['collisions_per_100m']:g} collisions per 100 m on the final evaluation."
    )
    cost = []
    for r in rows:
        f = r["first_check_passed"]
        cost.append(
            [
                name(r),
                _med(r["collisions_total"], "{:.0f}"),
                _med(r["collisions_to_first_check"], "{:.0f}"),
                f"{f['k']} of {f['n']}",
                pct(r["useful_and_lasting"]) if "useful_and_lasting" in r else "—",
            ]
        )
    text += "\n\n" + markdown_table(
        [
            "condition",
            "training collisions, whole run: median [IQR]",
            "until the first passing check (seeds that passed one)",
            "seeds that passed a check",
            "useful at end and lasting",
        ],
        cost,
    )
    table = checks_markdown(rows, checks)
    if table:
        text += "\n\n*Periodic checks* (mean action, test world, the seeds still training):\n\n"
        text += table
    if versus_rows:
        lines = []
        for v in versus_rows:
            lines.append(
                [
                    f"{name(v['a'])} vs {name(v['reference'])}",
                    _points(v["learned_difference"]),
                    _points(v["useful_difference"]),
                    _interval(v["collisions_total_median_difference"], "{:+.0f}"),
                    _interval(v["p_fewer_collisions_total"]),
                    f"{v['mann_whitney_p']:.2g}",
                ]
            )
        text += "\n\n" + markdown_table(
            [
                "condition vs reference",
                "learned at end: difference (95 % bootstrap)",
                "useful at end: difference",
                "training collisions: median difference",
                "P(fewer training collisions)",
                "Mann-Whitney p",
            ],
            lines,
        )
    if effects:
        lines = []
        for e in effects:
            lines.append(
                [
                    _pair_name(e["a"], e["b"]),
                    _points(e["learned_difference"]),
                    _points(e["useful_difference"]),
                    _interval(e["speed_median_difference"], "{:+.3f}"),
                    _interval(e["collisions_median_difference"], "{:+.2f}"),
                    _interval(e["p_fewer_collisions"]),
                    f"{e['mann_whitney_p']:.2g}",
                    "; ".join(
                        "—" if e[k] is None else str(e[k])
                        for k in ("seeds_needed_for_learned", "seeds_needed_for_useful")
                    ),
                ]
            )
        text += "\n\n" + markdown_table(
            [
                "realistic vs idealized",
                "learned at end: difference (95 % bootstrap)",
                "useful at end: difference",
                "speed m/s: median difference",
                "collisions / 100 m: median difference",
                "P(fewer collisions / 100 m)",
                "Mann-Whitney p",
                "seeds per condition for 80 % power: learned; useful",
            ],
            lines,
        )
    return text


def report(
    paths: list[Path],
    versus_path: Path | None = None,
    goal_speed: float = GOAL_SPEED,
    goal_collisions: float = GOAL_COLLISIONS,
    checks: int = 0,
) -> tuple[str, dict]:
    """The Markdown report and its JSON record for the runs and sweeps in ``paths``;
    ``versus_path``: a run (one condition) every other condition is compared with;
    ``checks``: the periodic checks printed per condition (the record holds them all)."""
    goal = dict(goal_speed=goal_speed, goal_collisions=goal_collisions)
    conds = [c for p in paths for c in conditions(Path(p))]
    ref = None
    if versus_path is not None:
        ref_conds = conditions(Path(versus_path))
        if len(ref_conds) != 1:
            raise ConfigError(
                f"versus = {str(versus_path)!r} holds {len(ref_conds)} conditions: the "
                "reference must be one run (a sweep of one grid point or a plain run)"
            )
        ref = ref_conds[0]
        if all(Path(p).resolve() != Path(versus_path).resolve() for p in paths):
            conds = [ref, *conds]
    rows = [row(label, ds, **goal) for label, ds in conds]
    effects = [effect(a, b, **goal) for a, b in pairs(conds)]
    vs = []
    if ref is not None:
        size = lambda ds: (ds.sizes["seed"], ds.sizes["trial"])  # noqa: E731
        # [decision] only conditions with the reference's seeds and trials are compared: a
        # longer run pays more collisions, and other seed counts are not the same seeds
        vs = [
            versus(c, ref, **goal) for c in conds if c[0] != ref[0] and size(c[1]) == size(ref[1])
        ]
    record = {"conditions": rows, "realistic_vs_ideal": effects, "versus": vs}
    return markdown(rows, effects, vs, checks), record
