"""The training-step benchmark's measurements (the command line:
``python -m experiments.bench.train``; the per-piece profile of a step:
:mod:`experiments.bench.profile`).

**What is timed.** For each seed count the avoidance program is built from the public pieces
of :mod:`experiments.avoidance` (``resolve_config`` → ``setup.resolve``: the program, the
parameters and the runs' keys; ``Program.init``) and ``Program.chunk(carry, keys, params,
"sim_train", n_steps=..., learn=True, record=True)`` is called exactly as ``train()`` calls
it, each call continuing from the carry of the one before (the networks grow as in training).

* ``first_call_s``: the first call (trace + lower + XLA compile + one chunk); ``trace_s``,
  ``lower_s`` and ``compile_s`` are the durations JAX itself logs for the chunk's program
  (``jax_log_compiles``, captured by a logging handler); ``compile_estimate_s`` is
  ``first_call_s`` minus the median warm chunk.
* Warm chunks: ``--repeats`` further calls, each timed with ``block_until_ready``;
  ``agent_steps_per_s = seeds × steps / seconds_median`` (median over the repeats), and
  ``steps_per_s_per_seed = steps / seconds_median``.
* Recompilation: one more chunk with other hyper-parameter *values* (``beta_mu`` doubled,
  through ``build_params`` of a modified config). Compilations are counted two ways: the
  ``Compiling jit(...)`` log records naming the chunk function, and the jit cache size of the
  chunk function (``_cache_size()``, where this JAX and ``Program`` expose it). Both must stay
  unchanged: the design (docs/design.md §2) promises that changing a traced value never recompiles.
* State: ``nbytes`` of every leaf of the carry, divided by the seeds; also its ``agent`` part
  (dominated by the N×N lateral matrix) and its per-trial ``buffer`` (O(trials): keep
  ``--trials`` small to keep it small), and the rest (``sim``, accumulators).
* ``peak_rss_bytes``: ``resource.getrusage(RUSAGE_SELF).ru_maxrss`` after the row: the peak
  of the *whole process* so far (monotone over the rows, and includes JAX itself).
* NumPy: :func:`experiments.bench.reference.numpy_training_loop` — the same work per step
  for one seed in plain NumPy/Python loops (float64) — in the same process, with the same
  parameters;
  ``ratio_to_numpy`` = JAX agent-steps/s ÷ NumPy steps/s.

**A/B** (``--ab``, :func:`bench_ab`): the default configuration (A) against the same with
other ``--set`` values (B, e.g. ``controller.lateral=lists``), both programs built and
compiled in one process and their chunks timed in alternation (``AB``, then ``BA``, ...; each
program continues from its own carry), so both see the same machine load;
``speedup_b_over_a`` is the median over the pairs of ``seconds_a / seconds_b``.

**Capacity** (``--n-max 25,50,100,200``, :func:`bench_capacity`): the same step at several
network capacities, compiled side by side and timed in alternating rounds, with a straight
line fitted through the medians: a fixed cost per agent-step and a cost per unit slot.

**End to end** (``--end-to-end``): ``python -m experiments.avoidance --seeds 256 --trials 1000
--no-plots --out <tmp>`` (evaluation as default) in a subprocess; its wall time (imports,
compile, training, evaluations, result files) and its own summary's ``wall_seconds``.

Timings depend on what else runs on the machine: the JSON records the load average.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import platform
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import jax
import numpy as np

from experiments.avoidance.build import build_params
from experiments.avoidance.config import resolve_config, static_of
from experiments.avoidance.setup import Setup, resolve
from experiments.avoidance.summary import provenance
from experiments.bench.reference import numpy_training_loop

# [decision] default steps per timed chunk: 2000, but at most ~256k agent-steps per chunk
# (at least 100 steps), so the default run of all seed counts finishes in a few minutes
AGENT_STEP_BUDGET = 256_000
REPO = Path(__file__).resolve().parents[2]  # the checkout (or site-packages, when installed)


# ---------------------------------------------------------------------------------------------
# Compilation counting (jax_log_compiles captured by a logging handler)
# ---------------------------------------------------------------------------------------------

_RE_TRACE = re.compile(r"Finished tracing \+ transforming (\S+) .* in ([0-9.eE+-]+) sec")
_RE_TRACE2 = re.compile(r"Finished tracing (\S+) for \S+ in ([0-9.eE+-]+) sec")
_RE_LOWER = re.compile(r"Finished jaxpr to MLIR module conversion jit\((.+?)\) in ([0-9.eE+-]+)")
_RE_XLA = re.compile(r"Finished XLA compilation of jit\((.+?)\) in ([0-9.eE+-]+) sec")
_RE_COMPILING = re.compile(r"Compiling jit\((.+?)\)")


class CompileLog(logging.Handler):
    """Collects JAX's compile log records while active (``jax_log_compiles``)."""

    def __init__(self):
        super().__init__(level=logging.DEBUG)
        self.records: list[str] = []

    def emit(self, record):
        self.records.append(record.getMessage())

    def mark(self) -> int:
        return len(self.records)

    def summary(self, start: int = 0, name: str = "steps") -> dict:
        """Compilations and logged durations of the functions whose name contains ``name``
        among the records since ``start``."""
        out = {"compilations": 0, "trace_s": 0.0, "lower_s": 0.0, "compile_s": 0.0}
        for msg in self.records[start:]:
            m = _RE_COMPILING.search(msg)
            if m and name in m.group(1):
                out["compilations"] += 1
            for rx, key in (
                (_RE_TRACE, "trace_s"),
                (_RE_TRACE2, "trace_s"),
                (_RE_LOWER, "lower_s"),
                (_RE_XLA, "compile_s"),
            ):
                m = rx.search(msg)
                if m and name in m.group(1):
                    out[key] += float(m.group(2))
        return out


