"""The settling report's numbers: per condition (a run, or each point of a sweep) what the
final evaluation says, with intervals, and realistic vs idealized sonar as effect sizes, every
statistic computed by :mod:`dcsjax.stats` (rendered by :mod:`experiments.report.formatting`).

Per condition, over its seeds: the fraction **learned at the end** (final evaluation, mean
action, test world; 95 % Wilson interval) and with sampled actions; the fraction whose periodic
checks ended in a **lasting** pass (the last ``lasting_checks`` checks or more, 3 unless the
report is told otherwise, all met the criterion) and the
quartiles of that trial count, when the run made checks; the final evaluation's speed and
collisions per 100 m (median and quartiles over seeds, mean action, test world); the hand-coded
wanderer under the same protocol (same episodes); the fractions diverged and trapped (a run of
>= 20 trials of at most two steps), each with a Wilson interval; units used; and the training
records' speed and collisions per 100 m over the last 10 % of trials.

**Useful at the end** (the science issue's goal, stricter than the criterion): the mean-action
controller drives at least ``goal_speed`` (0.2 m/s) with at most ``goal_collisions`` (5)
collisions per 100 m in the test world on the final evaluation; *and lasting*: useful at the
end and its periodic checks ended in a lasting pass.

**Threshold profiles** (like rliable's performance profiles; :func:`profiles`): the fraction of
seeds useful at the end as a curve over the speed threshold (``SPEED_THRESHOLDS``, 0.1-0.4
m/s, collisions at the goal's) and over the collision threshold (``COLLISION_THRESHOLDS``,
1-20 per 100 m, speed at the goal's), with pointwise Wilson bands
(:func:`dcsjax.stats.threshold_profile`): a verdict that holds only at the goal's two numbers
shows as a cliff there.

**The cost of learning** (what a real robot pays): per seed, the training collisions over the
whole run, and until its first passing check (seeds that never passed one are counted over the
whole run and reported as censored).

**Against a reference condition** (``versus``, e.g. learning from scratch vs starting from
prior knowledge; only conditions with the reference's seeds and trials): the differences of the
learned-at-end and useful fractions with Newcombe intervals
(:func:`dcsjax.stats.newcombe_interval`), the median difference of the whole run's collisions
with its bootstrap interval, the probability that a seed of the condition pays fewer
collisions than one of the reference, and a Mann-Whitney test, its p-value also Holm-adjusted
over the table's comparisons (``mann_whitney_p_holm``).

**The periodic checks** (when the run made them): per check, over the seeds still training at
it, the median trial count, the fractions meeting the criterion and useful (the goal above, on
the check's episodes) with Wilson intervals, and the median and quartiles of speed and
collisions per 100 m; ``python -m experiments.report --checks N`` prints up to ``N`` of them per
condition (evenly spaced from the first to the last), the JSON record holds them all.

Realistic vs idealized, for conditions that differ only in the sonar (same seeds, trials and
other grid values): the differences of the learned-at-end and useful-at-end fractions (Newcombe
intervals) and of the median speed and collisions per 100 m (mean action, test world, bootstrap
intervals), the probability that a seed of the realistic condition has fewer collisions per
100 m than one of the idealized condition (with its interval; 0.5 = no difference), a
Mann-Whitney test on collisions per 100 m (Holm-adjusted over the table's pairs as well), and the
seeds per condition a two-sided test at 5 %
would need for 80 % power to detect the observed difference in the learned and in the useful
fraction.
"""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np

from dcsjax.stats import (
    band_over,
    difference_ci,
    fraction_over,
    holm,
    lasting_start,
    mann_whitney,
    newcombe_interval,
    probability_of_improvement,
    seeds_needed,
    threshold_profile,
    wilson_interval,
)
from dcsjax.validation import ConfigError
from experiments.avoidance.datasets import load
from experiments.avoidance.rooms import levels, load_rooms, rooms_summary
from experiments.avoidance.streams import SEEDS
from experiments.avoidance.summary import LASTING_CHECKS, TRAPPED_RUN, env_steps_done

# the science issue's goal: a useful policy, faster than the criterion's 0.1 m/s
GOAL_SPEED = 0.2  # m/s, mean action, test world, final evaluation
GOAL_COLLISIONS = 5.0  # per 100 m
BOOT_SEED = SEEDS["bootstrap"]


