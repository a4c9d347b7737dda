"""Running a sweep: the programs of a plan through the driver, their records combined into
one dataset of ``(point, seed, …)``, the per-point table and the plots (:func:`run_sweep`), and
the Python entry points :func:`sweep` and :func:`sweep_or_load`."""

from __future__ import annotations

import copy
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from experiments.avoidance import driver
from experiments.avoidance.config import with_defaults
from experiments.avoidance.grid import Axis, grid_specs, parse_grid
from experiments.avoidance.summary import (
    final_collision_rate,
    markdown_table,
    met_criterion,
    summarize,
    trials_to_criterion,
)
from experiments.sweep.plan import Plan, make_plan, setups, sweep_record


def combine(base: dict, plan: Plan, runs: list[dict]) -> tuple[dict, dict]:
    """The arrays of this part: per-run variables reshaped to ``(point, seed, …)``."""
    from dcsjax.results import pad_last_axis

    per_prog = []
    for run in runs:
        n_real = run["carry"]["trial"].shape[0]
        cfg1 = copy.deepcopy(base)
        cfg1["run"]["seeds"] = n_real
        arrays, meta, _ = summarize(cfg1, run)
        per_prog.append((arrays, meta))
    meta = per_prog[0][1]
    n_eval = max(a["eval"].size for a, _ in per_prog)
    arrays: dict[str, np.ndarray] = {}
    dims: dict[str, list[str]] = {}
    P, S = len(plan.points), plan.n_seeds
    for name, d in meta["dims"].items():
        if name in ("seed", "trial", "eval"):
            continue
        if d == [name]:  # another coordinate (the final evaluation's condition, episode, ...)
            arrays[name], dims[name] = per_prog[0][0][name], d
            continue
        parts = [a[name] for a, _ in per_prog]
        if "eval" in d:
            parts = [pad_last_axis(x, n_eval) for x in parts]
        x = np.concatenate(parts, axis=0)
        arrays[name] = x.reshape((P, S) + x.shape[1:])
        dims[name] = ["point"] + d
    arrays["point"] = np.asarray(plan.points, np.int64)
    arrays["seed"] = np.arange(S)
    arrays["trial"] = np.arange(base["run"]["trials"])
    arrays["eval"] = np.arange(n_eval)
    for c in ("point", "seed", "trial", "eval"):
        dims[c] = [c]
    extra = [c for c in meta["coords"] if c not in ("seed", "trial", "eval")]
    meta = dict(meta, dims=dims, coords=["point", "seed", "trial", "eval", *extra])
    return arrays, meta


def point_summary(plan: Plan, arrays: dict) -> list[dict]:
    from dcsjax.stats import wilson_interval

    rows = []
    for j, g in enumerate(plan.points):
        values = plan.cfgs[g]
        row: dict[str, Any] = {a.name: values[a.section][a.key] for a in plan.axes}
        learned = arrays["learned"][j].astype(bool)
        ttc = arrays["trials_to_criterion"][j]
        div = arrays["diverged"][j].astype(bool)
        coll = arrays["collided"][j][:, -min(500, arrays["collided"].shape[-1]) :]
        n = learned.size
        row.update(
            {
                "point": g,
                "seeds": n,
                "fraction_learned": float(learned.mean()),
                "fraction_learned_wilson95": list(wilson_interval(int(learned.sum()), n)),
                "fraction_ever_met": float((ttc >= 0).mean()),
                "median_trials_to_criterion": (
                    float(np.median(ttc[ttc >= 0])) if (ttc >= 0).any() else None
                ),
                "fraction_diverged": float(div.mean()),
                "final_collision_rate_median": float(np.nanmedian(np.nanmean(coll, axis=1))),
                "final_units_median": float(np.median(arrays["final_units"][j])),
            }
        )
        if "learned_at_end" in arrays:  # the final evaluation (K episodes, mean action)
            end = arrays["learned_at_end"][j].astype(bool)
            row["fraction_learned_at_end"] = float(end.mean())
            row["fraction_learned_at_end_wilson95"] = list(wilson_interval(int(end.sum()), n))
        rows.append(row)
    return rows


