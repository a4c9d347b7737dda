"""Throughput of the full training step of the avoidance experiment (controller + simulator +
reinforcement + trial records), JAX against a plain NumPy loop for one seed. Prints JSON.

    python -m experiments.bench_train                          # seeds 1 ... 4096
    python -m experiments.bench_train --seeds 1,16 --steps 200 # a quick run
    python -m experiments.bench_train --end-to-end             # + a whole training run
    python -m experiments.bench_train --profile                # + where a step's time goes

**What is timed.** For each seed count the avoidance program is built from the public pieces
of :mod:`experiments.avoidance` (``resolve_config`` → ``static_of`` → ``get_program``,
``build_params``, ``seed_keys``, ``Program.init``) and ``Program.chunk(carry, keys, params,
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
  unchanged: the design (DESIGN §2) promises that changing a traced value never recompiles.
* State: ``nbytes`` of every leaf of the carry, divided by the seeds; also its ``agent`` part
  (dominated by the N×N lateral matrix) and its per-trial ``buffer`` (O(trials): keep
  ``--trials`` small to keep it small), and the rest (``sim``, accumulators).
* ``peak_rss_bytes``: ``resource.getrusage(RUSAGE_SELF).ru_maxrss`` after the row: the peak
  of the *whole process* so far (monotone over the rows, and includes JAX itself).
* NumPy: :func:`experiments.avoidance.reference.numpy_training_loop` — the same work per step
  for one seed in plain NumPy/Python loops (float64) — in the same process, with the same
  parameters;
  ``ratio_to_numpy`` = JAX agent-steps/s ÷ NumPy steps/s.

**End to end** (``--end-to-end``): ``python -m experiments.avoidance --seeds 256 --trials 1000
--no-plots --out <tmp>`` (evaluation as default) in a subprocess; its wall time (imports,
compile, training, evaluations, result files) and its own summary's ``wall_seconds``.

**Profile** (``--profile``): at ``--profile-batch`` seeds, after a warm-up chunk of training
(grown networks, robots mid-trial), each piece of a step is jitted on its own as a
``lax.scan`` of ``--profile-steps`` iterations over the vmapped batch whose carry feeds the
piece's output back into its input (so XLA cannot hoist the work out of the loop), with the
per-iteration random keys precomputed; compile excluded (one warm call), median of
``--repeats`` timed calls divided by the iterations. Pieces: the whole step
(``Program.chunk``), key derivation, ``step_core`` (drive + sonars + trial end), the sonar
cast alone, the controller forward + readout (``ReinforceDCS.policy``), the controller step
with learning on (as the program: a traced per-seed flag) and with learning statically off
(XLA then drops the updates; **[decision]** the difference is reported as the learning
updates' cost), the individual
learning pieces of ``ReinforceDCS.step`` (actor/critic output update, resource, Hebbian,
Kohonen, the two insertions), ``orient_where`` at the measured trial-end rate and for every
robot, and the trial metrics (Ψ, accumulators, record writes). Pieces run in isolation, so
their sum need not equal the whole step (fusion, scheduling and memory traffic differ); the
JSON reports both.

Timings depend on what else runs on the machine: the JSON records the load average.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import functools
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

import numpy as np

DEFAULT_SEEDS = (1, 16, 64, 256, 1024, 4096)
# [decision] default steps per timed chunk: 2000, but at most ~256k agent-steps per chunk
# (at least 100 steps), so the default run of all seed counts finishes in a few minutes
AGENT_STEP_BUDGET = 256_000
REPO = Path(__file__).resolve().parent.parent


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
    import jax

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
    """Total jit-cache entries of the program's chunk function(s), where exposed."""
    fns = list(getattr(prog, "_chunks", {}).values())
    if not fns and hasattr(prog.chunk, "_cache_size"):
        fns = [prog.chunk]
    sizes = [f._cache_size() for f in fns if hasattr(f, "_cache_size")]
    return int(sum(sizes)) if sizes else None


