"""Simulator throughput: JAX (jit + vmap + lax.scan) against a plain NumPy loop for one robot.

    python -m experiments.bench.simulator            # batches 1 ... 4096, 100 steps per scan
    python -m experiments.bench.simulator --quick    # a short run

Prints JSON: robot-steps per second for each batch size, for ``LabmateEnv.batch_step``
(orientation behaviour in a separate, compacted pass) and for plain ``vmap(step)`` (the
orientation computed for every robot on every step, as ``lax.cond`` does under ``vmap``), the
NumPy reference (:mod:`sim.reference_numpy`), and their ratios. Realistic sonar (20 deg cones,
5 % noise), training world, random actions v ~ U(0, 0.5), omega ~ U(-1, 1). Compile time is
excluded (one warm-up call, then the best of ``--repeats`` timed calls).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import jax
import jax.numpy as jnp
import numpy as np

import sim
from sim.reference_numpy import NumpyLabmate


def make_runner(env, params, n, n_steps, mode):
    def policy(key):
        u = jax.random.uniform(key, (n, 2))
        return jnp.stack([0.5 * u[:, 0], 2.0 * u[:, 1] - 1.0], axis=1)

    vstep = jax.vmap(env.step, in_axes=(0, 0, 0, None))

    def body(carry, key):
        state, n_done = carry
        k_a, k_s = jax.random.split(key)
        keys = jax.random.split(k_s, n)
        act = policy(k_a)
        if mode == "batch_step":
            _, state, _, done, _ = env.batch_step(keys, state, act, params)
        else:
            _, state, _, done, _ = vstep(keys, state, act, params)
        return (state, n_done + jnp.sum(done)), None

    @jax.jit
    def run(key, state):
        keys = jax.random.split(key, n_steps)
        (state, n_done), _ = jax.lax.scan(body, (state, jnp.array(0)), keys)
        return state, n_done

    return run


def bench_jax(env, params, n, n_steps, repeats, mode):
    keys = jax.random.split(jax.random.key(0), n)
    _, state = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))(keys, params)
    run = make_runner(env, params, n, n_steps, mode)
    t0 = time.perf_counter()
    state, n_done = jax.block_until_ready(run(jax.random.key(1), state))  # compile + warm-up
    compile_s = time.perf_counter() - t0
    best = np.inf
    for r in range(repeats):
        t0 = time.perf_counter()
        state, n_done = jax.block_until_ready(run(jax.random.key(2 + r), state))
        best = min(best, time.perf_counter() - t0)
    return {
        "steps_per_s": n * n_steps / best,
        "seconds": best,
        "compile_s": compile_s,
        "trial_ends_per_step": float(n_done) / (n * n_steps),
    }


def bench_numpy(params, config, n_steps):
    robot = NumpyLabmate(params, config, seed=0)
    rng = np.random.default_rng(0)
    acts = np.c_[rng.uniform(0, 0.5, n_steps), rng.uniform(-1, 1, n_steps)]
    robot.step(acts[0])
    t0 = time.perf_counter()
    for a in acts:
        robot.step(a)
    dt = time.perf_counter() - t0
    return {"steps_per_s": n_steps / dt, "seconds": dt}


def main(argv=None):
    ap = argparse.ArgumentParser(
        prog="python -m experiments.bench.simulator", description=__doc__.splitlines()[0]
    )
    ap.add_argument("--quick", action="store_true", help="few batch sizes, 20 steps")
    ap.add_argument("--steps", type=int, default=None, help="steps per scan (default 100)")
    ap.add_argument("--repeats", type=int, default=None)
    args = ap.parse_args(argv)
    sizes = [1, 64, 1024] if args.quick else [1, 16, 64, 256, 1024, 4096]
    n_steps = args.steps or (20 if args.quick else 100)
    repeats = args.repeats or (1 if args.quick else 3)
    config = sim.SimConfig()
    env = sim.LabmateEnv(config)
    params = env.default_params(sim.training_world(), sonar="realistic")

    ref = bench_numpy(params, config, 100 if args.quick else 1000)
    out = {
        "machine": {
            "cpu_count": os.cpu_count(),
            "platform": platform.platform(),
            "processor": platform.processor(),
            "jax": jax.__version__,
            "backend": jax.default_backend(),
        },
        "setup": {
            "world": "training",
            "sonar": "realistic",
            "max_segments": config.max_segments,
            "n_substeps": config.n_substeps,
            "steps_per_scan": n_steps,
            "policy": "random",
        },
        "numpy_one_robot": ref,
        "jax": [],
    }
    for n in sizes:
        row = {"batch": n}
        for mode in ("batch_step", "vmap_step"):
            r = bench_jax(env, params, n, n_steps, repeats, mode)
            row[mode] = r
            row[f"{mode}_ratio_to_numpy"] = r["steps_per_s"] / ref["steps_per_s"]
        out["jax"].append(row)
        print(
            json.dumps(
                {
                    "batch": n,
                    "batch_step_steps_per_s": round(row["batch_step"]["steps_per_s"]),
                    "vmap_step_steps_per_s": round(row["vmap_step"]["steps_per_s"]),
                }
            ),
            flush=True,
        )
    print(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