def sweep_table(rows: list[dict], axes: list[Axis]) -> str:
    at_end = bool(rows) and "fraction_learned_at_end" in rows[0]
    head = (
        [a.name for a in axes]
        + (["learned at the end [95% CI]"] if at_end else [])
        + [
            "learned [95% CI]",
            "ever met",
            "median ttc",
            "diverged",
            "final coll.",
        ]
    )
    body = []
    for r in rows:
        lo, hi = r["fraction_learned_wilson95"]
        ttc = r["median_trials_to_criterion"]
        cells = [f"{r[a.name]:g}" if isinstance(r[a.name], float) else str(r[a.name]) for a in axes]
        if at_end:
            e, (elo, ehi) = r["fraction_learned_at_end"], r["fraction_learned_at_end_wilson95"]
            cells.append(f"{e:.2f} [{elo:.2f}, {ehi:.2f}]")
        cells += [
            f"{r['fraction_learned']:.2f} [{lo:.2f}, {hi:.2f}]",
            f"{r['fraction_ever_met']:.2f}",
            "-" if ttc is None else f"{ttc:.0f}",
            f"{r['fraction_diverged']:.2f}",
            f"{r['final_collision_rate_median']:.2f}",
        ]
        body.append(cells)
    return markdown_table(head, body)


def write_sweep_plots(out: Path, ds, axes: list[Axis], log=print) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dcsjax import plots

    pdir = out / "plots"
    pdir.mkdir(exist_ok=True)
    for a in axes:
        if len(a.values) < 2:
            continue
        fig, axs = plt.subplots(1, 2, figsize=(11, 4), layout="constrained")
        by = next((b.name for b in axes if b is not a and len(b.values) <= 8), None)
        plots.sensitivity(ds, a.name, met_criterion, by=by, failure="diverged", ax=axs[0])
        plots.sensitivity(ds, a.name, final_collision_rate, by=by, failure="diverged", ax=axs[1])
        fig.savefig(pdir / f"sensitivity_{a.name}.png", dpi=110)
        plt.close(fig)
    big = [a for a in axes if len(a.values) >= 2]
    if len(big) >= 2:
        fig, ax = plt.subplots(figsize=(6, 5), layout="constrained")
        plots.heatmap(ds, big[0].name, big[1].name, met_criterion, failure="diverged", ax=ax)
        fig.savefig(pdir / f"heatmap_{big[0].name}_{big[1].name}.png", dpi=110)
        plt.close(fig)
    first = big[0] if big else axes[0]
    if len(first.values) <= 8:
        fig, ax = plt.subplots(figsize=(7, 4), layout="constrained")
        where = {b.name: b.values[0] for b in axes if b is not first}
        plots.learning_curves(ds, "collided", by=first.name, where=where or None, ax=ax)
        fig.savefig(pdir / f"learning_curves_{first.name}.png", dpi=110)
        plt.close(fig)
        fig, ax = plt.subplots(figsize=(7, 4), layout="constrained")
        plots.distribution(ds, trials_to_criterion, by=first.name, where=where or None, ax=ax)
        fig.savefig(pdir / f"trials_to_criterion_{first.name}.png", dpi=110)
        plt.close(fig)
    log(f"plots written to {pdir}/")


