"""Command-line plumbing of the experiment programs (``python -m experiments.avoidance``,
``python -m experiments.sweep``): options generated from the configuration schema, one-line
errors with exit code 2, Ctrl-C, XLA host devices.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
from pathlib import Path

from dcsjax.validation import ConfigError, check_int
from experiments.avoidance.config import SCHEMA, describe_keys, resolve_config

# the options that are shortcuts for a configuration key: option -> (section, key)
SHORTCUTS = {
    "seeds": ("run", "seeds"),
    "trials": ("run", "trials"),
    "sonar": ("sim", "sonar"),
    "world": ("run", "world"),
    "test_world": ("run", "test_world"),
    "rules": ("controller", "rules"),
    "chunk_steps": ("run", "chunk_steps"),
    "eval_steps": ("run", "eval_steps"),
    "root_seed": ("run", "root_seed"),
}
KEYS_EPILOG = (
    "configuration keys for --set/--config (section.key, or the bare key where it is unique; "
    "static keys fix shapes and recompile, traced keys are sweepable):\n  "
    + describe_keys().replace("\n", "\n  ")
)


def add_config_args(ap: argparse.ArgumentParser) -> None:
    """The options shared by the experiment programs (the experiment and the sweep)."""
    ap.add_argument("--out", type=Path, help="results directory")
    for opt, (sec, key) in SHORTCUTS.items():
        k = SCHEMA[sec][key]
        kw = {"choices": list(k.choices)} if k.kind == "choice" else {}
        if k.kind == "int":
            kw["type"] = int
        also = " and controller.init=rules" if opt == "rules" else ""
        ap.add_argument(
            "--" + opt.replace("_", "-"),
            dest=opt,
            help=f"{k.help or k.dotted} (--set {k.dotted}{also}; default {json.dumps(k.default)})",
            **kw,
        )
    ap.add_argument("--config", help="JSON config file: {section: {key: value}} or {key: value}")
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override one configuration key (listed below), e.g. --set beta_mu=5e-4 "
        "--set dcs.d=0.8",
    )
    ap.add_argument("--resume", action="store_true", help="continue a killed run in --out")
    ap.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    ap.add_argument("--no-plots", action="store_true", help="skip the plots")
    ap.add_argument("--print-config", action="store_true", help="print the resolved config")
    ap.add_argument(
        "--cpu-devices",
        type=int,
        metavar="N",
        help="on the CPU backend, run as N XLA host devices and split the runs over them "
        "(faster on a multi-core CPU; results equal runs in batches of runs/N)",
    )
    ap.add_argument("--debug", action="store_true", help="show tracebacks on errors")


def config_from_args(args) -> dict:
    opts = {f"{sec}__{key}": getattr(args, opt) for opt, (sec, key) in SHORTCUTS.items()}
    if args.rules is not None:  # --rules FILE: start from the rules in FILE
        opts["controller__init"] = "rules"
    return resolve_config(args.config, args.set, **opts)


def parser(prog: str, description: str) -> argparse.ArgumentParser:
    """An argument parser whose ``--help`` ends with the list of configuration keys."""
    return argparse.ArgumentParser(
        prog=prog,
        description=description,
        epilog=KEYS_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )


def run_cli(fn, args, argv) -> int:
    """Run ``fn(args, argv)``: one readable line and exit code 2 on a bad input or a file
    problem (a traceback only with ``--debug``), 130 on Ctrl-C."""
    try:
        if args.cpu_devices is not None:
            use_cpu_devices(args.cpu_devices)
        return fn(args, argv)
    except (ConfigError, FileExistsError, FileNotFoundError, PermissionError, OSError) as e:
        if args.debug:
            raise
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted: the last checkpoint is kept; continue with --resume", file=sys.stderr)
        return 130


CPU_DEVICES_FLAG = "--xla_force_host_platform_device_count"


def use_cpu_devices(n: int) -> None:
    """Expose ``n`` XLA host devices; the programs split their runs over them (``--cpu-devices``).

    **[decision]** Opt-in, not the default: the split changes each device's batch shape, and
    XLA's CPU code may round the last bit of an update differently per batch shape (see the
    docs/reliability.md), so a default tied to the machine's core count would make the same
    command give other (equally valid) trajectories on another machine. On the 2-core
    development machine two devices made the training step 1.7x faster at 1024 seeds
    (``python -m experiments.bench.train --devices 2``), because XLA's own threading of the
    many small per-step operations keeps two cores only partly busy.

    Sets ``XLA_FLAGS`` before JAX starts its backend; refuses a conflicting flag already in
    ``XLA_FLAGS`` and a JAX whose CPU backend was started with another device count. Does
    nothing when JAX runs on an accelerator (the flag concerns the host platform only).
    """
    check_int("--cpu-devices", n, lo=1, hi=1024)
    flags = os.environ.get("XLA_FLAGS", "")
    have = re.search(CPU_DEVICES_FLAG + r"=(\d+)", flags)
    if have and int(have.group(1)) != n:
        raise ConfigError(
            f"--cpu-devices {n} conflicts with XLA_FLAGS {have.group(0)}: drop one of them"
        )
    if not have:
        os.environ["XLA_FLAGS"] = f"{flags} {CPU_DEVICES_FLAG}={n}".strip()
    import jax

    if jax.default_backend() == "cpu" and jax.local_device_count() != n:
        raise ConfigError(
            f"--cpu-devices {n}: JAX's CPU backend was already started with "
            f"{jax.local_device_count()} device(s) in this process; set XLA_FLAGS="
            f"{CPU_DEVICES_FLAG}={n} before JAX starts"
        )


# ---------------------------------------------------------------------------------------------
# python -m experiments.avoidance
# ---------------------------------------------------------------------------------------------

PROG = "python -m experiments.avoidance"


def parse_args(argv):
    ap = parser(
        PROG,
        "Train the DCS REINFORCE controller for Labmate collision avoidance over many seeds in "
        "one vmapped program (paper §4). From Python: experiments.avoidance.train(...).",
    )
    add_config_args(ap)
    ap.add_argument(
        "--explain",
        type=int,
        metavar="SEED",
        help="print the trained controller of SEED (in --out) as fuzzy rules",
    )
    return ap.parse_args(argv)


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    return run_cli(_main, parse_args(argv), argv)


def _main(args, argv) -> int:
    from experiments.avoidance.api import train
    from experiments.avoidance.datasets import explain

    if args.explain is not None:
        if args.out is None:
            raise ConfigError("--explain needs --out (the results directory)")
        print(explain(args.out, args.explain))
        return 0
    cfg = config_from_args(args)
    if args.print_config:
        print(json.dumps(cfg, indent=1))
        return 0
    if args.out is None:
        raise ConfigError("--out is required")
    ds = train(
        cfg,
        args.out,
        resume=args.resume,
        overwrite=args.overwrite,
        plots=not args.no_plots,
        handle_sigint=True,
        argv=argv,
    )
    print(json.dumps(json.loads(ds.attrs["summary"]), indent=1))
    return 0