@contextlib.contextmanager
def compile_logging():
    handler = CompileLog()
    logger = logging.getLogger("jax")
    old_flag = jax.config.jax_log_compiles
    logger.addHandler(handler)  # the records are WARNING level: they pass the default level
    jax.config.update("jax_log_compiles", True)
    try:
        yield handler
    finally:
        jax.config.update("jax_log_compiles", old_flag)
        logger.removeHandler(handler)


def chunk_cache_size(prog) -> int | None:
    """Total jit-cache entries of the program's compiled chunk functions."""
    sizes = [f._cache_size() for f in prog.compiled_chunks if hasattr(f, "_cache_size")]
    return int(sum(sizes)) if sizes else None


# ---------------------------------------------------------------------------------------------
# Helpers
# ---------------------------------------------------------------------------------------------


def tree_nbytes(tree) -> int:
    """Sum of ``nbytes`` over the leaves of ``tree``."""
    return int(
        sum(
            x.nbytes if hasattr(x, "nbytes") else np.asarray(x).nbytes
            for x in jax.tree.leaves(tree)
        )
    )


def peak_rss_bytes() -> int:
    r = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return int(r if sys.platform == "darwin" else r * 1024)  # Linux reports KiB


def default_steps(n_seeds: int) -> int:
    """Steps per timed chunk when not given: 2000, at most ``AGENT_STEP_BUDGET`` agent-steps,
    at least 100."""
    return int(min(2000, max(100, AGENT_STEP_BUDGET // n_seeds)))


def bench_config(n_seeds: int, n_steps: int, trials: int, sets=()):
    """The benchmark's configuration: defaults, ``sets`` (``KEY=VALUE``) and the sizes."""
    return resolve_config(None, list(sets), seeds=n_seeds, trials=trials, chunk_steps=n_steps)


def machine_info(command: str) -> dict:
    """Where and how the benchmark ran; ``command``: the command line as the JSON shows it."""
    prov = provenance([])
    try:
        load = list(os.getloadavg())
    except OSError:
        load = None
    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "python": platform.python_version(),
        "cpu_count": os.cpu_count(),
        "load_average_1_5_15min": load,
        "jax_version": jax.__version__,
        "backend": jax.default_backend(),
        "devices": [str(d) for d in jax.devices()],
        "git_commit": prov["git_commit"],
        "dcsjax_version": prov["dcsjax_version"],
        "command": command,
    }


# ---------------------------------------------------------------------------------------------
# JAX: one seed count
# ---------------------------------------------------------------------------------------------


def bench_jax(
    n_seeds: int, n_steps: int, repeats: int, trials: int, sets=(), log=None, devices: int = 1
) -> dict:
    """Time ``Program.chunk`` for ``n_seeds`` seeds (see the module docstring), split over
    ``devices`` local devices as ``train()`` splits them (``jax.shard_map``)."""
    cfg = bench_config(n_seeds, n_steps, trials, sets)
    s = resolve(cfg, n_devices=devices)
    st, prog, params, skeys = s.static, s.program, s.params, s.run_keys
    train_keys = s.keys("train")

    def chunk(carry, i, p):
        # the runs' train streams, as in training (each step folds in the run's step count)
        return prog.chunk(
            carry,
            train_keys,
            p,
            "sim_train",
            n_steps=st.chunk_steps,
            learn=True,
            record=True,
        )

    with compile_logging() as clog:
        carry = jax.block_until_ready(prog.init(skeys, params))
        m0 = clog.mark()
        t0 = time.perf_counter()
        carry = jax.block_until_ready(chunk(carry, 0, params))
        first = time.perf_counter() - t0
        comp = clog.summary(m0)
        times = []
        for r in range(repeats):
            t0 = time.perf_counter()
            carry = jax.block_until_ready(chunk(carry, 1 + r, params))
            times.append(time.perf_counter() - t0)
        # other hyper-parameter values, same static configuration: must not recompile
        sets2 = [*sets, f"beta_mu={2.0 * cfg['reinforce']['beta_mu']!r}"]
        cfg2 = bench_config(n_seeds, n_steps, trials, sets2)
        assert resolve(cfg2, n_devices=devices).static == st
        params2 = build_params(cfg2)
        cache0 = chunk_cache_size(prog)
        m1 = clog.mark()
        t0 = time.perf_counter()
        carry = jax.block_until_ready(chunk(carry, 1 + repeats, params2))
        changed_s = time.perf_counter() - t0
        comp2 = clog.summary(m1)
        cache1 = chunk_cache_size(prog)
    med = statistics.median(times)
    trial_ends = int(np.asarray(carry["trial"]).sum())
    total = tree_nbytes(carry)
    agent_b, buf_b = tree_nbytes(carry["agent"]), tree_nbytes(carry["buffer"])
    row = {
        "seeds": n_seeds,
        "devices": devices,
        "steps": st.chunk_steps,
        "repeats": repeats,
        "seconds": times,
        "seconds_median": med,
        "seconds_min": min(times),
        "agent_steps_per_s": n_seeds * st.chunk_steps / med,
        "steps_per_s_per_seed": st.chunk_steps / med,
        "first_call_s": first,
        "compile_estimate_s": first - med,
        "compilations_first_call": comp["compilations"],
        "trace_s": comp["trace_s"],
        "lower_s": comp["lower_s"],
        "compile_s": comp["compile_s"],
        "changed_hyperparameters": {
            "what": "beta_mu doubled (build_params of a modified config)",
            "beta_mu": [float(params["agent"].beta_mu), float(params2["agent"].beta_mu)],
            "seconds": changed_s,
            "compilations_logged": comp2["compilations"],
            "jit_cache_size_before": cache0,
            "jit_cache_size_after": cache1,
            "recompiled": bool(
                comp2["compilations"] > 0 or (cache0 is not None and cache1 != cache0)
            ),
        },
        "state_bytes_per_seed": total / n_seeds,
        "agent_bytes_per_seed": agent_b / n_seeds,
        "buffer_bytes_per_seed": buf_b / n_seeds,
        "other_bytes_per_seed": (total - agent_b - buf_b) / n_seeds,
        "trials_buffer_length": st.trials,
        "n_max": st.n_max,
        # trials completed (counted up to the buffer length) per agent-step
        "trial_ends_per_agent_step": trial_ends / (n_seeds * st.chunk_steps * (repeats + 2)),
        "peak_rss_bytes": peak_rss_bytes(),
    }
    if log:
        log(
            f"seeds {n_seeds:5d} x {st.chunk_steps} steps: {row['agent_steps_per_s']:,.0f} "
            f"agent-steps/s, first call {first:.1f} s, recompiled for new values: "
            f"{row['changed_hyperparameters']['recompiled']}"
        )
    return row


def bench_ab(
    n_seeds: int, n_steps: int, repeats: int, trials: int, sets_a=(), sets_b=(), log=None
) -> dict:
    """A against B: ``Program.chunk`` of two configurations in alternation in this process
    (see the module docstring). ``repeats`` timed pairs after one warm-up (compiling) call of
    each."""
    sides = {}
    for name, sets in (("a", sets_a), ("b", sets_b)):
        sides[name] = _side(resolve(bench_config(n_seeds, n_steps, trials, sets), n_devices=1))
    row = {"seeds": n_seeds, "sets_a": list(sets_a), "sets_b": list(sets_b)}
    return _alternate(sides, row, n_steps, repeats, log)


def bench_sweep_ab(
    grid: list[str], n_seeds: int, n_steps: int, repeats: int, trials: int, sets=(), log=None
) -> dict:
    """A sweep's ``Program.chunk`` (the grid ``grid`` x ``n_seeds`` seeds per point, one
    batch on one device) with a per-run copy of every traced parameter (A, as sweeps ran
    before ``Static.shared_params``) against the leaves no grid point changes passed once (B,
    :func:`experiments.sweep.setups`), in alternation as :func:`bench_ab`."""
    from pathlib import Path

    import experiments.sweep as SW

    plan = SW.make_plan(
        bench_config(n_seeds, n_steps, trials, sets), SW.parse_grid(grid), n_devices=1
    )
    sides = {}
    for name, share in (("a", False), ("b", True)):
        sides[name] = _side(SW.setups(plan, Path("unused"), share=share)[0])
    row = {"seeds": plan.n_runs, "seeds_per_point": n_seeds, "grid": list(grid)}
    row["shared_leaves_b"] = len(sides["b"]["st"].shared_params)
    return _alternate(sides, row, n_steps, repeats, log)


def _side(s: Setup) -> dict:
    side = {"prog": s.program, "params": s.params, "keys": s.keys("train"), "st": s.static}
    side["times"] = []
    side["carry"] = jax.block_until_ready(s.program.init(s.run_keys, s.params))
    return side


def _bytes_per_seed(carry, n_seeds: int) -> dict:
    """The whole carry, its agent part and the agent's lateral structure, per seed."""
    return {
        "state_bytes_per_seed": tree_nbytes(carry) / n_seeds,
        "agent_bytes_per_seed": tree_nbytes(carry["agent"]) / n_seeds,
        "lateral_bytes_per_seed": tree_nbytes(carry["agent"].net.lateral) / n_seeds,
    }


def _rounds(sides: dict, repeats: int) -> dict:
    """One warm-up (compiling) chunk of every side, then ``repeats`` rounds of one chunk per
    side, in the sides' order on even rounds and reversed on odd ones (AB, BA, AB, ... for
    two), so that all sides see the same machine load; each side continues from its own carry
    and collects its timings in ``side["times"]``. Returns the warm-up calls' seconds."""

    def chunk(side, i):
        t0 = time.perf_counter()
        side["carry"] = jax.block_until_ready(
            side["prog"].chunk(
                side["carry"],
                side["keys"],
                side["params"],
                "sim_train",
                n_steps=side["st"].chunk_steps,
                learn=True,
                record=True,
            )
        )
        return time.perf_counter() - t0

    first = {name: chunk(side, 0) for name, side in sides.items()}
    names = list(sides)
    for r in range(repeats):
        for name in names if r % 2 == 0 else names[::-1]:
            sides[name]["times"].append(chunk(sides[name], 1 + r))
    return first


def _alternate(sides: dict, row: dict, n_steps: int, repeats: int, log) -> dict:
    """Time ``repeats`` alternating pairs of chunks of ``sides["a"]`` and ``sides["b"]`` after
    one warm-up call of each; ``row`` is extended with the timings and returned."""
    n_seeds = row["seeds"]
    first = _rounds(sides, repeats)
    ta, tb = sides["a"]["times"], sides["b"]["times"]
    row = {
        **row,
        "steps": n_steps,
        "repeats": repeats,
        "order": "alternating pairs: AB, BA, AB, ...",
        "first_call_s": first,
        "seconds_a": ta,
        "seconds_b": tb,
        "speedup_per_pair": [a / b for a, b in zip(ta, tb)],
        "speedup_b_over_a": statistics.median(a / b for a, b in zip(ta, tb)),
        "speedup_of_medians": statistics.median(ta) / statistics.median(tb),
        "agent_steps_per_s_a": n_seeds * n_steps / statistics.median(ta),
        "agent_steps_per_s_b": n_seeds * n_steps / statistics.median(tb),
    }
    for name, side in sides.items():
        c = side["carry"]
        row.update({f"{k}_{name}": v for k, v in _bytes_per_seed(c, n_seeds).items()})
        lat = c["agent"].net.lateral
        if hasattr(lat, "overflows"):
            row[f"overflows_{name}"] = int(np.asarray(lat.overflows).sum())
    same = all(
        np.array_equal(np.asarray(x), np.asarray(y), equal_nan=True)
        for x, y in zip(
            jax.tree.leaves(sides["a"]["carry"]["buffer"]),
            jax.tree.leaves(sides["b"]["carry"]["buffer"]),
        )
    )
    row["same_trial_records"] = bool(same)
    if log:
        log(
            f"A/B seeds {n_seeds} x {n_steps} steps, {repeats} pairs: B/A speedup "
            f"{row['speedup_b_over_a']:.3f} (per pair "
            + ", ".join(f"{x:.3f}" for x in row["speedup_per_pair"])
            + f"); state per seed {row['state_bytes_per_seed_a']:,.0f} B (A), "
            f"{row['state_bytes_per_seed_b']:,.0f} B (B)"
        )
    return row


def bench_capacity(
    n_seeds: int, n_steps: int, repeats: int, trials: int, n_max_list, sets=(), log=None
) -> dict:
    """The step's cost against the network capacity: ``Program.chunk`` at ``n_seeds`` seeds for
    each ``controller.n_max`` in ``n_max_list`` (one device), every program built and compiled
    in this process and their chunks timed in alternating rounds (:func:`_rounds`).

    Per capacity: the median chunk, ``ns_per_agent_step``, the state per seed and the mean
    active units at the end (a capacity the networks fill stops inserting, which is cheaper).
    ``fit``: the least-squares line ``ns_per_agent_step = fixed + per_unit_slot · n_max``
    through the medians **[decision]** (every per-unit array of a step has ``n_max`` slots,
    active or not; the dense lateral row is O(n_max) per step too), and its largest residual,
    so a bent curve shows. ``fixed_ns`` is what the step costs without any unit slot: the
    simulator, keys, the orientation pass, the trial records and the controller's per-step
    constants; ``1e9 / fixed_ns`` bounds the agent-steps/s any smaller network could reach."""
    sides = {}
    for n in n_max_list:
        cfg = bench_config(n_seeds, n_steps, trials, [*sets, f"controller.n_max={n}"])
        sides[n] = _side(resolve(cfg, n_devices=1))
    first = _rounds(sides, repeats)
    rows = []
    for n, side in sides.items():
        med = statistics.median(side["times"])
        c = side["carry"]
        rows.append(
            {
                "n_max": n,
                "seconds": side["times"],
                "seconds_median": med,
                "first_call_s": first[n],
                "ns_per_agent_step": med / (n_seeds * n_steps) * 1e9,
                "agent_steps_per_s": n_seeds * n_steps / med,
                **_bytes_per_seed(c, n_seeds),
                "units_mean_at_end": float(np.asarray(c["agent"].net.n_units).mean()),
            }
        )
    x = np.array([r["n_max"] for r in rows], float)
    y = np.array([r["ns_per_agent_step"] for r in rows])
    out = {"seeds": n_seeds, "steps": n_steps, "repeats": repeats, "rows": rows}
    if len(rows) >= 2:
        slope, fixed = np.polyfit(x, y, 1)
        out["fit"] = {
            "model": "ns_per_agent_step = fixed_ns + ns_per_unit_slot * n_max (least squares)",
            "fixed_ns": float(fixed),
            "ns_per_unit_slot": float(slope),
            "max_abs_residual_ns": float(np.max(np.abs(y - (fixed + slope * x)))),
            "agent_steps_per_s_bound_without_units": float(1e9 / fixed) if fixed > 0 else None,
        }
    if log:
        log(
            f"capacity scan, {n_seeds} seeds x {n_steps} steps, {repeats} rounds: "
            + ", ".join(f"n_max {r['n_max']}: {r['ns_per_agent_step']:,.0f} ns" for r in rows)
            + (
                f"; fit {out['fit']['fixed_ns']:,.0f} ns + {out['fit']['ns_per_unit_slot']:.1f}"
                " ns per unit slot"
                if "fit" in out
                else ""
            )
        )
    return out


def bench_numpy(n_steps: int, trials: int, sets=()) -> dict:
    """The NumPy reference loop for one seed, ``n_steps`` steps, the same parameters."""
    cfg = bench_config(1, max(10, n_steps), trials, sets)
    st = static_of(cfg)
    out = numpy_training_loop(
        n_steps, seed=0, params=build_params(cfg), n_max=st.n_max, kohonen_mode=st.kohonen
    )
    out["precision"] = "float64"
    return out


# ---------------------------------------------------------------------------------------------
# End to end
# ---------------------------------------------------------------------------------------------


def end_to_end(n_seeds: int, trials: int, sets=(), log=None) -> dict:
    """``python -m experiments.avoidance`` in a subprocess, timed (see the module docstring)."""
    cmd = [
        sys.executable,
        "-m",
        "experiments.avoidance",
        "--seeds",
        str(n_seeds),
        "--trials",
        str(trials),
        "--no-plots",
    ]
    for s in sets:
        cmd += ["--set", s]
    with tempfile.TemporaryDirectory(prefix="bench_train_") as tmp:
        cmd_run = [*cmd, "--out", str(Path(tmp) / "run")]
        if log:
            log("end to end: " + " ".join(cmd_run[1:]))
        t0 = time.perf_counter()
        proc = subprocess.run(cmd_run, cwd=REPO, capture_output=True, text=True)
        wall = time.perf_counter() - t0
    summary = None
    text = proc.stdout
    start = text.rfind("\n{")
    if start >= 0 or text.startswith("{"):
        with contextlib.suppress(json.JSONDecodeError):
            summary = json.loads(text[start + 1 if start >= 0 else 0 :])
    child = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return {
        "command": " ".join(["python", *cmd[1:], "--out", "<tmp>"]),
        "returncode": proc.returncode,
        "wall_seconds": wall,
        "train_wall_seconds": (summary or {}).get("wall_seconds"),
        "fraction_learned": (summary or {}).get("fraction_learned"),
        "child_peak_rss_bytes": int(child if sys.platform == "darwin" else child * 1024),
        "stderr_tail": proc.stderr[-2000:] if proc.returncode else "",
    }