def run_sweep(
    base: dict,
    plan: Plan,
    out: Path,
    *,
    resume: bool = False,
    overwrite: bool = False,
    plots: bool = True,
    log=print,
    argv: list[str] | None = None,
    handle_sigint: bool = False,
):
    """Run this process's part of a sweep into ``out`` (``OUT/part-I-of-N/`` for a part), write
    ``config.json``, ``results``, ``summary.json`` and plots; return the summary's rows."""
    from dcsjax import results as R
    from experiments.avoidance.datasets import load
    from experiments.avoidance.outdir import claim
    from experiments.avoidance.summary import provenance

    part = plan.part
    out = Path(out) if part[1] == 1 else Path(out) / f"part-{part[0]}-of-{part[1]}"
    record = sweep_record(plan)
    check = {"config": base, "sweep": record}
    with claim(out, resume, overwrite, check) as out:
        prov = provenance(argv or [], program="python -m experiments.sweep")
        if not resume:
            R.atomic_write_text(
                out / "config.json",
                json.dumps({"config": base, "sweep": record, "provenance": prov}, indent=1),
            )
        t0 = time.perf_counter()
        runs = [
            driver.run(
                base, job, resume=resume, log=log, check_cfg=check, handle_sigint=handle_sigint
            )
            for job in setups(plan, out)
        ]
        wall = time.perf_counter() - t0
        arrays, meta = combine(base, plan, runs)
        attrs = meta["attrs"]
        attrs.update({k: (v if isinstance(v, str) else json.dumps(v)) for k, v in prov.items()})
        attrs["sweep"] = json.dumps(record)
        attrs["grid_axes"] = json.dumps([a.name for a in plan.axes])
        R.save_arrays(out / "results", arrays, meta)
        rows = point_summary(plan, arrays)
        summary = {
            "grid": record,
            "seeds": plan.n_seeds,
            "runs": plan.n_runs,
            "programs": plan.n_programs,
            "devices": plan.n_devices,
            "wall_seconds": wall,
            "points": rows,
        }
        R.atomic_write_text(out / "summary.json", json.dumps(summary, indent=1))
        log(sweep_table(rows, plan.axes))
        log(f"{plan.n_runs} runs in {wall:.1f} s; results in {out}/")
        if plots and part[1] == 1:
            write_sweep_plots(out, load(out), plan.axes, log=log)
    return rows


def sweep(
    grid,
    config: dict | None = None,
    *,
    out: Path | str,
    part: tuple[int, int] = (0, 1),
    max_memory_gb: float | None = None,
    n_devices: int | None = None,
    resume: bool = False,
    overwrite: bool = False,
    plots: bool = False,
    log=None,
    **settings,
):
    """A sweep from Python: ``grid`` as ``--grid`` specs (``["beta_mu=1e-4,3e-4"]``) or a dict
    (``{"beta_mu": [1e-4, 3e-4], "beta_sigma": "logspace:-6:-4:3"}``), the base configuration
    as for :func:`experiments.avoidance.train`; results in ``out`` (``OUT/part-I-of-N/`` for a
    part). Returns the merged dataset of ``out`` (for a part: of that part)."""
    from experiments.avoidance.api import make_config
    from experiments.avoidance.datasets import load

    base = make_config(config, **settings)
    plan = make_plan(base, parse_grid(grid_specs(grid)), part, max_memory_gb, n_devices)
    say = (lambda m: None) if log is False else (log or (lambda m: print(m, flush=True)))
    say(plan.describe())
    run_sweep(base, plan, Path(out), resume=resume, overwrite=overwrite, plots=plots, log=say)
    o = Path(out)
    return load(o if part[1] == 1 else o / f"part-{part[0]}-of-{part[1]}")


def sweep_or_load(out: Path | str, grid, config: dict | None = None, **settings):
    """The sweep's dataset from ``out`` when it holds this finished sweep (same base
    configuration and grid), else :func:`sweep` into ``out`` (resumed from a checkpoint)."""
    from dcsjax.validation import ConfigError
    from experiments.avoidance.api import make_config
    from experiments.avoidance.datasets import load
    from experiments.avoidance.outdir import config_diff

    out = Path(out)
    if (out / "results.npz").exists():
        ds = load(out)
        base = make_config(config, **settings)
        plan = make_plan(base, parse_grid(grid_specs(grid)))
        want = {"config": base, "axes": sweep_record(plan)["axes"]}
        have = {
            "config": with_defaults(json.loads(ds.attrs["config"])),
            "axes": json.loads(ds.attrs["sweep"])["axes"],
        }
        diff = config_diff(want, have, "sweep")
        if diff:
            raise ConfigError(f"{out} holds another sweep ({', '.join(diff)})")
        return ds
    resume = any(out.glob("checkpoint*.json"))
    return sweep(grid, config, out=out, resume=resume, log=False, **settings)
