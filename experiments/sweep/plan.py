"""A sweep's plan: every grid point validated and the runs sized into programs before
anything is compiled (:func:`make_plan`), and the programs as one :class:`Setup` each
(:func:`setups`)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import jax
import numpy as np

from experiments.avoidance import streams
from experiments.avoidance.build import build_params, load_worlds
from experiments.avoidance.config import Static, static_of
from experiments.avoidance.grid import Axis, grid_configs, shared_leaves, stack_params
from experiments.avoidance.program import by_sharing, get_program
from experiments.avoidance.setup import Setup, pad_runs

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