def conditions(path: Path) -> list[tuple[dict, object]]:
    """``[(label, dataset with dims (seed, …))]``: one entry for a run, one per grid point for
    a sweep (its grid coordinates in the label)."""
    ds = load(path)
    base = label_of(Path(path).name, json.loads(ds.attrs["config"]), learner_of(ds))
    grid = [d for d in ds["learned_at_end"].dims if d != "seed"]
    out = []
    for values in itertools.product(*(ds[d].values.tolist() for d in grid)):
        sel = dict(zip(grid, values))
        out.append(({**base, **sel}, ds.sel(sel) if sel else ds))
    return out


def label_of(run: str, cfg: dict, learner: str = "dcs") -> dict:
    """A condition's label before its grid values: the run's name, sonar, progress, init, and
    the learner when it is a baseline's (:mod:`experiments.baselines`)."""
    out = {
        "run": run,
        "sonar": cfg["sim"]["sonar"],
        "progress": cfg["reward"]["progress"],
        "init": cfg["controller"].get("init", "eq16"),
    }
    if learner != "dcs":
        out["learner"] = learner
    return out


def learner_of(ds) -> str:
    """``"dcs"`` for a DCS run, else the baseline's algorithm (``"ppo"``, ``"sac"``)."""
    settings = ds.attrs.get("baseline")
    return "dcs" if settings is None else json.loads(settings)["algo"]


def env_steps(ds) -> np.ndarray:
    """Per seed, the env steps (driving steps) of its training: a DCS run's summed trial
    steps, a baseline's counted steps."""
    if "train_steps" in ds:
        return np.asarray(ds["train_steps"].values, np.float64)
    return np.nansum(np.clip(ds["steps"].values.astype(np.float64), 0, None), axis=1)


def env_steps_to_first_check(ds) -> np.ndarray:
    """Per seed, the env steps until its first check that met the criterion (NaN where none
    did): a DCS run's trial steps before that check's trial count, a baseline's recorded
    steps."""
    if "env_steps_to_first_check" in ds:
        x = np.asarray(ds["env_steps_to_first_check"].values, np.float64)
        return np.where(x >= 0, x, np.nan)
    if "trials_to_first_check" not in ds:
        return np.full(ds.sizes["seed"], np.nan)
    t = ds["trials_to_first_check"].values[:, None]
    return np.where(t >= 0, env_steps_done(ds["steps"].values, np.maximum(t, 0)), np.nan)[:, 0]


def check_costs(ds) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per seed and periodic check ``(seed, check)``: the env steps and the training collisions
    before it, and whether it met the criterion; NaN (steps, collisions) where the seed had
    finished before the check. A DCS run counts its finished trials' steps and collisions
    (:func:`experiments.avoidance.summary.env_steps_done`), a baseline its env counters."""
    meets = ds["check_meets"].values.astype(bool)
    if "check_env_steps" in ds:  # a baseline: every check is kept
        x = ds["check_env_steps"].values.astype(np.float64)
        return x, ds["check_train_collisions"].values.astype(np.float64), meets
    at = ds["check_trials"].values
    kept = at >= 0
    x = np.where(kept, env_steps_done(ds["steps"].values, np.maximum(at, 0)), np.nan)
    c = np.where(kept, env_steps_done(ds["collided"].values, np.maximum(at, 0)), np.nan)
    return x, c, meets


CURVE_POINTS = 60  # [decision] grid points of a condition's learning curves


def curves(ds) -> dict[str, dict] | None:
    """A condition's learning curves against env steps (its own grid of ``CURVE_POINTS`` from
    0 to where a quarter of the seeds have had their last check): the fraction of seeds whose
    last periodic check met the criterion (Wilson band) and the cumulative training collisions
    (median and IQR over seeds), each as :func:`dcsjax.stats.fraction_over` /
    :func:`~dcsjax.stats.band_over` gives it, in lists; None without periodic checks."""
    if "check_meets" not in ds:
        return None
    x, c, meets = check_costs(ds)
    if not np.isfinite(x).any():
        return None
    # [decision] the grid ends where a quarter of the seeds have had their last check: a DCS
    # run's seeds end their trials at different env steps, and beyond that the seeds still
    # measured (those with long, collision-free trials) would bend the median
    last = np.nanmax(np.where(np.isfinite(x), x, -np.inf), axis=1)
    grid = np.linspace(0.0, float(np.percentile(last[np.isfinite(last)], 25)), CURVE_POINTS)
    as_lists = lambda p: {k: [float(v) for v in a] for k, a in p.items()}  # noqa: E731
    return {
        "passing": as_lists(fraction_over(x, meets, grid)),
        "collisions": as_lists(band_over(x, c, grid)),
    }


def _training_record(ds) -> dict:
    """``summary["training"]`` of a run's dataset (empty where it has none)."""
    return json.loads(ds.attrs.get("summary", "{}")).get("training") or {}


