"""The learners' throughput with learning, one after the other on one machine: the paper's DCS
REINFORCE (:mod:`experiments.avoidance`) and rejax's PPO and SAC (:mod:`experiments.baselines`)
on the same task and seed count, in alternating rounds so that the machine's drift hits every
learner alike. Needs the ``baselines`` extra for PPO and SAC.

    python -m experiments.bench.learners --seeds 32 --out runs/bench/learners.json

Each learner is built from one configuration (default: the best setting, realistic sonar) and
``--seeds`` seeds in one vmapped program. One chunk compiles and warms it; then ``--rounds``
rounds each time one chunk of every learner, one after the other. A chunk is
``--dcs-steps`` loop iterations of the DCS program (its trial records and learning included,
no evaluation), or one chunk of a baseline of ``--ppo-env-steps`` / ``--sac-env-steps`` env
steps per seed (PPO's whole iterations; the replay buffer of SAC filling as training goes).

Env steps are driving steps, as both learners' budgets count them: for DCS the steps of the
trials in its records plus those of the trials in progress (the orientation behaviour that
starts a trial is not one), for a baseline its env counters. The JSON gives, per learner, the
env steps per second of every round and their median, the parameters per seed and the bytes of
one seed's training state (DCS: without its trial records, counted apart), and the machine.
[decision] The ratios between learners within one run are the result; an absolute number holds
for this machine, load and seed count only.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax
import numpy as np

from dcsjax.validation import ConfigError, check_int
from experiments.bench.measure import machine_info

LEARNERS = ("dcs", "ppo", "sac")
# [decision] the best setting of docs/results.md: the task the comparison is made on
BEST = (
    "reward.progress=20",
    "reinforce.gamma=0.97",
    "reinforce.beta_mu=1e-4",
)


def driving_steps(carry) -> float:
    """All runs' driving steps so far: their recorded trials' plus those of the trials in
    progress (the DCS program's accumulator)."""
    recorded = np.nansum(np.clip(np.asarray(carry["buffer"]["steps"], np.float64), 0, None))
    return float(recorded + np.asarray(carry["acc"]["steps"], np.float64).sum())


class DCSSide:
    """One DCS program on ``cfg``'s seeds: ``run()`` trains one chunk, returns its env steps."""

    name = "dcs"

    def __init__(self, cfg: dict, n_steps: int):
        from experiments.avoidance import resolve

        self.setup = resolve(cfg, n_devices=1)
        self.n_steps = n_steps
        self.keys = self.setup.keys("train")
        self.carry = jax.block_until_ready(
            self.setup.program.init(self.setup.run_keys, self.setup.params)
        )

    def run(self) -> float:
        before = driving_steps(self.carry)
        self.carry = jax.block_until_ready(
            self.setup.program.chunk(
                self.carry,
                self.keys,
                self.setup.params,
                "sim_train",
                n_steps=self.n_steps,
                learn=True,
                record=True,
            )
        )
        return driving_steps(self.carry) - before

    def sizes(self, n_seeds: int) -> dict:
        from experiments.avoidance.summary import training_sizes

        return training_sizes(jax.device_get(self.carry), n_seeds)


class BaselineSide:
    """One rejax learner's chunks on ``cfg``'s task (:mod:`experiments.baselines.run`)."""

    def __init__(self, algo: str, cfg: dict, env_steps: int):
        from experiments.avoidance import streams
        from experiments.baselines import run as BR

        self.name = algo
        self.settings = BR.make_settings(algo, env_steps=env_steps, checks=1)
        t = BR.task(cfg)
        self.progs = BR.Programs(t, BR.make_algo(t, cfg, self.settings))
        self.ts = jax.block_until_ready(
            self.progs.init(streams.stream(t.setup.run_keys, "baseline"))
        )
        self.per_chunk = BR.chunk_steps(self.settings) * cfg["run"]["seeds"]
        self._br = BR

    def run(self) -> float:
        self.ts = jax.block_until_ready(self.progs.chunk(self.ts))
        return float(self.per_chunk)

    def sizes(self, n_seeds: int) -> dict:
        return {
            "parameters_per_seed": self._br.n_parameters(self.ts),
            "state_bytes_per_seed": float(self._br.state_bytes(self.ts)),
        }


def measure(sides: list, rounds: int, log) -> dict:
    """A warm-up chunk of every side (compiling it), then ``rounds`` rounds of one chunk each:
    ``{name: {"env_steps_per_second": [...], "compile_and_first_chunk_seconds": s}}``."""
    out = {}
    for s in sides:
        t0 = time.perf_counter()
        s.run()
        out[s.name] = {"compile_and_first_chunk_seconds": time.perf_counter() - t0, "rounds": []}
        log(
            f"{s.name}: compiled and warm in {out[s.name]['compile_and_first_chunk_seconds']:.1f} s"
        )
    for r in range(rounds):
        for s in sides:
            t0 = time.perf_counter()
            steps = s.run()
            dt = time.perf_counter() - t0
            out[s.name]["rounds"].append({"env_steps": steps, "seconds": dt})
            log(f"round {r + 1}/{rounds} {s.name}: {steps / dt:,.0f} env steps/s ({dt:.1f} s)")
    return out


def parse_args(argv):
    ap = argparse.ArgumentParser(
        prog="python -m experiments.bench.learners",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--seeds", type=int, default=32, help="seeds in each learner's program")
    ap.add_argument("--learners", default="dcs,ppo,sac", help="comma-separated, of dcs,ppo,sac")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--dcs-steps", type=int, default=5000, help="DCS loop iterations per chunk")
    ap.add_argument("--ppo-env-steps", type=int, default=16384, help="PPO env steps per seed")
    ap.add_argument("--sac-env-steps", type=int, default=512, help="SAC env steps per seed")
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="configuration over the best setting (as for experiments.avoidance)",
    )
    ap.add_argument("--out", type=Path, help="also write the JSON here")
    return ap.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        learners = [x.strip() for x in args.learners.split(",") if x.strip()]
        bad = [x for x in learners if x not in LEARNERS]
        if bad or not learners:
            raise ConfigError(f"--learners = {args.learners!r}: each must be one of {LEARNERS}")
        check_int("--seeds", args.seeds, lo=1, hi=1 << 20)
        check_int("--rounds", args.rounds, lo=1, hi=1000)
        check_int("--dcs-steps", args.dcs_steps, lo=1, hi=10**7)
        check_int("--ppo-env-steps", args.ppo_env_steps, lo=1, hi=10**9)
        check_int("--sac-env-steps", args.sac_env_steps, lo=1, hi=10**9)
        from experiments.avoidance import resolve_config

        cfg = resolve_config(
            None,
            [*BEST, "sim.sonar=realistic", *args.set],
            seeds=args.seeds,
            chunk_steps=args.dcs_steps,
        )
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    log = lambda m: print(m, file=sys.stderr, flush=True)  # noqa: E731
    steps = {"ppo": args.ppo_env_steps, "sac": args.sac_env_steps}
    try:
        sides = [
            DCSSide(cfg, args.dcs_steps) if x == "dcs" else BaselineSide(x, cfg, steps[x])
            for x in learners
        ]
    except ImportError as e:
        print(
            f"error: {e.name}: PPO and SAC need the baselines extra: "
            "pip install 'dcsjax[baselines]'",
            file=sys.stderr,
        )
        return 2
    rec = measure(sides, args.rounds, log)
    for s in sides:
        r = rec[s.name]
        rates = [x["env_steps"] / x["seconds"] for x in r["rounds"]]
        r["env_steps_per_second"] = rates
        r["env_steps_per_second_median"] = float(np.median(rates))
        r.update(s.sizes(args.seeds))
        if s.name != "dcs":
            r["settings"] = s.settings
    base = rec.get("dcs", {}).get("env_steps_per_second_median")
    if base:
        for name in learners:
            rec[name]["relative_to_dcs"] = rec[name]["env_steps_per_second_median"] / base
    out = {
        "benchmark": "learners",
        "seeds": args.seeds,
        "rounds": args.rounds,
        "config_sets": [*BEST, "sim.sonar=realistic", *args.set],
        "learners": rec,
        "machine": machine_info(
            "python -m experiments.bench.learners " + " ".join(argv or sys.argv[1:])
        ),
    }
    text = json.dumps(out, indent=1)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
