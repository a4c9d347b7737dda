"""Throughput of the gymnax client (:mod:`sim.gymnax_env`) against the simulator's own step.

    python -m experiments.bench.gymnax --envs 16,256,1024 --out runs/bench/gymnax.json

For each env count: env-steps per second of ``jax.vmap(env.step)`` (gymnax's one-env-at-a-time
step, its auto-reset under ``vmap`` running both branches) and of ``env.batch_step`` (the
orientation behaviour in a compacted pass), and of :class:`sim.LabmateEnv`'s ``vmap(step)`` and
``batch_step``. Realistic sonar, the training world, uniform random actions in the action box,
``--steps`` steps in one ``lax.scan`` inside ``jit``, compile excluded, best of ``--repeats``.
Prints JSON (and writes it to ``--out``).
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import jax


def _timed(run, state, repeats: int) -> float:
    jax.block_until_ready(run(state))  # compile
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(run(state))
        best = min(best, time.perf_counter() - t0)
    return best


def measure(n_envs: int, n_steps: int, repeats: int) -> dict:
    """Env-steps/s of the four steps at ``n_envs`` envs."""
    import sim
    from sim.gymnax_env import LabmateGymnax

    env = LabmateGymnax()
    params = env.default_params
    space = env.action_space(params)
    keys = jax.random.split(jax.random.key(0), n_envs)
    _, gstate = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
    senv = sim.LabmateEnv(sim.SimConfig(max_segments=params.sim.world.walls.shape[0]))
    _, sstate = jax.vmap(senv.reset, in_axes=(0, None))(keys, params.sim)

    def scan(step):
        def body(st, k):
            ka, ks = jax.random.split(k)
            act = jax.vmap(space.sample)(jax.random.split(ka, n_envs))
            return step(jax.random.split(ks, n_envs), st, act), None

        ks = jax.random.split(jax.random.key(1), n_steps)
        return jax.jit(lambda st: jax.lax.scan(body, st, ks)[0])

    steps = {
        "gymnax_vmap_step": lambda k, s, a: jax.vmap(env.step, in_axes=(0, 0, 0, None))(
            k, s, a, params
        )[1],
        "gymnax_batch_step": lambda k, s, a: env.batch_step(k, s, a, params)[1],
        "sim_vmap_step": lambda k, s, a: jax.vmap(senv.step, in_axes=(0, 0, 0, None))(
            k, s, a, params.sim
        )[1],
        "sim_batch_step": lambda k, s, a: senv.batch_step(k, s, a, params.sim)[1],
    }
    row = {"envs": n_envs}
    for name, step in steps.items():
        state = gstate if name.startswith("gymnax") else sstate
        row[name] = n_envs * n_steps / _timed(scan(step), state, repeats)
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.bench.gymnax", description=__doc__)
    ap.add_argument("--envs", default="16,256,1024", help="comma-separated env counts")
    ap.add_argument("--steps", type=int, default=100, help="steps per timed scan")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", type=Path, help="also write the JSON here")
    args = ap.parse_args(argv)
    from dcsjax.validation import ConfigError, check_int

    try:
        envs = [check_int("--envs", int(t), lo=1, hi=1_000_000) for t in args.envs.split(",")]
        check_int("--steps", args.steps, lo=1)
        check_int("--repeats", args.repeats, lo=1)
    except (ConfigError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    rows = [measure(n, args.steps, args.repeats) for n in envs]
    out = {
        "unit": "env-steps/s",
        "rows": rows,
        "machine": {
            "platform": platform.platform(),
            "jax": jax.__version__,
            "devices": [str(d) for d in jax.devices()],
        },
        "command": " ".join(["python -m experiments.bench.gymnax", *(argv or sys.argv[1:])]),
    }
    text = json.dumps(out, indent=1)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