def seconds_to_first_check(ds) -> np.ndarray | None:
    """Per seed, the training time until its first passing check (NaN where none passed): a
    baseline's dataset variable, a DCS run's summary (it keeps times out of its arrays); None
    where the run recorded none."""
    if "seconds_to_first_check" in ds:
        return np.asarray(ds["seconds_to_first_check"].values, np.float64)
    s = _training_record(ds).get("seconds_to_first_check")
    return None if s is None else np.array([np.nan if x is None else x for x in s], np.float64)


def training_of(ds) -> dict | None:
    """A run's training cost from its summary (``summary["training"]`` of a DCS run or a
    baseline): env steps per second with learning, parameters and bytes of state per seed;
    None for a run from before it was recorded, or a sweep's grid point."""
    t = _training_record(ds)
    keys = ("env_steps_per_second", "parameters_per_seed", "state_bytes_per_seed")
    return {k: t[k] for k in keys} if all(k in t for k in keys) else None


def _est(e) -> list[float]:
    """``[value, low, high]`` of a :class:`dcsjax.stats` estimate with its interval."""
    return [float(e.value), float(e.low), float(e.high)]


def fraction_difference(x, y) -> list[float]:
    """``[difference, low, high]`` of the fractions of true entries of ``x`` and ``y`` (one per
    seed), with Newcombe's interval: a difference of fractions needs its own interval."""
    x, y = np.asarray(x, bool), np.asarray(y, bool)
    return list(newcombe_interval(int(x.sum()), x.size, int(y.sum()), y.size))


def with_holm(rows: list[dict], key: str = "mann_whitney_p") -> list[dict]:
    """``rows`` (one table's family of tests) with ``key + "_holm"``: the p-values adjusted by
    Holm's step-down correction over the family (:func:`dcsjax.stats.holm`)."""
    if rows:
        _, adj = holm([r[key] for r in rows])
        for r, a in zip(rows, adj):
            r[f"{key}_holm"] = float(a)
    return rows


def _frac(x: np.ndarray) -> dict:
    x = np.asarray(x, bool)
    lo, hi = wilson_interval(int(x.sum()), x.size)
    return {"k": int(x.sum()), "n": int(x.size), "fraction": float(x.mean()), "wilson95": [lo, hi]}


def _q(x: np.ndarray) -> list[float] | None:
    x = np.asarray(x, np.float64)
    x = x[np.isfinite(x)]
    return np.percentile(x, [25, 50, 75]).tolist() if x.size else None


# [decision] the one named primary metric of every experiment the report reads, and the
# comparison its claim rests on; every p-value of the report is secondary, Holm-adjusted over
# its own table (with_holm)
PRIMARY = {
    "test_world": "useful_at_end: the fraction of seeds whose final mean-action controller is "
    "useful in the test world; a difference of two such fractions with its 95 % Newcombe "
    "interval",
    "heldout": "the fraction of seeds useful in >= 90 % of the held-out rooms of a least gap; "
    "a difference with its 95 % Newcombe interval",
}

# [decision] the thresholds of the profiles: speeds from the paper's criterion (0.1 m/s) to about
# the best setting's speed, collisions from well inside the goal to the wanderer's range
SPEED_THRESHOLDS = tuple(round(0.1 + 0.025 * i, 3) for i in range(13))  # 0.1 ... 0.4 m/s
COLLISION_THRESHOLDS = (1.0, 2.0, 3.0, 4.0, 5.0, 7.5, 10.0, 15.0, 20.0)  # per 100 m


