"""Hyper-parameter sweeps of the avoidance experiment: a grid × seeds as ONE vmapped program
(the library of ``python -m experiments.sweep``; :func:`run_sweep` from Python).

    python -m experiments.sweep --grid reinforce.beta_mu=1e-3,3e-3,1e-2 \\
        --grid reinforce.beta_sigma=logspace:-4:-2:5 --seeds 64 --trials 5000 --out runs/lr

Every grid point × seed is one *run*. The runs are flattened into one batch (run ``r = g·S +
s`` for grid point ``g`` and seed ``s``); every leaf of the traced parameters gets that leading
axis, so the whole grid compiles once and a new grid value never recompiles (docs/design.md §2).
**Common random numbers:** seed ``s`` uses the key ``fold_in(root, s)`` at every grid point,
so grid points are compared on the same noise and the same start poses.

Grid axes may be any *traced* value of the configuration: every ``reinforce.*`` and ``dcs.*``
key, the eq. 16 prior (``controller.v0``, ``sigma_v0``, ``sigma_w0``), the simulator
(``sim.sonar``, ``sim.noise``, ``sim.cone_width``, ``sim.v_max``, …), ``reward.collision`` and
``criterion.*``. Keys that fix shapes or the compiled program (``controller.n_max``,
``controller.kohonen``, ``run.*``) are refused: run one sweep per value.

Grid specs: ``key=v1,v2,…`` (JSON values, or bare strings such as ``sonar=realistic,ideal``),
``key=logspace:a:b:n`` (``n`` values ``10**a … 10**b``), ``key=linspace:a:b:n``.

**Scale-out.**

* *Local devices*: the run axis is split over all local devices with ``jax.shard_map`` (each
  device runs its own slice; runs never communicate). On a CPU, try it with
  ``XLA_FLAGS=--xla_force_host_platform_device_count=4``.
* *Memory*: when the batch's estimated memory exceeds ``--max-memory`` the runs are split into
  several programs of equal size, run one after the other (the program says so).
* *A cluster's job array*: ``--part i/n`` runs the ``i``-th of ``n`` contiguous slices of the
  grid points and writes ``OUT/part-i-of-n/``. ``experiments.avoidance.load(OUT)`` merges
  the parts.
* *Several hosts with* ``jax.distributed``: ``--distributed`` calls
  ``jax.distributed.initialize`` (cluster auto-detection, or ``--coordinator``,
  ``--num-processes``, ``--process-id``); process ``i`` of ``n`` then runs part ``i/n`` on its
  own local devices and writes ``OUT/part-i-of-n/`` — the same merge.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import time
from pathlib import Path
from typing import Any

import jax
import numpy as np

from experiments.avoidance import driver, streams
from experiments.avoidance.build import build_params, load_worlds
from experiments.avoidance.config import (
    Static,
    static_of,
    with_defaults,
)
from experiments.avoidance.grid import (
    Axis,
    grid_configs,
    grid_specs,
    parse_grid,
    shared_leaves,
    stack_params,
)
from experiments.avoidance.markdown import markdown_table
from experiments.avoidance.program import by_sharing, get_program
from experiments.avoidance.setup import Setup, pad_runs
from experiments.avoidance.summary import (
    final_collision_rate,
    met_criterion,
    summarize,
    trials_to_criterion,
)

# keys that change shapes or the compiled program (the schema's static keys) are not a grid
# axis: run one sweep per value
# [decision] the scan's working set (carry in, carry out, temporaries) is about three carries
MEMORY_FACTOR = 3.0


def bytes_per_run(st: Static, params_one) -> int:
    """Bytes of one run's loop state (from shapes only; nothing is computed)."""

    prog = get_program(dataclasses.replace(st, n_seeds=1, batched=False, n_devices=1))
    shapes = jax.eval_shape(prog.init_runs, streams.run_keys(0, 1), params_one)
    return int(sum(np.prod(x.shape) * x.dtype.itemsize for x in jax.tree.leaves(shapes)))


def memory_budget(max_memory_gb: float | None) -> int:
    """[decision] default budget: half of the smallest local device's memory limit (GPU), or
    half of the machine's physical memory (CPU)."""

    if max_memory_gb is not None:
        return int(max_memory_gb * 2**30)
    limits = []
    for d in jax.local_devices():
        try:
            stats = d.memory_stats() or {}
        except Exception:
            stats = {}
        if "bytes_limit" in stats:
            limits.append(stats["bytes_limit"] * jax.local_device_count())
    if limits:
        return int(0.5 * min(limits))
    import os

    return int(0.5 * os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))


