"""The command line of ``python -m experiments.sweep`` (the console script ``dcsjax-sweep``): a
grid of traced hyper-parameters × seeds as one vmapped program.

    python -m experiments.sweep --grid reinforce.beta_mu=1e-3,3e-3,1e-2 \\
        --grid reinforce.beta_sigma=logspace:-4:-2:5 --seeds 64 --trials 5000 --out runs/lr
"""

from __future__ import annotations

import json
import sys

from dcsjax.validation import ConfigError, check_int, check_real
from experiments.avoidance.cli import add_config_args, config_from_args, parser, run_cli
from experiments.avoidance.grid import parse_grid
from experiments.sweep.plan import make_plan, sweep_record
from experiments.sweep.runner import run_sweep


def parse_args(argv):
    ap = parser(
        "python -m experiments.sweep",
        "Sweep a grid of traced hyper-parameters of the avoidance experiment: every grid point "
        "x seed in one vmapped program, sharded over the local devices. Options as in "
        "experiments.avoidance, plus --grid (any traced key listed below).",
    )
    add_config_args(ap)
    ap.add_argument(
        "--grid",
        action="append",
        default=[],
        metavar="KEY=SPEC",
        help="a grid axis: key=v1,v2,... | key=logspace:a:b:n | key=linspace:a:b:n "
        "(repeat for more axes; keys as for --set)",
    )
    ap.add_argument(
        "--max-memory",
        type=float,
        metavar="GIB",
        help="memory budget per program (default: half the device/host memory)",
    )
    ap.add_argument(
        "--devices", type=int, help="use at most this many local devices (default: all)"
    )
    ap.add_argument(
        "--part",
        metavar="I/N",
        help="run part I of N (0-based) of the grid points; writes OUT/part-I-of-N/",
    )
    ap.add_argument(
        "--distributed",
        action="store_true",
        help="call jax.distributed.initialize; process I of N runs part I/N",
    )
    ap.add_argument("--coordinator", help="jax.distributed coordinator address host:port")
    ap.add_argument("--num-processes", type=int, help="jax.distributed process count")
    ap.add_argument("--process-id", type=int, help="jax.distributed process id")
    ap.add_argument(
        "--dry-run", action="store_true", help="validate and print the plan; compile nothing"
    )
    return ap.parse_args(argv)


def _part(args) -> tuple[int, int]:
    if args.part is None:
        return (0, 1)
    try:
        i, n = (int(t) for t in args.part.split("/"))
    except ValueError:
        raise ConfigError(f"--part {args.part!r}: expected I/N, e.g. 0/4") from None
    return (i, n)


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    return run_cli(_main, parse_args(argv), argv)


def _main(args, argv) -> int:
    if args.devices is not None:
        check_int("--devices", args.devices, lo=1, hi=1_000_000)
    if args.max_memory is not None:
        check_real("--max-memory", args.max_memory, lo=0.0, hi=1e9, lo_open=True)
    part = _part(args)
    if args.distributed:
        if args.part is not None:
            raise ConfigError("--distributed assigns the parts itself; drop --part")
        import jax

        kw = {
            k: v
            for k, v in {
                "coordinator_address": args.coordinator,
                "num_processes": args.num_processes,
                "process_id": args.process_id,
            }.items()
            if v is not None
        }
        jax.distributed.initialize(**kw)
        part = (jax.process_index(), jax.process_count())
    base = config_from_args(args)
    plan = make_plan(base, parse_grid(args.grid), part, args.max_memory, args.devices)
    if args.print_config:
        print(json.dumps({"config": base, "sweep": sweep_record(plan)}, indent=1))
        return 0
    print(plan.describe(), flush=True)
    if args.dry_run:
        return 0
    if args.out is None:
        raise ConfigError("--out is required")
    run_sweep(
        base,
        plan,
        args.out,
        resume=args.resume,
        overwrite=args.overwrite,
        plots=not args.no_plots,
        log=lambda m: print(m, flush=True),
        argv=argv,
        handle_sigint=True,
    )
    return 0