def profiles(
    ds, goal_speed: float = GOAL_SPEED, goal_collisions: float = GOAL_COLLISIONS
) -> dict[str, dict]:
    """The fraction of seeds useful at the end over each threshold, the other at the goal's
    (see the module docstring): ``{"speed": profile, "collisions_per_100m": profile}``, each
    :func:`dcsjax.stats.threshold_profile`'s arrays as lists."""
    sp = ds["final_speed"].sel(condition="test_mean").values
    c = ds["final_collisions_per_100m"].sel(condition="test_mean").values
    with np.errstate(invalid="ignore"):
        by_speed = threshold_profile(sp, SPEED_THRESHOLDS, also=c <= goal_collisions)
        by_coll = threshold_profile(c, COLLISION_THRESHOLDS, at_least=False, also=sp >= goal_speed)
    as_lists = lambda p: {k: [float(x) for x in v] for k, v in p.items()}  # noqa: E731
    return {"speed": as_lists(by_speed), "collisions_per_100m": as_lists(by_coll)}


def useful(ds, goal_speed: float = GOAL_SPEED, goal_collisions: float = GOAL_COLLISIONS):
    """Per seed: the final mean-action controller is useful in the test world (see the module
    docstring)."""
    sp = ds["final_speed"].sel(condition="test_mean").values
    c = ds["final_collisions_per_100m"].sel(condition="test_mean").values
    return (sp >= goal_speed) & (c <= goal_collisions)


def collision_cost(ds) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per seed: training collisions over the whole run, until the first passing check (the
    whole run where none passed) and whether one passed."""
    if "train_collisions" in ds:  # a baseline counts them in its env state
        total = np.asarray(ds["train_collisions"].values, np.float64)
        upto = np.asarray(ds["train_collisions_to_first_check"].values, np.float64)
        passed = upto >= 0
        return total, np.where(passed, upto, total), passed
    coll = np.nan_to_num(ds["collided"].values.astype(np.float64))
    total = coll.sum(axis=1)
    if "trials_to_first_check" not in ds:
        return total, total, np.zeros(total.shape, bool)
    t = ds["trials_to_first_check"].values
    passed = t >= 0
    upto = np.arange(coll.shape[1])[None, :] < np.where(passed, t, coll.shape[1])[:, None]
    return total, (coll * upto).sum(axis=1), passed


def row(
    label: dict,
    ds,
    goal_speed: float = GOAL_SPEED,
    goal_collisions: float = GOAL_COLLISIONS,
    lasting_checks: int = LASTING_CHECKS,
) -> dict:
    """The statistics of one condition (see the module docstring). The lasting pass is
    computed here from the periodic checks (``check_meets``, ``check_trials``) with
    ``lasting_checks``, whatever the run's own summary used."""
    fs = ds["final_speed"]
    fc = ds["final_collisions_per_100m"]
    dcs = "trial" in ds.sizes  # a baseline has no per-trial records (experiments.baselines)
    out = {
        **label,
        "label": dict(label),
        "learner": learner_of(ds),
        "seeds": int(ds.sizes["seed"]),
        "trials": int(ds.sizes["trial"]) if dcs else None,
        "env_steps": _q(env_steps(ds)),
        "learned_at_end": _frac(ds["learned_at_end"].values),
        "learned_sampled": _frac(ds["final_meets"].sel(condition="test_sample").values),
        "speed": _q(fs.sel(condition="test_mean").values),
        "collisions_per_100m": _q(fc.sel(condition="test_mean").values),
        "wanderer": {
            "speed": _q(fs.sel(condition="wanderer_test").values),
            "collisions_per_100m": _q(fc.sel(condition="wanderer_test").values),
            "meets": _frac(ds["final_meets"].sel(condition="wanderer_test").values),
        },
    }
    out.update(_trial_parts(ds) if dcs else {})
    good = useful(ds, goal_speed, goal_collisions)
    out["goal"] = {"speed": goal_speed, "collisions_per_100m": goal_collisions}
    out["useful_at_end"] = _frac(good)
    out["profiles"] = profiles(ds, goal_speed, goal_collisions)
    total, upto, passed = collision_cost(ds)
    out["collisions_total"] = _q(total)
    out["collisions_to_first_check"] = _q(upto[passed]) if passed.any() else None
    out["first_check_passed"] = _frac(passed)
    out["env_steps_to_first_check"] = _q(env_steps_to_first_check(ds))
    seconds = seconds_to_first_check(ds)
    if seconds is not None:
        out["seconds_to_first_check"] = _q(seconds)
    out["training"] = training_of(ds)
    if "check_meets" in ds:
        at = ds["check_trials"].values
        j = lasting_start(ds["check_meets"].values.astype(bool), at >= 0, lasting_checks)
        t = np.where(j >= 0, at[np.arange(at.shape[0]), np.maximum(j, 0)], -1)
        out["lasting_checks"] = lasting_checks
        out["lasting"] = _frac(t >= 0)
        out["trials_to_lasting_check"] = _q(np.where(t >= 0, t, np.nan))
        out["useful_and_lasting"] = _frac(good & (t >= 0))
    if "stopped_early" in ds and ds["stopped_early"].values.any():
        # early stopping (criterion.early_stop): the seeds that stopped learning, and the trial
        # of the check that stopped them (their first passing one)
        stopped = ds["stopped_early"].values.astype(bool)
        out["stopped_early"] = _frac(stopped)
        out["trials_to_stop"] = _q(ds["trials_to_first_check"].values[stopped])
    if "prior_network" in ds:
        out["by_prior_network"] = by_prior_network(ds, good, goal_speed, goal_collisions)
    if "check_trials" in ds:
        out["checks"] = check_progress(ds, goal_speed, goal_collisions)
        out["curves"] = curves(ds)
    return out


