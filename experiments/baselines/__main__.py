"""``python -m experiments.baselines``: a PPO or SAC baseline (rejax) on a DCS run's task.

The task (worlds, sonar, reward, discount, trial protocol, seeds, evaluation) is an
:mod:`experiments.avoidance` configuration, given as for that program (``--config``,
``--set``, ``--seeds``, ``--root-seed``, ...) or taken from a finished DCS run with ``--like
RUN`` (its configuration, and its env steps per seed as the budget unless ``--env-steps``
gives one). ``--hp KEY=VALUE`` sets a rejax hyper-parameter over the preset (see
:data:`experiments.baselines.run.PRESETS`).
"""

from __future__ import annotations

import json
import sys

from dcsjax.validation import ConfigError
from experiments.avoidance.cli import (
    SHORTCUTS,
    add_config_args,
    config_from_args,
    parser,
    run_cli,
)
from experiments.baselines.run import PRESETS, PROG


def parse_args(argv):
    ap = parser(
        PROG,
        "Train a PPO or SAC baseline (rejax) on the task of a DCS configuration, vmapped over "
        "seeds, with the DCS run's periodic checks and final evaluation. Hyper-parameter "
        "presets: " + "; ".join(f"{a}: {json.dumps(p)}" for a, p in PRESETS.items()),
    )
    ap.add_argument("--algo", required=True, choices=sorted(PRESETS), help="the learner")
    ap.add_argument(
        "--like",
        metavar="RUN",
        help="a finished DCS run: its configuration is the task's (options and --set override "
        "it) and its env steps per seed the budget",
    )
    ap.add_argument("--env-steps", type=int, help="env steps per seed (default: --like's)")
    ap.add_argument(
        "--budget-fraction",
        type=float,
        default=1.0,
        help="the share of --like's env steps to run (e.g. 0.1 or 0.333; default 1)",
    )
    ap.add_argument(
        "--checks", type=int, default=50, help="chunks, with a periodic check after each"
    )
    ap.add_argument(
        "--hp",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a rejax hyper-parameter over the preset, e.g. --hp learning_rate=3e-4",
    )
    add_config_args(ap)
    args = ap.parse_args(argv)
    if args.cpu_devices is not None:
        # the learner's program vmaps rejax's train over the seeds on one device; splitting
        # them over host devices is not built (and JAX is started by the imports above)
        ap.error(
            f"--cpu-devices {args.cpu_devices}: a baseline run is one program on one device "
            "(rejax's train vmapped over the seeds); drop the option"
        )
    return args


def _config(args) -> dict:
    if args.like is None:
        return config_from_args(args)
    from experiments.avoidance.config import resolve_config
    from experiments.avoidance.datasets import read_config

    opts = {f"{s}__{k}": getattr(args, o) for o, (s, k) in SHORTCUTS.items()}
    return resolve_config(args.config, args.set, base=read_config(args.like), **opts)


def _main(args, argv) -> int:
    from experiments.baselines.run import budget_of, make_settings, parse_value, train

    cfg = _config(args)
    hyper = {}
    for item in args.hp:
        key, sep, value = item.partition("=")
        if not sep:
            raise ConfigError(f"--hp {item!r}: expected KEY=VALUE")
        hyper[key.strip()] = parse_value(value.strip())
    if args.env_steps is None and args.like is None:
        raise ConfigError("give the budget: --env-steps N, or --like RUN (a DCS run's)")
    steps = args.env_steps
    if steps is None:
        steps = budget_of(args.like, args.budget_fraction)
    settings = make_settings(args.algo, steps, args.checks, **hyper)
    if args.print_config:
        print(json.dumps({"config": cfg, "baseline": settings}, indent=1))
        return 0
    if args.out is None:
        raise ConfigError("--out is required")
    ds = train(cfg, settings, args.out, resume=args.resume, overwrite=args.overwrite, argv=argv)
    print(json.dumps(json.loads(ds.attrs["summary"]), indent=1))
    return 0


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    return run_cli(_main, parse_args(argv), argv)


if __name__ == "__main__":
    sys.exit(main())
