"""Throughput of the full training step of the avoidance experiment (controller + simulator +
reinforcement + trial records), JAX against a plain NumPy loop for one seed. Prints JSON.

    python -m experiments.bench.train                          # seeds 1 ... 4096
    python -m experiments.bench.train --seeds 1,16 --steps 200 # a quick run
    python -m experiments.bench.train --end-to-end             # + a whole training run
    python -m experiments.bench.train --profile                # + where a step's time goes
    python -m experiments.bench.train --seeds 1024 --lateral lists --max-degree 16 --ab
                                      # dense against neighbour lists, alternating chunks
    python -m experiments.bench.train --seeds 1024 --steps 500 --repeats 6 --cull-slots 17 --ab
                                      # the full wall cast against per-robot culling
    python -m experiments.bench.train --seeds 1024 --steps 500 --repeats 4 --train-family train-v1 \
        --train-rooms 64 --ab             # one training world against a stack of 64 rooms
    python -m experiments.bench.train --seeds 96 --grid sonar=realistic,ideal --ab
                                      # a sweep's step: per-run parameters against shared ones
    python -m experiments.bench.train --seeds 1024 --steps 1000 --repeats 6 --n-max 25,50,100,200
                                      # the step's cost against the network capacity

What is timed, and what each number of the JSON means: :mod:`experiments.bench.measure` (the
training step at each seed count, compilations, state size, the NumPy comparison, end to end)
and :mod:`experiments.bench.profile` (``--profile``: where a step's time goes).

Timings depend on what else runs on the machine: the JSON records the load average.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from experiments.bench.measure import (
    bench_ab,
    bench_capacity,
    bench_config,
    bench_jax,
    bench_numpy,
    bench_sweep_ab,
    compile_logging,
    default_steps,
    end_to_end,
    machine_info,
    peak_rss_bytes,
)
from experiments.bench.profile import profile

# the names tests and callers use from here (the measuring code: experiments.bench.measure)
__all__ = ["compile_logging", "default_steps", "main", "bench_config", "parse_args"]

PROG = "python -m experiments.bench.train"
DEFAULT_SEEDS = (1, 16, 64, 256, 1024, 4096)


def parse_args(argv):
    ap = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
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
        "--lateral",
        choices=("dense", "lists"),
        default=None,
        help="the controller's lateral storage (--set controller.lateral=...; default: the "
        "config's, dense)",
    )
    ap.add_argument(
        "--max-degree",
        type=int,
        default=None,
        help="neighbour slots per unit with --lateral lists (--set controller.max_degree=...)",
    )
    ap.add_argument(
        "--cull-slots",
        type=int,
        default=None,
        help="per-robot wall culling: cast against the K nearest wall segments "
        "(--set run.cull_slots=K; the same results; K must hold every segment within the safe "
        "radius in both worlds: >= 17 for the built-in ones)",
    )
    ap.add_argument(
        "--train-family",
        default=None,
        help="training across rooms of this family (--set run.train_family=...; shipped: train-v1)",
    )
    ap.add_argument(
        "--train-rooms",
        type=int,
        default=None,
        help="rooms in the stack with --train-family (--set run.train_rooms=N)",
    )
    ap.add_argument(
        "--ab",
        action="store_true",
        help="A/B instead of the table: the configuration without --lateral/--max-degree/"
        "--cull-slots (A) against it with them (B), chunks timed in alternation in this "
        "process, --repeats pairs per seed count (one device, no NumPy reference)",
    )
    ap.add_argument(
        "--grid",
        action="append",
        default=[],
        metavar="KEY=SPEC",
        help="with --ab: time a sweep's step over this grid (as experiments.sweep; --seeds per "
        "grid point): every traced parameter copied per run (A) against the leaves no grid "
        "point changes shared by all runs (B)",
    )
    ap.add_argument(
        "--n-max",
        default=None,
        metavar="N1,N2,...",
        help="instead of the table: time the step at each of these network capacities "
        "(controller.n_max) at every --seeds count, chunks in alternating rounds in this "
        "process, and fit a fixed cost plus a cost per unit slot (one device)",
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
    # the B side of --ab: --lateral, --max-degree, --cull-slots (extra --set values otherwise)
    args.b_sets = [
        f"{k}={v}"
        for k, v in (
            ("controller.lateral", args.lateral),
            ("controller.max_degree", args.max_degree),
            ("run.cull_slots", args.cull_slots),
            ("run.train_family", args.train_family),
            ("run.train_rooms", args.train_rooms),
        )
        if v is not None
    ]
    if args.train_rooms is not None and args.train_family is None:
        ap.error("--train-rooms sets the stack's size of --train-family: give --train-family too")
    if args.grid and not args.ab:
        ap.error("--grid times a sweep's step as an A/B: add --ab")
    if args.grid and args.b_sets:
        ap.error(
            "--grid compares per-run against shared parameters: leave out "
            "--lateral/--max-degree/--cull-slots/--train-family (use --set for both sides)"
        )
    if args.ab and not args.b_sets and not args.grid:
        ap.error(
            "--ab compares against --lateral/--max-degree/--cull-slots/--train-family: give at "
            "least one of them"
        )
    args.n_max_list = None
    if args.n_max is not None:
        try:
            args.n_max_list = [int(v) for v in args.n_max.split(",") if v.strip()]
        except ValueError:
            ap.error(f"--n-max {args.n_max!r}: expected comma-separated integers, e.g. 50,100")
        if not args.n_max_list or len(set(args.n_max_list)) != len(args.n_max_list):
            ap.error(f"--n-max {args.n_max!r}: give distinct capacities, e.g. 25,50,100")
        if args.ab or args.grid:
            ap.error("--n-max is a scan of its own: leave out --ab and --grid")
        if args.devices > 1:
            ap.error("--n-max runs on one device: leave out --devices")
        if any(s.split("=", 1)[0].strip() in ("controller.n_max", "n_max") for s in args.set):
            ap.error("--n-max sets controller.n_max itself: leave it out of --set")
        from dcsjax.validation import ConfigError
        from experiments.avoidance.config import resolve_config

        for v in args.n_max_list:  # the config's own range check, before anything compiles
            try:
                resolve_config(None, [f"controller.n_max={v}"])
            except ConfigError as e:
                ap.error(f"--n-max: {e}")
    if args.ab and args.devices > 1:
        ap.error("--ab runs on one device: leave out --devices")
    for name in ("steps", "repeats", "profile_batch", "profile_steps", "profile_warmup"):
        v = getattr(args, name)
        if v is not None and v < (10 if name in ("steps", "profile_warmup") else 1):
            ap.error(f"--{name.replace('_', '-')} = {v} is too small")
    return args


def main(argv=None) -> dict:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parse_args(argv)
    log = (lambda m: None) if args.quiet else (lambda m: print(m, file=sys.stderr, flush=True))
    sets = args.set if args.ab else [*args.set, *args.b_sets]
    out = {
        "machine": machine_info(" ".join([PROG, *argv])),
        "setup": {
            "world": "training",
            "sonar": "realistic (default config)",
            "trials_buffer": args.trials,
            "config_overrides": sets,
            "repeats": args.repeats,
            "note": "Program.chunk(..., 'sim_train', n_steps, learn=True, record=True) as train()",
        },
    }

    def each_seed_count(bench, *extra):
        """``bench(n, steps, repeats, trials, *extra, log)`` for every ``--seeds`` count."""
        return [
            bench(n, args.steps or default_steps(n), args.repeats, args.trials, *extra, log)
            for n in args.seed_list
        ]

    if args.grid:
        out["ab"] = [
            bench_sweep_ab(
                args.grid, n, args.steps or default_steps(n), args.repeats, args.trials, sets, log
            )
            for n in args.seed_list
        ]
    elif args.ab:
        out["ab"] = each_seed_count(bench_ab, sets, [*sets, *args.b_sets])
    if args.n_max_list:
        out["capacity"] = each_seed_count(bench_capacity, args.n_max_list, sets)
    scan = args.ab or bool(args.n_max_list)
    if args.numpy_steps and not scan:
        log(f"NumPy reference: {args.numpy_steps} steps of one seed")
        out["numpy_one_seed"] = bench_numpy(args.numpy_steps, args.trials, sets)
    rows = []
    for n in [] if scan else args.seed_list:
        steps = args.steps or default_steps(n)
        row = bench_jax(n, steps, args.repeats, args.trials, sets, log, args.devices)
        if args.numpy_steps:
            row["ratio_to_numpy"] = row["agent_steps_per_s"] / out["numpy_one_seed"]["steps_per_s"]
        rows.append(row)
    if rows:
        out["jax"] = rows
    if args.profile:
        out["profile"] = profile(
            args.profile_batch,
            args.profile_steps,
            args.repeats,
            args.trials,
            args.profile_warmup,
            sets,
            log,
        )
    if args.end_to_end:
        out["end_to_end"] = end_to_end(args.e2e_seeds, args.e2e_trials, sets, log)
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