def _trial_parts(ds) -> dict:
    """The parts of a row that only a DCS run's trial records give: diverged and trapped seeds,
    units, the last 10 % of training."""
    n_trials = ds.sizes["trial"]
    last = slice(n_trials - max(1, n_trials // 10), n_trials)
    dist = np.nansum(ds["distance"].values[:, last], axis=1)
    coll = np.nansum(ds["collided"].values[:, last], axis=1)
    steps = np.nansum(ds["steps"].values[:, last], axis=1)
    speed_w = np.nansum((ds["speed"] * ds["steps"]).values[:, last], axis=1)
    return {
        "diverged": _frac(ds["diverged"].values),
        "trapped": _frac(ds["max_trapped_run"].values >= TRAPPED_RUN),
        "units": _q(ds["final_units"].values),
        "train_last10": {
            "speed": _q(speed_w / np.maximum(steps, 1.0)),
            "collisions_per_100m": _q(100.0 * coll / np.maximum(dist, 1.0)),
        },
    }


def by_prior_network(
    ds, good, goal_speed: float = GOAL_SPEED, goal_collisions: float = GOAL_COLLISIONS
) -> list[dict]:
    """A run of several pre-trained networks (``controller.pretrain_networks``; the dataset's
    ``prior_network``), per network the seeds that started from it and the fraction of them
    useful at the end (``good``: :func:`useful` per seed) and, where the run has a check at
    trial 0 (``evaluation.check_at_start``), at that check."""
    net = ds["prior_network"].values
    at0 = None
    if "check_trials" in ds and np.all(ds["check_trials"].values[:, 0] == 0):
        sp = ds["check_speed"].values[:, 0]
        c = ds["check_collisions_per_100m"].values[:, 0]
        at0 = (sp >= goal_speed) & (c <= goal_collisions)
    out = []
    for j in np.unique(net):
        m = net == j
        one = {"network": int(j), "seeds": int(m.sum()), "useful_at_end": float(good[m].mean())}
        if at0 is not None:
            one["useful_at_start"] = float(at0[m].mean())
        out.append(one)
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
        "learned_difference": fraction_difference(xa, xb),
        "useful_difference": fraction_difference(ua, ub),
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
    f = lambda ds: ds["learned_at_end"].values  # noqa: E731
    g = lambda ds: useful(ds, **goal)  # noqa: E731
    return {
        "a": la,
        "reference": lr,
        "learned_difference": fraction_difference(f(da), f(dr)),
        "useful_difference": fraction_difference(g(da), g(dr)),
        "collisions_total_median_difference": diff(ta, tr, "median"),
        "p_fewer_collisions_total": _est(fewer),
        "mann_whitney_p": float(mann_whitney(ta, tr).pvalue),
    }


def pairs(conds: list[tuple[dict, object]], dim: str = "sonar", a="realistic", b="ideal"):
    """Conditions that differ only in ``dim`` (``a`` vs ``b``), with the same seeds and trials."""

    def key(label, ds):
        rest = {k: v for k, v in label.items() if k not in ("run", dim)}
        return json.dumps([rest, ds.sizes["seed"], ds.sizes.get("trial")], sort_keys=True)

    by = {}
    for label, ds in conds:
        by.setdefault(key(label, ds), {})[label[dim]] = (label, ds)
    return [(g[a], g[b]) for g in by.values() if a in g and b in g]


def heldout(label: dict, ds, share: float = 0.9) -> list[dict]:
    """Per least gap of a run's held-out dataset (:func:`experiments.avoidance.rooms.load_rooms`,
    seed x room): :func:`~experiments.avoidance.rooms.rooms_summary`'s pairs useful (no
    interval: the pairs of one seed are not independent) and medians over seed-room pairs,
    learned beside the wanderer; the seeds useful in at least ``share`` of the rooms (a
    fraction of seeds, so a Wilson interval) and each seed's share of rooms useful (quartiles
    over seeds); why pairs fail; the seeds useful with and without each shape; and how a
    room's fraction of seeds useful follows its difficulty."""
    import sim

    crit = json.loads(ds.attrs["config"])["criterion"]
    ratio = float(ds.attrs["coverage_ratio"])
    shapes = {r["name"]: r["shapes"] for r in sim.family.heldout_rooms()}
    rows = []
    for (g, d), summ in zip(levels(ds), rooms_summary(ds, share)):
        u = np.asarray(d.useful, bool)
        per_room = u.mean(0)
        names = [str(r) for r in d.room.values]
        by_shape = {}
        if all(n in shapes for n in names):  # rooms of the held-out set: their shapes
            for sh in sim.family.SHAPES:
                has = np.array([sh in shapes[n] for n in names])
                if has.any():
                    by_shape[sh] = {
                        "rooms": int(has.sum()),
                        "seeds_useful_with": float(per_room[has].mean()),
                        "seeds_useful_without": float(per_room[~has].mean())
                        if (~has).any()
                        else None,
                    }
        rows.append(
            {
                "label": label,
                "min_gap": g,
                "rooms": int(u.shape[1]),
                "seeds": int(u.shape[0]),
                "share": share,
                "seeds_useful_in_share": _frac(u.mean(1) >= share),
                "rooms_useful_per_seed": _q(u.mean(1)),
                "pairs_useful": summ["pairs_useful"],
                "collisions_per_100m": [
                    summ["collisions_per_100m"],
                    summ["wanderer_collisions_per_100m"],
                ],
                "speed": [summ["speed"], summ["wanderer_speed"]],
                "mean_coverage": [summ["coverage"], summ["wanderer_coverage"]],
                # why seed-room pairs fail: too slow, too many collisions, too little coverage
                "fails": {
                    "speed": float((np.asarray(d.speed) < crit["speed"]).mean()),
                    "collisions": float(
                        (np.asarray(d.collisions_per_100m) > crit["collisions_per_100m"]).mean()
                    ),
                    "coverage": float(
                        (
                            np.asarray(d.mean_coverage)
                            < ratio * np.asarray(d.wanderer_mean_coverage)
                        ).mean()
                    ),
                },
                "by_shape": by_shape,
                "difficulty_correlation": float(np.corrcoef(d.difficulty.values, per_room)[0, 1])
                if np.std(per_room) > 0 and np.std(d.difficulty.values) > 0
                else None,
                # per room: its name, its difficulty and the fraction of seeds useful in it
                "per_room": [
                    {"room": str(r), "difficulty": float(dif), "seeds_useful": float(f)}
                    for r, dif, f in zip(d.room.values, d.difficulty.values, per_room)
                ],
            }
        )
    return rows


def heldout_versus(a: tuple[dict, object], ref: tuple[dict, object], share: float = 0.9):
    """Per least gap, a run's held-out rooms against the reference run's, on the rooms both
    evaluated: the difference of the fractions of seeds useful in at least ``share`` of the
    rooms (Newcombe) and of each seed's share of rooms useful (median difference, bootstrap
    interval; Mann-Whitney p)."""
    (la, da), (lr, dr) = a, ref
    theirs = set(dr.room.values.tolist())
    common = [r for r in da.room.values.tolist() if r in theirs]
    gaps = np.asarray(da.min_gap.sel(room=common)).tolist()
    rows = []
    for g in sorted(set(gaps)):
        rooms = [r for r, gr in zip(common, gaps) if gr == g]
        ua = np.asarray(da.useful.sel(room=rooms), bool).mean(1)
        ur = np.asarray(dr.useful.sel(room=rooms), bool).mean(1)
        rows.append(
            {"a": la, "reference": lr, "min_gap": g, "rooms": len(rooms)}
            | shares_versus(ua, ur, share)
        )
    return rows


def useful_in_share(level: dict, share: float = 0.9) -> tuple[int, int]:
    """``(k, n)``: the seeds useful in at least ``share`` of a level's rooms, from either
    record of a level: a rooms summary's row (``rooms --json``: the fraction
    ``seeds_useful_in_{90}pct_of_rooms`` of ``seeds``) or a report's ``heldout`` row (its
    ``seeds_useful_in_share`` count, computed at ``share``)."""
    key = f"seeds_useful_in_{round(100 * share)}pct_of_rooms"
    if key in level:
        return round(level[key] * level["seeds"]), level["seeds"]
    c = level["seeds_useful_in_share"]
    return c["k"], c["n"]


def shares_versus(ua, ur, share: float = 0.9) -> dict:
    """Two runs' per-seed fractions of rooms useful (``ua``, ``ur``: one per seed, at one least
    gap): the difference of the fractions of seeds useful in at least ``share`` of the rooms
    (Newcombe), the median difference of the per-seed fractions (bootstrap interval) and the
    Mann-Whitney p of the two samples (the seeds of two runs as independent samples:
    conservative where the runs share seeds)."""
    ua, ur = np.asarray(ua, float), np.asarray(ur, float)
    return {
        "seeds_useful_in_share_difference": fraction_difference(ua >= share, ur >= share),
        "rooms_useful_per_seed_median_difference": _est(
            difference_ci(ua, ur, statistic="median", seed=BOOT_SEED)
        ),
        "mann_whitney_p": float(mann_whitney(ua, ur).pvalue),
        "share": share,
    }


def record(
    paths: list[Path],
    versus_path: Path | None = None,
    goal_speed: float = GOAL_SPEED,
    goal_collisions: float = GOAL_COLLISIONS,
    lasting_checks: int = LASTING_CHECKS,
) -> dict:
    """The report's JSON record for the runs and sweeps in ``paths``: ``conditions`` (a
    :func:`row` each), ``realistic_vs_ideal`` (an :func:`effect` per :func:`pairs` pair) and
    ``versus`` (``versus_path``: a run, one condition, every other condition of its seeds and
    trials is compared with; :func:`versus`)."""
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
    rows = [row(label, ds, **goal, lasting_checks=lasting_checks) for label, ds in conds]
    effects = [effect(a, b, **goal) for a, b in pairs(conds)]
    vs = []
    if ref is not None:
        # [decision] only conditions with the reference's seeds and trials are compared: a
        # longer run pays more collisions, and other seed counts are not the same seeds; a
        # baseline (no trials; its budget in env steps is in its row) is compared on its seeds
        def size(ds):
            return ds.sizes["seed"], ds.sizes.get("trial")

        def comparable(ds):
            return size(ds) == size(ref[1]) or (
                ds.sizes["seed"] == ref[1].sizes["seed"] and "trial" not in ds.sizes
            )

        vs = [versus(c, ref, **goal) for c in conds if c[0] != ref[0] and comparable(c[1])]
    # the held-out rooms a run stores (python -m experiments.avoidance.rooms RUN --save)
    stored = {}  # path -> (label, seed x room dataset), each loaded once
    for path in dict.fromkeys(Path(p) for p in [*paths, *([versus_path] if versus_path else [])]):
        ds = load_rooms(path)
        if ds is not None:
            cfg = json.loads(ds.attrs["config"])
            stored[path] = (label_of(path.name, cfg, ds.attrs.get("learner", "dcs")), ds)
    held = [
        row
        for path in dict.fromkeys(map(Path, paths))
        if path in stored
        for row in heldout(*stored[path])
    ]
    held_vs = []
    ref = None if versus_path is None else stored.get(Path(versus_path))
    if ref is not None:
        for path in dict.fromkeys(map(Path, paths)):
            if path in stored and path.resolve() != Path(versus_path).resolve():
                held_vs += heldout_versus(stored[path], ref)
    return {
        "primary": PRIMARY,
        "conditions": rows,
        "realistic_vs_ideal": with_holm(effects),
        "versus": with_holm(vs),
        "heldout": held,
        "heldout_versus": with_holm(held_vs),
    }
