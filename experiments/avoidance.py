"""The paper's experiment: REINFORCE + adaptive critic in one DCS learns collision avoidance
for a simulated TRC Labmate — hundreds of seeds in one vmapped, jit-compiled program.

    python -m experiments.avoidance --seeds 64 --trials 10000 --sonar realistic --out runs/x

Paper §4: eight sonar readings in, forward velocity and turn rate out; reinforcement
``r(t) = Ψ(s_t) − Ψ(s_{t−1})`` from the four front sonars (eqs. 17–18), ``−100`` when a
collision ends the trial; trials of at most 200 steps in the training world; the controller
starts from the single rule of eq. (16). Every seed trains until it has completed ``--trials``
trials; after each chunk all seeds are evaluated in the *test* world with learning frozen.

**"Learned"** (our criterion **[decision]**): at an evaluation in the test world, with learning
frozen, the robot drives with a mean forward speed of at least ``criterion.speed`` m/s *and* at
most ``criterion.collisions_per_100m`` collisions per 100 m travelled. Standing still and
spinning in place move (almost) no distance, so they fail the speed term; driving into walls
fails the collision term. ``trials_to_criterion`` is the training-trial count at the first
evaluation that meets it; ``learned`` is whether the *final* evaluation meets it.

Each loop iteration is one controller step: the agent sees ``s_t`` with the reinforcement of its
previous action, learns, and acts; the simulator then either drives (``step_core``) or, when the
trial has just ended, runs the orientation behaviour in a separate compacted pass over only the
robots that need it (DESIGN §9: under ``vmap`` a ``cond`` would run it for every robot). Per-trial
metrics are accumulated in the loop and written once per trial (memory O(seeds × trials)).
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import difflib
import functools
import json
import math
import os
import platform
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

# ---------------------------------------------------------------------------------------------
# Configuration: sections of keys named after the paper's symbols where it has one
# ---------------------------------------------------------------------------------------------

DEFAULTS: dict[str, dict[str, Any]] = {
    "reinforce": {  # eqs. 11-14 (traced)
        "beta": 0.02,
        "beta_mu": 1e-4,
        "beta_sigma": 1e-5,
        "gamma": 0.9,
        "lambda_": 1.0,
        "sigma_min": 0.02,
        "sigma_max": 5.0,
        "value_bound": 1e4,
        "insert_interval": 200.0,
    },
    "dcs": {  # eqs. 4, 8, 15 and insertion (traced)
        "d": 1.0,
        "alpha": 0.9,
        "theta": 0.05,
        "eps_b": 0.01,
        "eps_n": 0.001,
        "resource_decay": 0.999,
        "err_threshold": 5e4,
        "act_threshold": 0.1,
    },
    "controller": {  # static shape / rule choices, and the eq. 16 prior rule
        "n_max": 100,
        "kohonen": "modulated",
        "v0": 0.3,
        "sigma_v0": 0.1,
        "sigma_w0": 0.3,
    },
    "sim": {  # simulator (traced, except sonar which picks a preset)
        "sonar": "realistic",
        "noise": None,
        "cone_width": None,
        "v_max": None,
        "omega_max": None,
        "x_min": None,
        "x_max": None,
    },
    "reward": {"collision": -100.0},  # eq. 17-18 and r_final
    # [decision] calibrated against the hand-coded wanderer of sim.render (0.41-0.46 m/s and
    # 0-6.4 collisions per 100 m in the training world; 1.7-57 in the test world, 8 seeds)
    "criterion": {"speed": 0.1, "collisions_per_100m": 5.0},
    "run": {
        "seeds": 16,
        "trials": 1000,
        "root_seed": 0,
        "chunk_steps": 10_000,
        "eval_steps": 1500,
        "max_steps": 0,  # 0: trials * 201 + 1
        "world": None,
        "test_world": None,
        "max_segments": 64,
    },
}

RANGES = {  # (lo, hi, lo_open, hi_open) for values checked here (the rest by the libraries)
    ("controller", "v0"): (0.0, 5.0, False, False),
    ("controller", "sigma_v0"): (0.0, 10.0, True, False),
    ("controller", "sigma_w0"): (0.0, 10.0, True, False),
    ("reward", "collision"): (-1e6, 0.0, False, False),
    ("criterion", "speed"): (0.0, 10.0, False, False),
    ("criterion", "collisions_per_100m"): (0.0, 1e6, False, False),
}
INTS = {
    ("controller", "n_max"): (1, 100_000),
    ("run", "seeds"): (1, 1_000_000),
    ("run", "trials"): (1, 10_000_000),
    ("run", "root_seed"): (0, 2**31 - 1),
    ("run", "chunk_steps"): (10, 10_000_000),
    ("run", "eval_steps"): (0, 10_000_000),
    ("run", "max_steps"): (0, 2**31 - 1),
    ("run", "max_segments"): (4, 100_000),
}


def _all_keys() -> dict[str, tuple[str, str]]:
    """Bare key -> (section, key) for keys that are unique across sections."""
    out: dict[str, list] = {}
    for sec, d in DEFAULTS.items():
        for k in d:
            out.setdefault(k, []).append((sec, k))
    return {k: v[0] for k, v in out.items() if len(v) == 1}


def _parse_value(text: str):
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text  # a bare string, e.g. sonar=ideal


def resolve_key(key: str) -> tuple[str, str]:
    """``section.key`` or a bare paper-symbol key (``beta_mu``) → ``(section, key)``; an unknown
    key raises :class:`ConfigError` with a "did you mean"."""
    from dcsjax.validation import ConfigError

    if "." in key:
        sec, k = key.split(".", 1)
        if sec not in DEFAULTS:
            hint = difflib.get_close_matches(sec, list(DEFAULTS), n=1)
            extra = f"; did you mean {hint[0]!r}?" if hint else ""
            raise ConfigError(f"unknown config section {sec!r} in {key!r}{extra}")
        if k not in DEFAULTS[sec]:
            hint = difflib.get_close_matches(k, list(DEFAULTS[sec]), n=1)
            extra = f"; did you mean '{sec}.{hint[0]}'?" if hint else ""
            raise ConfigError(f"unknown config key {key!r}{extra}")
        return sec, k
    keys = _all_keys()
    if key not in keys:
        hint = difflib.get_close_matches(key, list(keys), n=1)
        extra = f"; did you mean {hint[0]!r}?" if hint else ""
        raise ConfigError(f"unknown config key {key!r}{extra}")
    return keys[key]


def apply_setting(cfg: dict, key: str, value) -> None:
    """Set ``section.key`` or a bare paper-symbol key (``beta_mu``) to ``value``."""
    sec, k = resolve_key(key)
    cfg[sec][k] = value


def resolve_config(config_file: str | None = None, sets: list[str] = (), **cli) -> dict:
    """Defaults ← config file (JSON, sections or bare keys) ← command-line options ← ``--set``.
    Validated; raises :class:`ConfigError` naming the key and the allowed range."""
    from dcsjax.validation import ConfigError

    cfg = copy.deepcopy(DEFAULTS)
    if config_file:
        p = Path(config_file)
        if not p.exists():
            raise ConfigError(f"--config {p}: no such file")
        from dcsjax.results import read_json_object

        try:
            data = read_json_object(p, "a config file ({section: {key: value}} or {key: value})")
        except OSError as e:  # a directory, unreadable
            raise ConfigError(f"--config {p}: cannot read: {e.strerror or e}") from None
        for k, v in data.items():
            if isinstance(v, dict) and k in DEFAULTS:
                for kk, vv in v.items():
                    apply_setting(cfg, f"{k}.{kk}", vv)
            else:
                apply_setting(cfg, k, v)
    for k, v in cli.items():
        if v is not None:
            apply_setting(cfg, k, v)
    for s in sets:
        if "=" not in s:
            raise ConfigError(f"--set {s!r}: expected key=value")
        k, v = s.split("=", 1)
        apply_setting(cfg, k.strip(), _parse_value(v.strip()))
    validate_config(cfg)
    return cfg


def validate_config(cfg: dict) -> None:
    from dcsjax.validation import ConfigError, check_choice, check_int, check_real

    # every key holds one value: a list would reach the libraries as a batch of
    # hyper-parameters and fail at trace time (or broadcast silently); sweeps are
    # experiments.sweep's job (--grid)
    for sec, d in DEFAULTS.items():
        for k in d:
            v = cfg[sec][k]
            if isinstance(v, list | tuple | dict):
                raise ConfigError(
                    f"{sec}.{k} = {json.dumps(v)} must be a single value, not a "
                    f"{type(v).__name__} (sweep values with python -m experiments.sweep --grid)"
                )

    for (sec, k), (lo, hi) in INTS.items():
        check_int(f"{sec}.{k}", cfg[sec][k], lo=lo, hi=hi)
    for (sec, k), (lo, hi, lo_open, hi_open) in RANGES.items():
        check_real(f"{sec}.{k}", cfg[sec][k], lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open)
    check_choice("sim.sonar", cfg["sim"]["sonar"], ["realistic", "ideal"])
    check_choice("controller.kohonen", cfg["controller"]["kohonen"], ["modulated", "plain"])
    for k in ("world", "test_world"):
        w = cfg["run"][k]
        if w is not None and not isinstance(w, str):
            from dcsjax.validation import ConfigError

            raise ConfigError(f"run.{k} must be a path to a world JSON file, got {w!r}")
    # the libraries check their own fields (names prefixed like ReinforceParams.beta)
    build_params(cfg, check_only=True)


# ---------------------------------------------------------------------------------------------
# Building the static pieces and the traced parameters
# ---------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Static:
    """Everything that fixes shapes or the compiled program."""

    n_seeds: int
    trials: int
    chunk_steps: int
    eval_steps: int
    n_max: int
    kohonen: str
    max_segments: int
    # [decision] False: one set of hyper-parameters shared by every seed (broadcast, in_axes
    # None). True: every leaf of the traced parameters has a leading run axis (a sweep: grid
    # points x seeds flattened into one batch), vmapped with in_axes 0.
    batched: bool = False
    # > 1: the run axis is split over this many local devices with ``jax.shard_map``; each
    # device runs its own slice (no communication: runs are independent).
    n_devices: int = 1


def static_of(cfg: dict) -> Static:
    r, c = cfg["run"], cfg["controller"]
    return Static(
        n_seeds=r["seeds"],
        trials=r["trials"],
        chunk_steps=r["chunk_steps"],
        eval_steps=r["eval_steps"],
        n_max=c["n_max"],
        kohonen=c["kohonen"],
        max_segments=r["max_segments"],
    )


def load_worlds(cfg: dict):
    import sim

    ms = cfg["run"]["max_segments"]
    train = (
        sim.load_world(cfg["run"]["world"], max_segments=ms)
        if cfg["run"]["world"]
        else sim.training_world(ms)
    )
    test = (
        sim.load_world(cfg["run"]["test_world"], max_segments=ms)
        if cfg["run"]["test_world"]
        else sim.test_world(ms)
    )
    # [decision] run.max_segments is the capacity a world may use; each world is stored in
    # the fewest slots (a multiple of 8) that hold it, which only makes the simulator faster
    # (bit-identical results, see sim.fit_world)
    return sim.fit_world(train), sim.fit_world(test)


def build_params(cfg: dict, check_only: bool = False):
    """Traced parameters: ``{"agent", "sim_train", "sim_test", "reward", "criterion"}``."""
    import jax.numpy as jnp

    import sim
    from dcsjax.network import DCSParams
    from dcsjax.reinforce import ReinforceParams

    agent = ReinforceParams.create(dcs=DCSParams.create(**cfg["dcs"]), **cfg["reinforce"])
    s = {k: v for k, v in cfg["sim"].items() if k != "sonar" and v is not None}
    train, test = load_worlds(cfg)
    sim_train, sim_test = (
        sim.make_params(
            w, sonar=cfg["sim"]["sonar"], config=sim.SimConfig(max_segments=w.max_segments), **s
        )
        for w in (train, test)
    )
    if check_only:
        return None
    f32 = lambda v: jnp.asarray(v, jnp.float32)  # noqa: E731
    return {
        "agent": agent,
        "sim_train": sim_train,
        "sim_test": sim_test,
        "reward": {"collision": f32(cfg["reward"]["collision"])},
        "criterion": {k: f32(v) for k, v in cfg["criterion"].items()},
        "prior": {k: f32(cfg["controller"][k]) for k in ("v0", "sigma_v0", "sigma_w0")},
    }


# ---------------------------------------------------------------------------------------------
# The training program
# ---------------------------------------------------------------------------------------------

TRIAL_VARS = (
    "collided",
    "steps",
    "reinforcement",
    "td_error",
    "units",
    "distance",
    "speed",
    "sigma_v",
    "sigma_w",
)


def psi(readings, p_sim):
    """Eqs. (17)-(18): ``Ψ(s) = Σ c_i φ(s_i)/Σ c_i``, ``φ(x) = sqrt((x − x_min)/(x_max − x_min))``
    with ``c_i = 1`` for the front sonars (the simulator's trigger mask, sonars 0-3)."""
    import jax.numpy as jnp

    phi = jnp.sqrt(jnp.clip((readings - p_sim.x_min) / (p_sim.x_max - p_sim.x_min), 0.0, 1.0))
    c = p_sim.trigger_mask.astype(jnp.float32)
    return jnp.sum(c * phi) / jnp.sum(c)


ACC = ("steps", "reinf", "td2", "tdn", "dist", "speed", "sv", "sw", "coll")


def fresh_carry(env, key, agent, p_sim, n_trials: int = 0) -> dict:
    """One robot's loop state at the start of a run: the robot reset in ``p_sim``'s world,
    ``agent`` with no previous action, empty accumulators, a trial buffer of ``n_trials``."""
    import jax.numpy as jnp

    obs, s = env.reset(key, p_sim)
    return {
        "agent": agent.replace(prev_valid=jnp.zeros((), bool), trace=jnp.zeros_like(agent.trace)),
        "sim": s,
        "reward": jnp.zeros((), jnp.float32),
        "done": jnp.zeros((), bool),
        "terminal": jnp.zeros((), bool),
        "psi": psi(obs, p_sim),
        "acc": {k: jnp.zeros((), jnp.float32) for k in ACC},
        "trial": jnp.zeros((), jnp.int32),
        "steps": jnp.zeros((), jnp.int32),
        "buffer": {k: jnp.full((n_trials,), jnp.nan, jnp.float32) for k in TRIAL_VARS}
        if n_trials
        else {},
    }


def trial_record(acc: dict, units):
    """The per-trial variables (:data:`TRIAL_VARS`) from a trial's accumulators."""
    import jax.numpy as jnp

    steps = jnp.maximum(acc["steps"], 1.0)
    return {
        "collided": acc["coll"],
        "steps": acc["steps"],
        "reinforcement": acc["reinf"],
        "td_error": acc["td2"] / jnp.maximum(acc["tdn"], 1.0),
        "units": jnp.asarray(units).astype(jnp.float32),
        "distance": acc["dist"],
        "speed": acc["speed"] / steps,
        "sigma_v": acc["sv"] / steps,
        "sigma_w": acc["sw"] / steps,
    }


@functools.lru_cache(maxsize=8)
def get_program(st: Static) -> Program:
    """One :class:`Program` (and so one compilation) per static configuration."""
    return Program(st)


class Program:
    """The compiled pieces for one static configuration (cached per :class:`Static`)."""

    def __init__(self, st: Static):
        import jax

        import sim
        from dcsjax.reinforce import ReinforceDCS

        self.st = st
        self.p_ax = 0 if st.batched else None  # vmap axis of the traced parameters
        self.ctl = ReinforceDCS(n_max=st.n_max, obs_dim=8, action_dim=2, kohonen=st.kohonen)
        self.env = sim.LabmateEnv(sim.SimConfig(max_segments=st.max_segments))
        self._chunks: dict = {}
        self.init = jax.jit(self._sharded(self._init, n_args=2))

    def _sharded(self, fn, n_args: int):
        """``fn(*run_batched_args, params)`` split over ``st.n_devices`` local devices along the
        run axis with ``jax.shard_map`` (identity for one device). Every argument but the last
        has a leading run axis; ``params`` has one too when ``st.batched``."""
        if self.st.n_devices <= 1:
            return fn
        import jax
        from jax.sharding import Mesh
        from jax.sharding import PartitionSpec as P

        mesh = Mesh(np.array(jax.local_devices()[: self.st.n_devices]), ("runs",))
        p_spec = P("runs") if self.st.batched else P()
        return jax.shard_map(
            fn,
            mesh=mesh,
            in_specs=(P("runs"),) * (n_args - 1) + (p_spec,),
            out_specs=P("runs"),
            check_vma=False,
        )

    def chunk(self, carry, keys, params, sim_key: str, n_steps: int, learn: bool, record: bool):
        """``n_steps`` loop iterations for every run (one compiled program per static choice)."""
        import jax

        k = (sim_key, n_steps, learn, record)
        if k not in self._chunks:
            f = functools.partial(
                self._chunk, sim_key=sim_key, n_steps=n_steps, learn=learn, record=record
            )
            self._chunks[k] = jax.jit(self._sharded(f, n_args=3))
        return self._chunks[k](carry, keys, params)

    # ---- state ------------------------------------------------------------------------------

    def _agent0(self, params):
        import jax.numpy as jnp

        from dcsjax import network as net

        pr = params["prior"]
        # eq. (16): one rule at the free-space (time-out) reading [decision: center = x_max]
        x_free = params["sim_train"].x_max
        st = net.init(self.ctl.config)
        st = st.replace(
            centers=st.centers.at[0].set(jnp.full((8,), x_free)),
            active=st.active.at[0].set(True),
            outputs={
                "mu": st.outputs["mu"].at[0].set(jnp.stack([pr["v0"], 0.0 * pr["v0"]])),
                "sigma": st.outputs["sigma"].at[0].set(jnp.stack([pr["sigma_v0"], pr["sigma_w0"]])),
                "value": st.outputs["value"],
            },
        )
        return self.ctl.init(state=st)

    def _init(self, seed_keys, params):
        """Per-run initial carry (vmapped over runs)."""
        import jax

        def one(key, p):
            k = jax.random.fold_in(key, 7)
            return fresh_carry(self.env, k, self._agent0(p), p["sim_train"], self.st.trials)

        return jax.vmap(one, in_axes=(0, self.p_ax))(seed_keys, params)

    # ---- one chunk of loop iterations over all seeds -------------------------------------------

    def _chunk(self, carry, keys, params, sim_key, n_steps: int, learn: bool, record: bool):
        """``n_steps`` iterations for every seed; ``keys[S, 2]`` per-run keys (step ``s`` of a
        run draws from ``fold_in(key, s)``, ``s`` counted in the carry)."""
        import jax
        import jax.numpy as jnp

        import sim as simlib

        ctl, env, target, p_ax = self.ctl, self.env, self.st.trials, self.p_ax
        p_sim = params[sim_key]
        p_agent = params["agent"]
        n = keys.shape[0]

        def body(c, t):
            # [decision] the step's key folds in the run's own step count, not the position in
            # the chunk, so the training records do not depend on the chunk size
            k = jax.vmap(lambda kk, s: jax.random.split(jax.random.fold_in(kk, s), 3))(
                keys, c["steps"]
            )
            k_agent, k_env, k_or = k[:, 0], k[:, 1], k[:, 2]
            active = c["trial"] < target if record else jnp.ones((n,), bool)
            # 1. the agent sees s_t and r(t), learns from δ(t), draws u_t
            step = functools.partial(ctl.step, grow=False)
            agent, u, info, req = jax.vmap(step, in_axes=(0, 0, 0, 0, 0, 0, p_ax, 0))(
                k_agent,
                c["agent"],
                c["sim"].readings,
                c["reward"],
                c["done"],
                c["terminal"],
                p_agent,
                active & learn,
            )
            # growth only for the agents that may insert (a compacted pass; the same result)
            agent = ctl.grow_where(agent, req, p_agent, params_axis=p_ax)
            acc = dict(c["acc"])
            had_prev = c["agent"].prev_valid
            acc["td2"] = acc["td2"] + jnp.where(had_prev, info.td_error**2, 0.0)
            acc["tdn"] = acc["tdn"] + had_prev.astype(jnp.float32)
            # 2. a trial that ended at s_t is recorded now (its last TD error included)
            done = c["done"]
            buf = c["buffer"]
            if record:
                rec = trial_record(acc, agent.net.n_units)
                write = done & active
                idx = jnp.where(write, c["trial"], target)  # out of range -> dropped
                buf = {
                    kname: jax.vmap(lambda b, i, v: b.at[i].set(v, mode="drop"))(
                        buf[kname], idx, rec[kname]
                    )
                    for kname in TRIAL_VARS
                }
            trial = c["trial"] + (done & active).astype(jnp.int32)
            acc = jax.tree.map(lambda a: jnp.where(done, 0.0, a), acc)
            # 3. the simulator: drive (not done) or orientation behaviour (done)
            lo = jnp.stack([p_sim.v_min, -p_sim.omega_max], axis=-1)  # [2] or [runs, 2]
            hi = jnp.stack([p_sim.v_max, p_sim.omega_max], axis=-1)
            u_exec = jnp.clip(u, lo, hi)  # clipping only for execution (eq. 10)
            term, _, cinfo, _ = jax.vmap(env.step_core, in_axes=(0, 0, 0, p_ax))(
                k_env, c["sim"], u_exec, p_sim
            )
            oriented, _ = simlib.orient_where(
                k_or, c["sim"], done, p_sim, env.config, params_axis=p_ax
            )
            new_sim = jax.tree.map(
                lambda a, b: jnp.where(done.reshape((n,) + (1,) * (a.ndim - 1)), a, b),
                oriented,
                term,
            )
            psi_new = jax.vmap(psi, in_axes=(0, p_ax))(new_sim.readings, p_sim)
            collision = cinfo["collision"] & ~done
            r = jnp.where(collision, params["reward"]["collision"], psi_new - c["psi"])
            r = jnp.where(done, 0.0, r)
            stepped = (~done).astype(jnp.float32)
            acc["steps"] = acc["steps"] + stepped
            acc["reinf"] = acc["reinf"] + r
            acc["dist"] = acc["dist"] + jnp.where(done, 0.0, cinfo["distance"])
            acc["speed"] = acc["speed"] + stepped * term.vel[:, 0]
            acc["sv"] = acc["sv"] + stepped * info.sigma[:, 0]
            acc["sw"] = acc["sw"] + stepped * info.sigma[:, 1]
            acc["coll"] = jnp.where(done, 0.0, collision.astype(jnp.float32))
            new = {
                "agent": agent,
                "sim": new_sim,
                "reward": r,
                "done": jnp.where(done, False, cinfo["done"]),
                "terminal": jnp.where(done, False, collision),
                "psi": psi_new,
                "acc": acc,
                "trial": trial,
                "steps": c["steps"] + 1,
                "buffer": buf,
            }
            return new, None

        out, _ = jax.lax.scan(body, carry, jnp.arange(n_steps))
        return out

    # ---- evaluation ----------------------------------------------------------------------------

    def evaluate(self, carry, keys, params):
        """Frozen controllers in the test world for ``eval_steps`` steps from its start pose.
        Returns per-run ``speed`` (m/s), ``collisions``, ``distance`` (m),
        ``collisions_per_100m`` and ``meets`` (the learned criterion)."""
        import jax

        if not hasattr(self, "_eval_jit"):
            self._eval_jit = jax.jit(self._sharded(self._eval_run, n_args=3))
        tot = self._eval_jit(carry["agent"], keys, params)
        return self._finish_eval(tot, params)

    def _eval_run(self, agents, keys, params):
        import jax
        import jax.numpy as jnp

        def start(key, agent, p):
            return fresh_carry(self.env, jax.random.fold_in(key, 11), agent, p["sim_test"])

        ev = jax.vmap(start, in_axes=(0, 0, self.p_ax))(keys, agents, params)

        # count collisions/distance with an accumulator outside the trial records
        def body(c, t):
            st, tot = c
            kt = jax.vmap(lambda k: jax.random.fold_in(k, t))(keys)
            st2 = self._chunk(st, kt, params, "sim_test", 1, False, False)
            coll = st2["terminal"] & ~st["done"]
            dist = st2["acc"]["dist"] - jnp.where(st["done"], 0.0, st["acc"]["dist"])
            tot = {
                "collisions": tot["collisions"] + coll.astype(jnp.float32),
                "distance": tot["distance"] + jnp.maximum(dist, 0.0),
                "steps": tot["steps"] + (~st["done"]).astype(jnp.float32),
            }
            return (st2, tot), None

        z = jnp.zeros(keys.shape[0], jnp.float32)
        (_, tot), _ = jax.lax.scan(
            body, (ev, {"collisions": z, "distance": z, "steps": z}), jnp.arange(self.st.eval_steps)
        )
        return tot

    def _finish_eval(self, tot, params):
        tot = {k: np.asarray(v) for k, v in tot.items()}
        dt = np.asarray(params["sim_test"].dt)  # a scalar, or per run in a sweep
        tot["speed"] = tot["distance"] / np.maximum(tot["steps"] * dt, 1e-9)
        tot["collisions_per_100m"] = 100.0 * tot["collisions"] / np.maximum(tot["distance"], 1.0)
        crit = params["criterion"]
        tot["meets"] = (tot["speed"] >= np.asarray(crit["speed"])) & (
            tot["collisions_per_100m"] <= np.asarray(crit["collisions_per_100m"])
        )
        return tot


# ---------------------------------------------------------------------------------------------
# Driver: chunks, evaluation, checkpoints, progress, results
# ---------------------------------------------------------------------------------------------


def seed_keys(root_seed: int, n: int):
    """Per-run keys ``fold_in(root, seed)``: adding seeds leaves existing runs unchanged."""
    import jax

    root = jax.random.PRNGKey(root_seed)
    return jax.vmap(lambda i: jax.random.fold_in(root, i))(np.arange(n))


def _chunk_keys(skeys, chunk: int, salt: int = 0):
    import jax

    return jax.vmap(lambda k: jax.random.fold_in(jax.random.fold_in(k, chunk), salt))(skeys)


class Stop(Exception):
    pass


@dataclasses.dataclass
class Job:
    """One compiled batch of runs: ``n_real`` runs (the rest pads the batch to a multiple of the
    device count and is dropped from the results), their keys and traced parameters."""

    st: Static
    params: Any
    skeys: Any
    n_real: int
    ckpt: Path
    label: str = ""


def local_devices() -> int:
    import jax

    return jax.local_device_count()


def pad_runs(tree, n_pad: int):
    """Repeat the last run ``n_pad`` times along the leading axis (padding for sharding).
    [decision] Padding runs duplicate the last real run, so checkpoints hold only the real runs
    (``[:n_real]``) and a run can resume on a different number of devices."""
    import jax
    import jax.numpy as jnp

    if n_pad == 0:
        return tree
    return jax.tree.map(lambda x: jnp.concatenate([x, jnp.repeat(x[-1:], n_pad, 0)]), tree)


def single_job(cfg: dict, out: Path, n_devices: int | None = None) -> Job:
    """The job of ``python -m experiments.avoidance``: every seed shares one parameter set; the
    seeds are split over the local devices (padded to a multiple of their number)."""
    st = static_of(cfg)
    n = st.n_seeds
    n_dev = min(n_devices or local_devices(), n)
    n_pad = -n % n_dev
    st = dataclasses.replace(st, n_seeds=n + n_pad, n_devices=n_dev)
    skeys = pad_runs(seed_keys(cfg["run"]["root_seed"], n), n_pad)
    return Job(st, build_params(cfg), skeys, n, out / "checkpoint")


def train(
    cfg: dict,
    out: Path,
    resume: bool = False,
    log=print,
    stop_after_chunks=None,
    job: Job | None = None,
    check_cfg: dict | None = None,
) -> dict:
    """Run (or resume) training; checkpoint after every chunk; return the final host arrays.

    ``job`` defaults to :func:`single_job`; a sweep passes its own (batched parameters, one per
    memory part). ``check_cfg`` is what a checkpoint must have been written with (default
    ``cfg``)."""
    import jax

    from dcsjax import results as R

    job = job or single_job(cfg, out)
    check_cfg = cfg if check_cfg is None else check_cfg
    st, params, skeys, n_real = job.st, job.params, job.skeys, job.n_real
    prog = get_program(st)
    max_steps = cfg["run"]["max_steps"] or st.trials * 201 + 1
    n_chunks_max = math.ceil(max_steps / st.chunk_steps)
    ck = job.ckpt
    prefix = f"{job.label} " if job.label else ""
    evals: list[dict] = []
    real = lambda tree: jax.tree.map(lambda x: x[:n_real], tree)  # noqa: E731
    if resume and ck.with_suffix(".json").exists():
        template = real(jax.device_get(prog.init(skeys, params)))
        carry, meta = R.load_checkpoint(ck, template)
        carry = pad_runs(carry, st.n_seeds - n_real)
        if meta.get("config") != check_cfg:
            raise R.ResultsError(
                f"{out}: the checkpoint was written with a different configuration; resume with "
                "the same options (the saved config is in config.json)"
            )
        saved_chunk, evals = meta.get("chunk"), meta.get("evals")
        if (
            not isinstance(saved_chunk, int)
            or not 0 <= saved_chunk < n_chunks_max
            or not isinstance(evals, list)
            or len(evals) != saved_chunk + 1
        ):
            raise R.ResultsError(
                f"{ck.with_suffix('.json')}: chunk {saved_chunk!r} does not match its "
                "evaluations (edited or damaged?); refusing to resume from it"
            )
        chunk0 = saved_chunk + 1
        wall_before = float(meta.get("wall_seconds", 0.0))  # training time before the resume
        log(
            f"{prefix}resuming after chunk {meta['chunk']} ({meta['trials_min']} trials done on "
            "every run)"
        )
    else:
        carry = prog.init(skeys, params)
        chunk0 = 0
        wall_before = 0.0
    t_start = time.perf_counter()
    interrupted = {"flag": False}

    def on_sigint(signum, frame):
        interrupted["flag"] = True
        log(
            "\ninterrupt: finishing the current chunk and writing a checkpoint "
            "(Ctrl-C again to abort)"
        )
        signal.signal(signal.SIGINT, signal.default_int_handler)

    old = signal.signal(signal.SIGINT, on_sigint)
    try:
        chunk = chunk0
        if int(np.asarray(carry["trial"])[:n_real].min()) >= st.trials:
            chunk = n_chunks_max + 1  # resumed a finished run: nothing left to train
        while chunk < n_chunks_max:
            t0 = time.perf_counter()
            carry = prog.chunk(
                carry,
                skeys,  # per-run keys; each step folds in the run's step count
                params,
                "sim_train",
                n_steps=st.chunk_steps,
                learn=True,
                record=True,
            )
            trials = np.asarray(carry["trial"])[:n_real]
            ev = {"chunk": chunk, "trials": trials.tolist()}
            if st.eval_steps > 0:
                e = prog.evaluate(carry, _chunk_keys(skeys, chunk, 1), params)
                ev.update({k: np.asarray(v)[:n_real].tolist() for k, v in e.items()})
            evals.append(ev)
            dt = time.perf_counter() - t0
            div = np.asarray(carry["agent"].diverged)[:n_real]
            meets = np.asarray(ev.get("meets", np.zeros(n_real, bool)))
            learned_ever = np.zeros(n_real, bool)
            for e_ in evals:
                learned_ever |= np.asarray(e_.get("meets", learned_ever))
            frac = float(trials.clip(max=st.trials).sum()) / (st.trials * n_real)
            log(
                f"{prefix}chunk {chunk:4d} |{_bar(frac)}| trials {int(trials.min())}/"
                f"{int(np.median(trials))}/{int(trials.max())} of {st.trials} (min/median/max) | "
                f"learned now {int(meets.sum())}"
                f", ever {int(learned_ever.sum())} of {n_real} | diverged {int(div.sum())} | "
                f"{st.chunk_steps * st.n_seeds / dt:,.0f} agent-steps/s",
            )
            R.save_checkpoint(
                ck,
                real(carry),
                {
                    "chunk": chunk,
                    "evals": evals,
                    "config": check_cfg,
                    "trials_min": int(trials.min()),
                    "wall_seconds": wall_before + time.perf_counter() - t_start,
                },
            )
            chunk += 1
            if int(trials.min()) >= st.trials:
                break
            if interrupted["flag"]:
                raise KeyboardInterrupt
            if stop_after_chunks is not None and chunk - chunk0 >= stop_after_chunks:
                raise Stop
        else:
            if chunk == n_chunks_max:
                log(f"warning: stopped at run.max_steps = {max_steps} before every seed finished")
    finally:
        signal.signal(signal.SIGINT, old)
    wall = wall_before + time.perf_counter() - t_start  # summed over resumes
    return {
        "carry": real(jax.device_get(carry)),
        "evals": evals,
        "wall_seconds": wall,
        "prog": prog,
        "params": params,
        "skeys": skeys[:n_real],
    }


def _bar(frac: float, width: int = 20) -> str:
    k = int(round(frac * width))
    return "#" * k + "." * (width - k)


def summarize(cfg: dict, run: dict) -> tuple[dict, dict, dict]:
    """Arrays (with dims) for the results dataset, and a JSON summary."""
    from dcsjax.stats import wilson_interval

    st = static_of(cfg)
    c = run["carry"]
    evals = run["evals"]
    arrays: dict[str, np.ndarray] = {}
    dims: dict[str, list[str]] = {}
    for k in TRIAL_VARS:
        arrays[k] = np.asarray(c["buffer"][k], np.float32)
        dims[k] = ["seed", "trial"]
    arrays["seed"] = np.arange(st.n_seeds)
    arrays["trial"] = np.arange(st.trials)
    dims["seed"], dims["trial"] = ["seed"], ["trial"]
    ev_keys = [
        k
        for k in ("speed", "collisions", "distance", "collisions_per_100m", "meets")
        if evals and k in evals[0]
    ]
    n_e = len(evals)
    arrays["eval"] = np.arange(n_e)
    dims["eval"] = ["eval"]
    arrays["eval_trials"] = np.array([e["trials"] for e in evals], np.int64).T.reshape(
        st.n_seeds, n_e
    )
    dims["eval_trials"] = ["seed", "eval"]
    # [decision] a run's evaluations end with the first one after it completed its trials; the
    # later ones (while other runs of the batch finish) are dropped (NaN, -1, False), so a run's
    # results do not depend on which runs share its batch. Its controller is frozen by then.
    from dcsjax.results import pad_last_axis

    finished = arrays["eval_trials"] >= st.trials
    last = np.where(finished.any(1), finished.argmax(1), n_e - 1)  # [seed]
    keep = np.arange(n_e)[None, :] <= last[:, None]
    arrays["eval_trials"] = np.where(keep, arrays["eval_trials"], -1)
    for k in ev_keys:
        x = np.array([e[k] for e in evals]).T.reshape(st.n_seeds, n_e)
        missing = pad_last_axis(x[:, :0], 1)  # NaN / False for this dtype
        arrays[f"eval_{k}"] = np.where(keep, x, missing)
        dims[f"eval_{k}"] = ["seed", "eval"]
    meets = arrays.get("eval_meets", np.zeros((st.n_seeds, max(n_e, 1)), bool)).astype(bool)
    idx = np.arange(st.n_seeds)
    learned = meets[idx, last] if n_e else np.zeros(st.n_seeds, bool)
    first = np.where(meets.any(1), meets.argmax(1), -1)
    ttc = np.where(first >= 0, arrays["eval_trials"][np.arange(st.n_seeds), first], -1)
    agent = c["agent"]
    diverged = np.asarray(agent.diverged)
    div_at = np.asarray(agent.diverged_at)
    steps = arrays["steps"]
    trapped = _trapped_runs(steps)
    per_seed = {
        "learned": learned,
        "trials_to_criterion": ttc.astype(np.int64),
        "diverged": diverged,
        "diverged_at_step": div_at.astype(np.int64),
        "final_units": np.asarray(agent.net.n_units).astype(np.int64),
        "trials_done": np.asarray(c["trial"]).astype(np.int64),
        "max_trapped_run": trapped,
    }
    for k, v in per_seed.items():
        arrays[k] = v
        dims[k] = ["seed"]
    n = st.n_seeds
    lo, hi = wilson_interval(int(learned.sum()), n)
    dlo, dhi = wilson_interval(int(diverged.sum()), n)
    t_ok = ttc[ttc >= 0]
    summary = {
        "seeds": n,
        "trials": st.trials,
        "fraction_learned": float(learned.mean()),
        "fraction_learned_wilson95": [lo, hi],
        "fraction_ever_met_criterion": float((first >= 0).mean()),
        "trials_to_criterion_quartiles": (
            np.percentile(t_ok, [25, 50, 75]).tolist() if t_ok.size else None
        ),
        "fraction_diverged": float(diverged.mean()),
        "fraction_diverged_wilson95": [dlo, dhi],
        "final_units_median": float(np.median(per_seed["final_units"])),
        "final_units_max": int(per_seed["final_units"].max()),
        "seeds_with_trapped_run_ge_20": int((trapped >= 20).sum()),
        "final_eval_speed_median": float(np.median(arrays["eval_speed"][idx, last]))
        if n_e
        else None,
        "final_eval_collisions_per_100m_median": (
            float(np.median(arrays["eval_collisions_per_100m"][idx, last])) if n_e else None
        ),
        "wall_seconds": run["wall_seconds"],
    }
    attrs = {
        "criterion": (
            f"learned: at a frozen evaluation in the test world, mean speed >= "
            f"{cfg['criterion']['speed']} m/s and <= {cfg['criterion']['collisions_per_100m']} "
            "collisions per 100 m"
        ),
    }
    var_attrs = {
        "collided": {"description": "trial ended by a collision (1) or the time limit (0)"},
        "steps": {"description": "controller steps in the trial"},
        "reinforcement": {
            "description": "summed reinforcement r(t) (eqs. 17-18, -100 at collision)"
        },
        "td_error": {"description": "mean squared TD error over the trial"},
        "units": {"description": "DCS units at the end of the trial"},
        "distance": {"description": "distance travelled in the trial (m)", "units": "m"},
        "speed": {"description": "mean commanded forward velocity executed (m/s)", "units": "m/s"},
        "sigma_v": {"description": "mean certainty sigma of the forward velocity"},
        "sigma_w": {"description": "mean certainty sigma of the turn rate"},
        "max_trapped_run": {"description": "longest run of consecutive trials of <= 2 steps"},
    }
    meta = {
        "dims": dims,
        "coords": ["seed", "trial", "eval"],
        "attrs": attrs,
        "var_attrs": var_attrs,
    }
    return arrays, meta, summary


def _trapped_runs(steps: np.ndarray, short: int = 2) -> np.ndarray:
    """Per seed, the longest run of consecutive trials with at most ``short`` steps (a robot
    trapped by the simulator, DESIGN §5)."""
    out = np.zeros(steps.shape[0], np.int64)
    for i, row in enumerate(steps):
        best = cur = 0
        for s in row:
            if np.isfinite(s) and s <= short:
                cur += 1
                best = max(best, cur)
            else:
                cur = 0
        out[i] = best
    return out


def provenance(argv: list[str]) -> dict:
    import jax

    import dcsjax

    try:
        commit = (
            subprocess.run(
                ["git", "rev-parse", "HEAD"],
                capture_output=True,
                text=True,
                timeout=5,
                cwd=Path(__file__).resolve().parent,
            ).stdout.strip()
            or "unknown"
        )
        dirty = bool(
            subprocess.run(
                ["git", "status", "--porcelain", "--untracked-files=no"],
                capture_output=True,
                text=True,
                timeout=5,
                cwd=Path(__file__).resolve().parent,
            ).stdout.strip()
        )
    except Exception:
        commit, dirty = "unknown", False
    return {
        "dcsjax_version": dcsjax.__version__,
        "git_commit": commit + ("-dirty" if dirty else ""),
        "jax_version": jax.__version__,
        "python": platform.python_version(),
        "machine": platform.machine(),
        "devices": [str(d) for d in jax.devices()],
        "command": " ".join(["python -m experiments.avoidance", *argv]),
    }


# ---------------------------------------------------------------------------------------------
# Trajectories and plots
# ---------------------------------------------------------------------------------------------


def trajectory(prog: Program, agent, params, sim_key: str, key, n_steps: int, learn: bool):
    """Poses of one robot driven by ``agent`` (a single seed's AgentState) for ``n_steps``."""
    import jax
    import jax.numpy as jnp

    c = jax.tree.map(
        lambda x: x[None], fresh_carry(prog.env, jax.random.fold_in(key, 3), agent, params[sim_key])
    )
    keys = key[None]

    @jax.jit
    def run(c):
        def body(c, t):
            kt = jax.vmap(lambda k: jax.random.fold_in(k, t))(keys)
            c2 = prog._chunk(c, kt, params, sim_key, 1, learn, False)
            return c2, (c2["sim"].pose[0], c2["terminal"][0])

        return jax.lax.scan(body, c, jnp.arange(n_steps))[1]

    poses, coll = run(c)
    return np.asarray(poses), np.asarray(coll)


def write_plots(out: Path, cfg: dict, arrays: dict, run: dict, log=print) -> None:
    import jax
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dcsjax.stats import moving_average, quantile_band
    from sim import render

    pdir = out / "plots"
    pdir.mkdir(exist_ok=True)
    trials = arrays["trial"]
    n = arrays["seed"].size
    show = list(range(min(3, n)))

    # Fig. 6 analogues
    fig, axes = plt.subplots(1, 2, figsize=(12, 4), layout="constrained")
    for ax, var, title in [
        (axes[0], "td_error", "TD error² (100-trial average)"),
        (axes[1], "reinforcement", "reinforcement per trial (100-trial average)"),
    ]:
        ma = moving_average(arrays[var], 100, axis=1)
        q = quantile_band(ma, (0.25, 0.5, 0.75), axis=0)
        ax.fill_between(trials, q[0], q[2], alpha=0.3, label="inter-quartile band over seeds")
        ax.plot(trials, q[1], lw=2, label=f"median of {n} seeds")
        for s in show:
            ax.plot(trials, ma[s], lw=0.7, alpha=0.8, label=f"seed {s}")
        ax.set_xlabel("trial")
        ax.set_title(title)
        if var == "td_error":
            ax.set_yscale("log")
        ax.legend(fontsize=7)
    fig.savefig(pdir / "fig6_td_error_reinforcement.png", dpi=110)
    plt.close(fig)

    # units and collisions over trials
    fig, axes = plt.subplots(1, 2, figsize=(12, 4), layout="constrained")
    for ax, var, title in [
        (axes[0], "units", "DCS units (rules)"),
        (axes[1], "collided", "collision rate (100-trial average)"),
    ]:
        v = moving_average(arrays[var], 100, axis=1) if var == "collided" else arrays[var]
        q = quantile_band(v, (0.1, 0.5, 0.9), axis=0)
        ax.fill_between(trials, q[0], q[2], alpha=0.3, label="10-90 % over seeds")
        ax.plot(trials, q[1], lw=2, label="median")
        ax.set_xlabel("trial")
        ax.set_title(title)
        ax.legend(fontsize=7)
    fig.savefig(pdir / "units_and_collisions.png", dpi=110)
    plt.close(fig)

    # trials to criterion
    ttc = arrays["trials_to_criterion"]
    fig, ax = plt.subplots(figsize=(6, 4), layout="constrained")
    ok = ttc[ttc >= 0]
    if ok.size:
        xs = np.sort(ok)
        ax.step(xs, np.arange(1, xs.size + 1) / n, where="post")
    ax.set_xlim(0, cfg["run"]["trials"])
    ax.set_ylim(0, 1)
    ax.set_xlabel("training trials")
    ax.set_ylabel("fraction of seeds that met the criterion")
    ax.set_title(f"trials to criterion ({ok.size} of {n} seeds met it)")
    fig.savefig(pdir / "trials_to_criterion.png", dpi=110)
    plt.close(fig)

    # Fig. 5 analogues: seed 0 at the start of training / after training in the test world
    prog, params = run["prog"], run["params"]
    key0 = run["skeys"][0]
    agent0 = jax.tree.map(lambda x: x[0], jax.jit(prog._init)(run["skeys"][:1], params)["agent"])
    trained = jax.tree.map(lambda x: np.asarray(x)[0], run["carry"]["agent"])
    trained = trained.replace(prev_valid=np.zeros((), bool))
    p0, c0 = trajectory(prog, agent0, params, "sim_train", key0, 600, True)
    p1, c1 = trajectory(prog, trained, params, "sim_test", key0, 600, False)
    train_w, test_w = load_worlds(cfg)
    fig, axes = plt.subplots(1, 2, figsize=(11, 5.5), layout="constrained")
    for ax, w, p, col, title in [
        (axes[0], train_w, p0, c0, "start of training (training world)"),
        (axes[1], test_w, p1, c1, "after training (test world, learning frozen)"),
    ]:
        render.plot_world(ax, w)
        render.plot_trajectory(ax, p, col)
        ax.plot(
            [], [], "x", color="tab:red", label=f"robot centre at a collision ({int(col.sum())})"
        )
        ax.set_title(f"{title}: 60 s")
        ax.legend(fontsize=7, loc="upper right")
    fig.savefig(pdir / "fig5_trajectories.png", dpi=110)
    plt.close(fig)
    log(f"plots written to {pdir}/")


# ---------------------------------------------------------------------------------------------
# Explaining a trained controller
# ---------------------------------------------------------------------------------------------


def explain(out: Path, seed: int) -> str:
    """The trained controller of ``seed`` as fuzzy rules with certainties (paper §2.3, §3.2)."""
    import jax

    from dcsjax import fuzzy
    from dcsjax import results as R
    from dcsjax.validation import ConfigError

    cfg_file = out / "config.json"
    if not cfg_file.exists():
        raise ConfigError(f"{out} is not a results directory (no config.json)")
    cfg = json.loads(cfg_file.read_text())["config"]
    st = static_of(cfg)
    if not 0 <= seed < st.n_seeds:
        raise ConfigError(f"--explain {seed} is out of range: seeds are 0..{st.n_seeds - 1}")
    prog = get_program(st)
    params = build_params(cfg)
    template = jax.device_get(prog.init(seed_keys(cfg["run"]["root_seed"], st.n_seeds), params))
    carry, _ = R.load_checkpoint(out / "checkpoint", template)
    state = jax.tree.map(lambda x: x[seed], carry["agent"].net)
    table = fuzzy.export_rules(state)
    head = (
        f"seed {seed}: {len(table)} rules. IF the eight sonar readings (m) are about ... THEN "
        "forward velocity v (m/s) and turn rate ω (rad/s) are about ..., with certainty σ "
        "(small σ: a confident rule); V: the critic's value.\n"
    )
    return head + table.to_text(
        input_names=[f"s{k}" for k in range(8)],
        output_names={"mu": ["v", "ω"], "value": ["V"]},
        certainty={"mu": "sigma"},
        digits=2,
    )


# ---------------------------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------------------------


def add_config_args(ap: argparse.ArgumentParser) -> None:
    """The options shared by the experiment programs (this one and ``experiments.sweep``)."""
    ap.add_argument("--out", type=Path, help="results directory")
    ap.add_argument(
        "--seeds", type=int, help=f"number of seeds (default {DEFAULTS['run']['seeds']})"
    )
    ap.add_argument(
        "--trials", type=int, help=f"training trials per seed (default {DEFAULTS['run']['trials']})"
    )
    ap.add_argument(
        "--sonar", choices=["realistic", "ideal"], help="sonar model (default realistic)"
    )
    ap.add_argument("--world", help="training world JSON file (the simulator's format)")
    ap.add_argument("--test-world", help="test world JSON file (default: the built-in one)")
    ap.add_argument("--config", help="JSON config file: {section: {key: value}} or {key: value}")
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override one value, e.g. --set beta_mu=5e-4 --set dcs.d=0.8",
    )
    ap.add_argument("--chunk-steps", type=int, help="controller steps per chunk (checkpoint)")
    ap.add_argument("--eval-steps", type=int, help="evaluation steps per chunk (0: none)")
    ap.add_argument("--root-seed", type=int, help="root of the per-seed keys")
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
    return resolve_config(
        args.config,
        args.set,
        seeds=args.seeds,
        trials=args.trials,
        sonar=args.sonar,
        world=args.world,
        test_world=args.test_world,
        chunk_steps=args.chunk_steps,
        eval_steps=args.eval_steps,
        root_seed=args.root_seed,
    )