@dataclasses.dataclass
class Plan:
    axes: list[Axis]
    cfgs: list[dict]  # every grid point of the whole sweep
    points: list[int]  # the grid points this process runs (its part)
    part: tuple[int, int]
    n_seeds: int
    n_devices: int
    n_programs: int
    runs_per_program: int
    bytes_per_run: int
    budget: int

    @property
    def n_runs(self) -> int:
        return len(self.points) * self.n_seeds

    def describe(self) -> str:
        shape = " x ".join(f"{a.name}[{len(a.values)}]" for a in self.axes)
        i, n = self.part
        lines = [
            f"grid {shape} = {len(self.cfgs)} points"
            + (f"; part {i}/{n}: points {self.points[0]}..{self.points[-1]}" if n > 1 else "")
            + f"; {self.n_seeds} seeds each -> {self.n_runs} runs",
            f"{self.n_runs} runs in {self.n_programs} program(s) of {self.runs_per_program} "
            f"runs on {self.n_devices} device(s); about {self.bytes_per_run / 1e6:.2f} MB per "
            f"run, budget {self.budget / 2**30:.1f} GiB",
        ]
        if self.n_programs > 1:
            lines.append(
                f"note: the batch does not fit the memory budget (--max-memory), so it is split "
                f"into {self.n_programs} programs run one after the other"
            )
        return "\n".join(lines)


def make_plan(
    base: dict,
    axes: list[Axis],
    part: tuple[int, int] = (0, 1),
    max_memory_gb: float | None = None,
    n_devices: int | None = None,
) -> Plan:
    """Validate every grid point and size the programs — before anything is compiled."""
    from dcsjax.validation import ConfigError

    cfgs = grid_configs(base, axes)
    i, n = part
    if not (1 <= n <= len(cfgs) and 0 <= i < n):
        raise ConfigError(
            f"--part {i}/{n}: need 0 <= i < n and n <= the number of grid points ({len(cfgs)})"
        )
    bounds = np.linspace(0, len(cfgs), n + 1).round().astype(int)
    points = list(range(bounds[i], bounds[i + 1]))
    s = base["run"]["seeds"]
    n_dev = max(1, min(n_devices or jax.local_device_count(), len(points) * s))
    st = static_of(base)
    per_run = bytes_per_run(st, build_params(cfgs[0]))
    budget = memory_budget(max_memory_gb)
    n_runs = len(points) * s
    need = MEMORY_FACTOR * per_run * n_runs
    n_prog = max(1, math.ceil(need / budget))
    per_prog = math.ceil(n_runs / n_prog)
    per_prog = math.ceil(per_prog / n_dev) * n_dev  # a multiple of the device count
    n_prog = math.ceil(n_runs / per_prog)
    return Plan(axes, cfgs, points, part, s, n_dev, n_prog, per_prog, per_run, budget)


def setups(plan: Plan, out: Path, share: bool = True) -> list[Setup]:
    """The programs of this part, one :class:`Setup` each: equal batch sizes (the last
    padded), so one compilation.
    ``share=False``: every run gets its own copy of every traced parameter (the benchmark's
    baseline)."""

    base = plan.cfgs[plan.points[0]]
    # the leaves no grid point of this part changes are passed once (the results do not
    # depend on it: tested against per-run copies and against plain runs)
    points = [build_params(plan.cfgs[g]) for g in plan.points]
    shared = shared_leaves(points) if share else ()
    params = stack_params(points, plan.n_seeds, shared)
    train, test = load_worlds(base)
    worlds = {"train": train, "test": test}
    keys1 = np.asarray(streams.run_keys(base["run"]["root_seed"], plan.n_seeds))
    skeys = np.tile(keys1, (len(plan.points), 1))  # common random numbers: seed s, same key
    st = dataclasses.replace(
        static_of(base),
        n_seeds=plan.runs_per_program,
        batched=True,
        n_devices=plan.n_devices,
        shared_params=shared,
    )
    out_jobs = []
    for k in range(plan.n_programs):
        lo, hi = k * plan.runs_per_program, min((k + 1) * plan.runs_per_program, plan.n_runs)
        n_real = hi - lo
        pad = plan.runs_per_program - n_real
        p = by_sharing(
            params, shared, lambda x, a=lo, b=hi, pad=pad: pad_runs(x[a:b], pad), lambda x: x
        )
        keys = pad_runs(jax.numpy.asarray(skeys[lo:hi]), plan.runs_per_program - n_real)
        label = f"[program {k + 1}/{plan.n_programs}]" if plan.n_programs > 1 else ""
        name = "checkpoint" if plan.n_programs == 1 else f"checkpoint-{k}"
        out_jobs.append(Setup(base, st, p, worlds, keys, n_real, out / name, label))
    return out_jobs


def sweep_record(plan: Plan) -> dict:
    """What identifies the sweep (saved in config.json; a resume must match it)."""
    return {
        "axes": [{"name": a.name, "key": a.dotted, "values": list(a.values)} for a in plan.axes],
        "n_points": len(plan.cfgs),
        "part": list(plan.part),
        "points": plan.points,
    }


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


def table(rows: list[dict], axes: list[Axis]) -> str:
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


def write_plots(out: Path, ds, axes: list[Axis], log=print) -> None:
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
        plots.sensitivity(
            ds, a.name, final_collision_rate, by=by, failure="diverged", ax=axs[1]
        )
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
    from experiments.avoidance.outdir import claim
    from experiments.avoidance.results import load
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
        log(table(rows, plan.axes))
        log(f"{plan.n_runs} runs in {wall:.1f} s; results in {out}/")
        if plots and part[1] == 1:
            write_plots(out, load(out), plan.axes, log=log)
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
    from experiments.avoidance.results import load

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
    from experiments.avoidance.outdir import config_diff
    from experiments.avoidance.results import load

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