# ---------------------------------------------------------------------------------------------
# Helpers
# ---------------------------------------------------------------------------------------------


def tree_nbytes(tree) -> int:
    """Sum of ``nbytes`` over the leaves of ``tree``."""
    import jax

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
    return int(min(2000, max(100, AGENT_STEP_BUDGET // n_seeds)))


def make_config(n_seeds: int, n_steps: int, trials: int, sets=()):
    from experiments.avoidance import resolve_config

    return resolve_config(None, list(sets), seeds=n_seeds, trials=trials, chunk_steps=n_steps)


def machine_info(argv) -> dict:
    import jax

    from experiments.avoidance.summary import provenance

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
        "command": " ".join(["python -m experiments.bench_train", *argv]),
    }


def _block(x):
    import jax

    return jax.block_until_ready(x)


# ---------------------------------------------------------------------------------------------
# JAX: one seed count
# ---------------------------------------------------------------------------------------------


def bench_jax(
    n_seeds: int, n_steps: int, repeats: int, trials: int, sets=(), log=None, devices: int = 1
) -> dict:
    """Time ``Program.chunk`` for ``n_seeds`` seeds (see the module docstring), split over
    ``devices`` local devices as ``train()`` splits them (``jax.shard_map``)."""
    from experiments.avoidance import build_params, get_program, seed_keys, static_of
    from experiments.avoidance.driver import chunk_keys

    cfg = make_config(n_seeds, n_steps, trials, sets)
    st = dataclasses.replace(static_of(cfg), n_devices=devices)
    prog = get_program(st)
    params = build_params(cfg)
    skeys = seed_keys(cfg["run"]["root_seed"], st.n_seeds)

    def chunk(carry, i, p):
        return prog.chunk(
            carry,
            chunk_keys(skeys, i),
            p,
            "sim_train",
            n_steps=st.chunk_steps,
            learn=True,
            record=True,
        )

    with compile_logging() as clog:
        carry = _block(prog.init(skeys, params))
        m0 = clog.mark()
        t0 = time.perf_counter()
        carry = _block(chunk(carry, 0, params))
        first = time.perf_counter() - t0
        comp = clog.summary(m0)
        times = []
        for r in range(repeats):
            t0 = time.perf_counter()
            carry = _block(chunk(carry, 1 + r, params))
            times.append(time.perf_counter() - t0)
        # other hyper-parameter values, same static configuration: must not recompile
        sets2 = [*sets, f"beta_mu={2.0 * cfg['reinforce']['beta_mu']!r}"]
        cfg2 = make_config(n_seeds, n_steps, trials, sets2)
        assert dataclasses.replace(static_of(cfg2), n_devices=devices) == st
        params2 = build_params(cfg2)
        cache0 = chunk_cache_size(prog)
        m1 = clog.mark()
        t0 = time.perf_counter()
        carry = _block(chunk(carry, 1 + repeats, params2))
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


def bench_numpy(n_steps: int, trials: int, sets=()) -> dict:
    from experiments.avoidance import build_params, static_of
    from experiments.avoidance.reference import numpy_training_loop

    cfg = make_config(1, max(10, n_steps), trials, sets)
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


# ---------------------------------------------------------------------------------------------
# Profile: jitted micro-benchmarks of the pieces of one step
# ---------------------------------------------------------------------------------------------


def _per_step(ts, k_steps, batch) -> dict:
    """Median (and, as a check on a busy machine, minimum) time per scan iteration."""
    med = statistics.median(ts)
    return {
        "us_per_step": med / k_steps * 1e6,
        "us_per_step_min": min(ts) / k_steps * 1e6,
        "ns_per_agent_step": med / (k_steps * batch) * 1e9,
    }


def profile(
    batch: int, k_steps: int, repeats: int, trials: int, warm_steps: int, sets=(), log=None
) -> dict:
    import jax
    import jax.numpy as jnp

    import sim as simlib
    from dcsjax import network as net
    from dcsjax.reinforce import eligibilities
    from experiments.avoidance import TRIAL_VARS, build_params, get_program, seed_keys, static_of
    from experiments.avoidance.driver import chunk_keys
    from experiments.avoidance.program import trial_record
    from sim import psi

    cfg = make_config(batch, warm_steps, trials, sets)
    st = static_of(cfg)
    prog = get_program(st)
    params = build_params(cfg)
    skeys = seed_keys(cfg["run"]["root_seed"], batch)
    carry = prog.init(skeys, params)
    carry = _block(
        prog.chunk(
            carry,
            chunk_keys(skeys, 0),
            params,
            "sim_train",
            n_steps=warm_steps,
            learn=True,
            record=True,
        )
    )
    trial_rate = float(np.asarray(carry["trial"]).sum()) / (batch * warm_steps)
    ctl, env = prog.ctl, prog.env
    p_agent, p_sim = params["agent"], params["sim_train"]
    # per-iteration keys, precomputed: [K, B, 3, 2] as the chunk derives them
    base = chunk_keys(skeys, 1)
    all_keys = jax.jit(
        lambda b: jax.vmap(
            lambda t: jax.vmap(lambda kk: jax.random.split(jax.random.fold_in(kk, t), 3))(b)
        )(jnp.arange(k_steps))
    )(base)
    rng = np.random.default_rng(0)
    n_mask = max(1, int(round(trial_rate * batch)))
    mask_real = np.zeros(batch, bool)
    mask_real[rng.choice(batch, n_mask, replace=False)] = True
    mask_real = jnp.asarray(mask_real)
    agent, sim_s = carry["agent"], carry["sim"]
    obs = sim_s.readings
    fwd0 = jax.jit(jax.vmap(net.forward, in_axes=(0, 0, None)))(agent.net, obs, p_agent.dcs)
    lo = jnp.stack([p_sim.v_min, -p_sim.omega_max])
    hi = jnp.stack([p_sim.v_max, p_sim.omega_max])
    u_exec = jnp.clip(agent.prev_u, lo, hi)
    learn_arr = jnp.ones((batch,), bool)

    def program_step(k, agent, learn):
        """The controller step as the program runs it (growth in the compacted pass);
        ``learn``: a per-seed array, or a constant ``False``."""
        v_step = jax.vmap(
            functools.partial(ctl.step, grow=False),
            in_axes=(0, 0, 0, 0, 0, 0, None, None if learn is False else 0),
        )
        a, u, _, req = v_step(
            k, agent, obs, carry["reward"], carry["done"], carry["terminal"], p_agent, learn
        )
        return ctl.grow_where(a, req, p_agent), u

    def timed(fn, init, xs=all_keys):
        run = jax.jit(lambda c, x: jax.lax.scan(lambda c, k: (fn(c, k), None), c, x)[0])
        _block(run(init, xs))
        ts = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            _block(run(init, xs))
            ts.append(time.perf_counter() - t0)
        return _per_step(ts, k_steps, batch)

    def full_step():
        keys = chunk_keys(skeys, 2)

        def f():
            return prog.chunk(
                carry,
                keys,
                params,
                "sim_train",
                n_steps=k_steps,  # noqa: E731
                learn=True,
                record=True,
            )

        _block(f())
        ts = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            _block(f())
            ts.append(time.perf_counter() - t0)
        return _per_step(ts, k_steps, batch)

    def keys_piece(c, t):  # as the chunk derives each iteration's keys (legacy uint32 keys)
        k = jax.vmap(lambda kk: jax.random.split(jax.random.fold_in(kk, t), 3))(base)
        return c + k[:, 0, 0]

    def step_core(c, k):
        term, _, info, _ = jax.vmap(env.step_core, in_axes=(0, 0, 0, None))(
            k[:, 1], c, u_exec, p_sim
        )
        return term

    def sonar(c, k):
        d = jax.vmap(simlib.sonar_distances, in_axes=(0, None))(c["pose"], p_sim)
        return {
            "pose": c["pose"].at[:, 2].add(1e-3),
            "acc": c["acc"] + jnp.sum(jnp.minimum(d, 100.0), axis=1),
        }

    def policy(c, k):
        mu, sigma, v, _ = jax.vmap(ctl.policy, in_axes=(0, 0, None))(c["agent"], c["obs"], p_agent)
        return {
            "agent": c["agent"],
            "obs": c["obs"] + 1e-6 * (mu[:, :1] + sigma[:, :1] + v[:, None]),
        }

    def ctl_step(learn):
        def f(c, k):
            # learn: a traced per-seed flag, as in the program; else statically off, so XLA
            # drops the updates
            a, u = program_step(k[:, 0], c["agent"], learn_arr if learn else False)
            return {"agent": a, "acc": c["acc"] + u[:, 0]}

        return f

    def actor_critic(c, k):
        a = c["agent"]

        def one(a, delta):
            e_mu, e_sigma = eligibilities(a.prev_u, a.prev_mu, a.prev_sigma, a.prev_act)
            grads = {"mu": -delta * e_mu, "sigma": -delta * e_sigma, "value": -delta * a.trace}
            upd, _ = ctl.optimizer.update(grads, a.opt_state, a.net.outputs)
            rates = {"mu": p_agent.beta_mu, "sigma": p_agent.beta_sigma, "value": p_agent.beta}
            outs = {
                kk: a.net.outputs[kk] + rates[kk] * upd[kk] * net.unit_mask(a.net.active, upd[kk])
                for kk in upd
            }
            return a.replace(net=a.net.replace(outputs=outs))

        return {"agent": jax.vmap(one)(a, 1e-3 * carry["reward"])}

    def net_piece(which):
        def f(c, k):
            n = c["net"]
            vm = jax.vmap
            if which == "resource":
                n = vm(net.accumulate_resource, in_axes=(0, 0, 0, None))(
                    n, agent.prev_bmu, 1e-3 * jnp.abs(carry["reward"]), p_agent.dcs
                )
            elif which == "hebbian":
                n = vm(net.hebbian, in_axes=(0, 0, None))(n, fwd0, p_agent.dcs)
            elif which == "kohonen":
                n = vm(lambda n, x, fw: net.kohonen(n, x, fw, p_agent.dcs, st.kohonen))(
                    n, obs, fwd0
                )
            elif which == "insert_error_driven":
                n, _ = vm(net.insert_error_driven, in_axes=(0, None))(n, p_agent.dcs)
            elif which == "insert_distance_driven":
                n, _ = vm(net.insert_distance_driven, in_axes=(0, 0, 0, None))(
                    n, obs, fwd0, p_agent.dcs
                )
            return {"net": n}

        return f

    def orient(mask):
        def f(c, k):
            new, _ = simlib.orient_where(k[:, 2], c, mask, p_sim, env.config)
            return new

        return f

    def metrics(c, k):
        acc, buf = c["acc"], c["buffer"]
        psi_new = jax.vmap(psi, in_axes=(0, None))(c["readings"], p_sim)
        rec = trial_record(acc, jnp.sum(c["active"], axis=-1))
        idx = jnp.where(mask_real, c["trial"], st.trials)
        buf = {
            kk: jax.vmap(lambda b, i, v: b.at[i].set(v, mode="drop"))(buf[kk], idx, rec[kk])
            for kk in TRIAL_VARS
        }
        acc = jax.tree.map(lambda a: jnp.where(mask_real, 0.0, a + psi_new), acc)
        return {
            **c,
            "acc": acc,
            "buffer": buf,
            "trial": c["trial"] + mask_real,
            "readings": c["readings"] + 1e-7 * psi_new[:, None],
        }  # not loop-invariant

    zb = jnp.zeros((batch,), jnp.float32)
    pieces = {}
    if log:
        log(f"profile at {batch} seeds, {k_steps} iterations per timed scan")
    pieces["full_step"] = full_step()
    pieces["keys"] = timed(keys_piece, jnp.zeros((batch,), jnp.uint32), jnp.arange(k_steps))
    pieces["sim_step_core"] = timed(step_core, sim_s)
    pieces["sonar_cast"] = timed(sonar, {"pose": sim_s.pose, "acc": zb})
    pieces["controller_forward_readout"] = timed(policy, {"agent": agent, "obs": obs})
    pieces["controller_step_learning"] = timed(ctl_step(True), {"agent": agent, "acc": zb})
    pieces["controller_step_no_learning"] = timed(ctl_step(False), {"agent": agent, "acc": zb})
    pieces["learn_actor_critic_update"] = timed(actor_critic, {"agent": agent})
    for w in ("resource", "hebbian", "kohonen", "insert_error_driven", "insert_distance_driven"):
        pieces[f"learn_{w}"] = timed(net_piece(w), {"net": agent.net})
    pieces["orient_where_trial_end_rate"] = timed(orient(mask_real), sim_s)
    pieces["orient_where_every_robot"] = timed(orient(jnp.ones((batch,), bool)), sim_s)
    pieces["trial_metrics"] = timed(
        metrics,
        {
            "acc": carry["acc"],
            "buffer": carry["buffer"],
            "trial": carry["trial"],
            "readings": obs,
            "active": agent.net.active,
        },
    )
    full = pieces["full_step"]["us_per_step"]
    for v in pieces.values():
        v["fraction_of_full_step"] = v["us_per_step"] / full
    main_parts = (
        "keys",
        "sim_step_core",
        "controller_step_learning",
        "orient_where_trial_end_rate",
        "trial_metrics",
    )
    learning = (
        pieces["controller_step_learning"]["us_per_step"]
        - pieces["controller_step_no_learning"]["us_per_step"]
    )
    return {
        "batch": batch,
        "iterations_per_scan": k_steps,
        "repeats": repeats,
        "warmup_steps": warm_steps,
        "trial_end_rate": trial_rate,
        "robots_oriented_per_step_in_realistic_mask": n_mask,
        "pieces": pieces,
        "sum_of_main_pieces_us": sum(pieces[k]["us_per_step"] for k in main_parts),
        "main_pieces": list(main_parts),
        "learning_updates_us_estimate": learning,
        "learning_updates_fraction_estimate": learning / full,
    }


# ---------------------------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------------------------


def parse_args(argv):
    ap = argparse.ArgumentParser(
        prog="python -m experiments.bench_train", description=__doc__.splitlines()[0]
    )
    ap.add_argument(
        "--seeds",
        default=",".join(map(str, DEFAULT_SEEDS)),
        help="comma-separated seed counts (default 1,16,64,256,1024,4096)",
    )
    ap.add_argument(
        "--steps",
        type=int,
        default=None,
        help="steps per timed chunk (default: 2000, at most ~256k agent-steps per "
        "chunk, at least 100)",
    )
    ap.add_argument("--repeats", type=int, default=3, help="warm chunks timed per seed count")
    # [decision] a 200-trial buffer (7.2 KB per seed) keeps the O(trials) part small beside
    # the agent's ~47 KB; a seed that fills it stops learning, which costs the same per step
    # (the updates are masked, not skipped)
    ap.add_argument(
        "--trials",
        type=int,
        default=200,
        help="trial-buffer length (the program's run.trials; default 200)",
    )
    ap.add_argument(
        "--numpy-steps",
        type=int,
        default=1000,
        help="steps of the NumPy reference (default 1000; 0 skips it)",
    )
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="config override passed to experiments.avoidance.resolve_config",
    )
    ap.add_argument(
        "--end-to-end",
        action="store_true",
        help="also time python -m experiments.avoidance (subprocess)",
    )
    ap.add_argument("--e2e-seeds", type=int, default=256)
    ap.add_argument("--e2e-trials", type=int, default=1000)
    ap.add_argument("--profile", action="store_true", help="also profile the pieces of a step")
    ap.add_argument("--profile-batch", type=int, default=256)
    ap.add_argument(
        "--profile-steps", type=int, default=100, help="iterations per timed scan in the profile"
    )
    ap.add_argument(
        "--profile-warmup",
        type=int,
        default=300,
        help="training steps before the profile (grown networks)",
    )
    ap.add_argument(
        "--devices",
        type=int,
        default=1,
        help="split the seeds over this many local devices, as train() does (on a CPU: set "
        "XLA_FLAGS=--xla_force_host_platform_device_count=N first; seed counts must divide)",
    )
    ap.add_argument("--out", type=Path, help="also write the JSON here")
    ap.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    args = ap.parse_args(argv)
    try:
        args.seed_list = [int(s) for s in args.seeds.split(",") if s.strip()]
    except ValueError:
        ap.error(f"--seeds {args.seeds!r}: expected comma-separated integers, e.g. 1,16,64")
    if not args.seed_list or min(args.seed_list) < 1:
        ap.error("--seeds: give at least one seed count >= 1")
    if args.devices < 1:
        ap.error(f"--devices = {args.devices} is out of range: must be >= 1")
    if args.devices > 1:
        import jax

        from experiments.avoidance.cli import CPU_DEVICES_FLAG

        have = jax.local_device_count()
        if args.devices > have:
            ap.error(
                f"--devices = {args.devices} but JAX sees {have} local device(s); on a CPU set "
                f"XLA_FLAGS={CPU_DEVICES_FLAG}={args.devices}"
            )
        bad = [n for n in args.seed_list if n % args.devices]
        if bad:
            ap.error(f"--seeds {bad} are not multiples of --devices = {args.devices}")
    for name in ("steps", "repeats", "profile_batch", "profile_steps", "profile_warmup"):
        v = getattr(args, name)
        if v is not None and v < (10 if name in ("steps", "profile_warmup") else 1):
            ap.error(f"--{name.replace('_', '-')} = {v} is too small")
    return args


def main(argv=None) -> dict:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parse_args(argv)
    log = (lambda m: None) if args.quiet else (lambda m: print(m, file=sys.stderr, flush=True))
    out = {
        "machine": machine_info(argv),
        "setup": {
            "world": "training",
            "sonar": "realistic (default config)",
            "trials_buffer": args.trials,
            "config_overrides": args.set,
            "repeats": args.repeats,
            "note": "Program.chunk(..., 'sim_train', n_steps, learn=True, record=True) as train()",
        },
    }
    if args.numpy_steps:
        log(f"NumPy reference: {args.numpy_steps} steps of one seed")
        out["numpy_one_seed"] = bench_numpy(args.numpy_steps, args.trials, args.set)
    rows = []
    for n in args.seed_list:
        steps = args.steps or default_steps(n)
        row = bench_jax(n, steps, args.repeats, args.trials, args.set, log, args.devices)
        if args.numpy_steps:
            row["ratio_to_numpy"] = row["agent_steps_per_s"] / out["numpy_one_seed"]["steps_per_s"]
        rows.append(row)
    out["jax"] = rows
    if args.profile:
        out["profile"] = profile(
            args.profile_batch,
            args.profile_steps,
            args.repeats,
            args.trials,
            args.profile_warmup,
            args.set,
            log,
        )
    if args.end_to_end:
        out["end_to_end"] = end_to_end(args.e2e_seeds, args.e2e_trials, args.set, log)
    out["peak_rss_bytes"] = peak_rss_bytes()
    out["peak_rss_note"] = "ru_maxrss of this whole process (JAX included), not per seed count"
    text = json.dumps(out, indent=2)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")
    return out


if __name__ == "__main__":
    main()