def parse_args(argv):
    ap = argparse.ArgumentParser(
        prog="python -m experiments.avoidance",
        description=(
            "Train the DCS REINFORCE controller for Labmate collision avoidance over many seeds "
            "in one vmapped program (paper §4). Keys for --set/--config: "
            + ", ".join(f"{s}.{k}" for s, d in DEFAULTS.items() for k in d)
            + " (bare keys such as beta_mu work where unique)."
        ),
    )
    add_config_args(ap)
    ap.add_argument(
        "--explain",
        type=int,
        metavar="SEED",
        help="print the trained controller of SEED (in --out) as fuzzy rules",
    )
    return ap.parse_args(argv)


def run_cli(fn, args, argv) -> int:
    """Run ``fn(args, argv)``: one readable line and exit code 2 on a bad input or a file
    problem (a traceback only with ``--debug``), 130 on Ctrl-C."""
    from dcsjax.validation import ConfigError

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
    README's guarantees), so a default tied to the machine's core count would make the same
    command give other (equally valid) trajectories on another machine. On the 2-core
    development machine two devices made the training step 1.7x faster at 1024 seeds
    (``python -m experiments.bench_train --devices 2``), because XLA's own threading of the
    many small per-step operations keeps two cores only partly busy.

    Sets ``XLA_FLAGS`` before JAX starts its backend; refuses a conflicting flag already in
    ``XLA_FLAGS`` and a JAX whose CPU backend was started with another device count. Does
    nothing when JAX runs on an accelerator (the flag concerns the host platform only).
    """
    from dcsjax.validation import ConfigError, check_int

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


def _diff(want, have, name: str) -> list[str]:
    """Dotted names where two JSON-like values differ (``config.reinforce.beta_mu``)."""
    if isinstance(want, dict) and isinstance(have, dict):
        return [
            d
            for k in sorted(set(want) | set(have))
            for d in _diff(want.get(k), have.get(k), f"{name}.{k}")
        ]
    return [] if want == have else [name]


def prepare_out(out: Path | None, resume: bool, overwrite: bool, expect: dict) -> Path:
    """Check (and create) the results directory before anything is compiled.

    ``--resume`` needs a checkpoint and a ``config.json`` whose entries equal ``expect``
    (e.g. ``{"config": cfg}``); otherwise a non-empty directory is refused unless
    ``overwrite``. Raises with a message naming what differs."""
    from dcsjax.validation import ConfigError

    if out is None:
        raise ConfigError("--out is required")
    if resume:
        if not (out / "config.json").exists() or not any(out.glob("checkpoint*.json")):
            raise ConfigError(f"--resume: {out} has no checkpoint to resume from")
        from dcsjax.results import read_json_object

        saved = read_json_object(out / "config.json", "a run's configuration")
        diff = [
            d.removeprefix("config.")
            for name, want in expect.items()
            for d in _diff(want, saved.get(name), name)
        ]
        if diff:
            raise ConfigError(
                f"--resume: options differ from the run in {out} ({', '.join(diff)}); "
                "give the same options"
            )
    elif out.exists() and (not out.is_dir() or any(out.iterdir())):
        if not overwrite:
            raise FileExistsError(
                f"{out} exists and is not empty: pass --overwrite or another --out"
            )
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    if not os.access(out, os.W_OK):
        raise PermissionError(f"{out} is not writable")
    return out


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    return run_cli(_main, parse_args(argv), argv)


def _main(args, argv) -> int:
    from dcsjax import results as R
    from dcsjax.validation import ConfigError

    if args.explain is not None:
        if args.out is None:
            raise ConfigError("--explain needs --out (the results directory)")
        print(explain(args.out, args.explain))
        return 0
    cfg = config_from_args(args)
    if args.print_config:
        print(json.dumps(cfg, indent=1))
        return 0
    out = prepare_out(args.out, args.resume, args.overwrite, {"config": cfg})
    prov = provenance(argv)
    if not args.resume:
        R.atomic_write_text(
            out / "config.json", json.dumps({"config": cfg, "provenance": prov}, indent=1)
        )
    st = static_of(cfg)
    print(
        f"training {st.n_seeds} seeds x {st.trials} trials ({cfg['sim']['sonar']} sonar) in one "
        f"vmapped program; chunks of {st.chunk_steps} steps; results in {out}/",
        flush=True,
    )
    run = train(cfg, out, resume=args.resume, log=lambda m: print(m, flush=True))
    arrays, meta, summary = summarize(cfg, run)
    meta["attrs"].update({k: (v if isinstance(v, str) else json.dumps(v)) for k, v in prov.items()})
    R.save_arrays(out / "results", arrays, meta)
    R.atomic_write_text(out / "summary.json", json.dumps(summary, indent=1))
    if not args.no_plots:
        write_plots(out, cfg, arrays, run, log=lambda m: print(m, flush=True))
    R.atomic_write_text(out / "rules_seed0.txt", explain(out, 0) + "\n")
    print(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
