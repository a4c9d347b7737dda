"""A rejax learner on the DCS run's task, evaluated as the DCS run is evaluated.

**The task is the DCS configuration's.** :func:`task` resolves an
:mod:`experiments.avoidance` configuration (:func:`experiments.avoidance.setup.resolve`): its
training world, sonar, reward (eqs. 17-18 with ``reward.progress``), trial protocol (a trial
ends at a collision or after the simulator's ``max_trial_steps``; the orientation behaviour,
not a teleport, starts the next one), its seeds' keys, criterion and evaluation settings. The
learner's discount is ``reinforce.gamma``. Training steps through
:class:`~experiments.baselines.adapters.RejaxLabmate`'s ``batch_step``.

**The budget** is env steps per seed (driving steps, as a DCS run's ``steps`` count them):
``env_steps``, or :func:`budget_of` a DCS run (the median over its seeds of the summed trial
steps), times a fraction. It is cut into ``checks`` equal chunks of whole iterations of the
algorithm (so the steps run may exceed the budget by up to ``checks`` times an iteration).

**The evaluations are the DCS run's** (:func:`experiments.avoidance.program.drive_episodes`,
the same start poses, keys, steps and criterion): a periodic check (``check_episodes``
episodes, mean action, test world; stream ``check``, episode ``(i, e)``) before learning and
after every chunk, and the final evaluation (every condition of
:data:`experiments.avoidance.evaluation.CONDITIONS`: mean and sampled action in the test and
training worlds, the wanderer on the same episodes; stream ``final``). With the same root
seed as a DCS run the episodes start from the same poses with the same keys, and the
wanderer's numbers are that run's.

[decision] The learner's own randomness (network init, env resets, actions, minibatches)
draws from the run key's ``baseline`` stream (:data:`experiments.avoidance.streams.RUN_STREAMS`).
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from dcsjax import results as R
from dcsjax.stats import lasting_start, wilson_interval
from dcsjax.validation import ConfigError, check_choice, check_int, check_keys, check_real
from experiments.avoidance import streams
from experiments.avoidance.evaluation import (
    CONDITIONS,
    meets_criterion,
    pooled,
    poses_of,
    same_slots,
)
from experiments.avoidance.program import Program, drive_episodes
from experiments.avoidance.setup import Setup, resolve
from experiments.avoidance.summary import (
    LASTING_CHECKS,
    final_arrays,
    first_true,
    provenance,
    reached_quartiles,
    write_results,
)
from experiments.baselines.adapters import ALGOS, RejaxLabmate, act
from sim.gymnax_env import LabmateEnvParams, LabmateGymnax

PROG = "python -m experiments.baselines"

# [decision] Starting hyper-parameters: rejax's own preset for continuous control (its
# Pendulum-v1 configuration: swish MLPs of 64 x 64, observation normalization, the learning
# rates, epochs and clipping given there), with the parallel envs and the rollout length sized
# for many seeds in one program. Tuning starts from these (the budget: PPO learning
# rate x entropy coefficient x envs, SAC learning rate x replay ratio).
PRESETS: dict[str, dict[str, Any]] = {
    "ppo": {
        "num_envs": 64,
        "num_steps": 64,
        "num_epochs": 10,
        "num_minibatches": 16,
        "learning_rate": 1e-3,
        "max_grad_norm": 10.0,
        "gae_lambda": 0.95,
        "clip_eps": 0.2,
        "ent_coef": 0.0,
        "vf_coef": 0.5,
        "normalize_observations": True,
    },
    "sac": {
        "num_envs": 16,
        "buffer_size": 100_000,
        "fill_buffer": 1_024,
        "batch_size": 256,
        "learning_rate": 3e-4,
        "num_epochs": 4,  # gradient steps per iteration of num_envs env steps: ratio 0.25
        "polyak": 0.995,
        "normalize_observations": True,
    },
}
# per hyper-parameter: (kind, low, high); ints and bools fix shapes or the program (static)
KINDS = {
    "num_envs": ("int", 1, 65_536),
    "num_steps": ("int", 1, 100_000),
    "num_epochs": ("int", 1, 1_000),
    "num_minibatches": ("int", 1, 65_536),
    "buffer_size": ("int", 1, 100_000_000),
    "fill_buffer": ("int", 0, 100_000_000),
    "batch_size": ("int", 1, 1_000_000),
    "learning_rate": ("real", 0.0, 1.0),
    "max_grad_norm": ("real", 0.0, math.inf),
    "gae_lambda": ("real", 0.0, 1.0),
    "clip_eps": ("real", 0.0, 10.0),
    "ent_coef": ("real", 0.0, 100.0),
    "vf_coef": ("real", 0.0, 100.0),
    "polyak": ("real", 0.0, 1.0),
    "normalize_observations": ("bool", None, None),
}
# the run's settings besides the hyper-parameters
RUN_KEYS = ("algo", "env_steps", "checks", "check_episodes", "hyper")
DEFAULT_CHECKS = 50
DEFAULT_CHECK_EPISODES = 8  # [decision] when the DCS configuration makes no checks


def make_settings(algo: str, env_steps: int, checks: int = DEFAULT_CHECKS, **hyper) -> dict:
    """Validated settings of a baseline run: ``algo`` (``"ppo"`` or ``"sac"``), ``env_steps``
    per seed, ``checks`` (chunks; a check before learning and after each), and rejax
    hyper-parameters over :data:`PRESETS` (errors name the field and its range)."""
    check_choice("baseline algo", algo, ALGOS)
    check_int("baseline env_steps", env_steps, lo=1, hi=10**12)
    check_int("baseline checks", checks, lo=1, hi=100_000)
    check_keys(f"baseline {algo} hyper-parameters", hyper, PRESETS[algo])
    hp = dict(PRESETS[algo])
    for name, v in hyper.items():
        kind, lo, hi = KINDS[name]
        if kind == "int":
            v = check_int(f"baseline {name}", v, lo=lo, hi=hi)
        elif kind == "bool":
            if not isinstance(v, bool):
                raise ConfigError(f"baseline {name} = {v!r}: must be true or false")
        else:
            check_real(f"baseline {name}", v, lo=lo, hi=hi)
            v = float(v)
        hp[name] = v
    if algo == "ppo" and (hp["num_envs"] * hp["num_steps"]) % hp["num_minibatches"]:
        raise ConfigError(
            f"baseline num_minibatches = {hp['num_minibatches']} must divide num_envs x "
            f"num_steps = {hp['num_envs'] * hp['num_steps']}"
        )
    return {"algo": algo, "env_steps": int(env_steps), "checks": int(checks), "hyper": hp}


def parse_value(text: str):
    """A ``--hp KEY=VALUE`` value: JSON (numbers, true/false), else the text."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def budget_of(run_dir, fraction: float = 1.0) -> int:
    """Env steps per seed of a DCS run (the median over seeds of its summed trial ``steps``)
    times ``fraction``: the budget that gives a baseline the DCS run's experience."""
    from experiments.avoidance.datasets import load

    check_real("--budget-fraction", fraction, lo=1e-6, hi=1000.0)
    ds = load(run_dir)
    if "steps" not in ds or ds["steps"].dims != ("seed", "trial"):
        raise ConfigError(f"{run_dir}: not a DCS run (no steps(seed, trial) records)")
    per_seed = np.asarray(ds["steps"].values, np.int64).clip(min=0).sum(-1)
    return max(1, int(round(float(np.median(per_seed)) * fraction)))


@dataclasses.dataclass(frozen=True)
class Task:
    """The DCS run's task for a learner: the resolved :class:`Setup` (worlds, parameters,
    keys), the training env as rejax steps it and its params."""

    setup: Setup
    env: RejaxLabmate
    env_params: LabmateEnvParams


def task(cfg: dict) -> Task:
    """The training env of configuration ``cfg`` (see the module's docstring)."""
    s = resolve(cfg, n_devices=1)
    sim_cfg = s.program.env.config
    gym = LabmateGymnax(
        config=sim_cfg, world=s.worlds["train"], sonar=cfg["sim"]["sonar"], reset_mode="orient"
    )
    params = LabmateEnvParams(
        max_steps_in_episode=jnp.asarray(sim_cfg.max_trial_steps, jnp.int32),
        sim=s.params["sim_train"],
    )
    return Task(setup=s, env=RejaxLabmate(gym), env_params=params)


def iteration_steps(settings: dict) -> int:
    """Env steps per iteration of the algorithm, per seed."""
    hp = settings["hyper"]
    return hp["num_envs"] * (hp["num_steps"] if settings["algo"] == "ppo" else 1)


def chunk_steps(settings: dict) -> int:
    """Env steps per chunk: ``env_steps / checks`` rounded up to whole iterations."""
    it = iteration_steps(settings)
    return it * max(1, math.ceil(settings["env_steps"] / settings["checks"] / it))


def make_algo(t: Task, cfg: dict, settings: dict):
    """The rejax algorithm of ``settings`` on task ``t``; one ``train`` call runs one chunk."""
    cls = ALGOS[settings["algo"]]
    n = chunk_steps(settings)
    return cls.create(
        env=t.env,
        env_params=t.env_params,
        gamma=float(cfg["reinforce"]["gamma"]),
        total_timesteps=n,
        eval_freq=n,
        skip_initial_evaluation=True,
        **settings["hyper"],
    ).replace(eval_callback=_no_eval)


def _no_eval(algo, ts, rng):  # the project's checks run between chunks instead
    return ()


class Programs:
    """The jitted pieces of a baseline run for one ``algo``.

    [decision] ``algo`` is a compile-time constant (closed over, not a traced argument):
    rejax's ``TrainState`` holds its optimizer, learning rate included, as static data, so a
    learning rate traced at initialization would leak into the chunks' program. A grid over
    rejax's hyper-parameters therefore compiles once per point; the seeds of a point share one
    program."""

    def __init__(self, t: Task, algo):
        self.t = t
        env = t.setup.program.env

        def chunk(ts):
            return jax.vmap(lambda one: algo.train(train_state=one)[0])(ts)

        def episodes(ts, p_sim, poses, keys, which, n_steps, behaviour=False):
            def controller(obs, k):  # obs [R, K, n_sonars], k [R, K, 2]
                return jax.vmap(lambda s1, o, kk: act(algo, s1, o, kk, which))(ts, obs, k)

            return drive_episodes(
                env, controller, p_sim, None, poses, keys, which, n_steps, behaviour
            )

        def init(keys):
            # [decision] strongly typed: rejax's SAC initialises its temperature from a Python
            # float (a weak type) that its updates make strong, leaf by leaf, so the first
            # chunks' inputs differed in type and each compiled the whole program again
            # (15 s a chunk on 2 cores). The values are the same float32 numbers.
            ts = jax.vmap(algo.init_state)(keys)
            return jax.tree.map(lambda x: jnp.asarray(x, dtype=x.dtype), ts)

        self.init = jax.jit(init)
        self.chunk = jax.jit(chunk)
        self.episodes = jax.jit(episodes, static_argnames=("n_steps", "behaviour"))


def load_trained(run_dir) -> tuple[dict, dict, Programs, Any]:
    """``(config, settings, programs, train_state)`` of a finished baseline run: its task and
    learner rebuilt from ``config.json``, every seed's trained state from its checkpoint
    (written after the last chunk). A directory that is not a finished baseline run is a
    :class:`ConfigError` naming it."""
    path = Path(run_dir)
    try:
        rec = json.loads((path / "config.json").read_text())
    except (OSError, ValueError) as e:
        raise ConfigError(f"{path}: not a results directory ({e})") from None
    if "baseline" not in rec:
        raise ConfigError(f"{path} is not a baseline run (its config.json has no 'baseline')")
    cfg, settings = rec["config"], rec["baseline"]
    if not (path / "checkpoint.json").exists():
        raise ConfigError(f"{path} has no checkpoint: train it first")
    t = task(cfg)
    progs = Programs(t, make_algo(t, cfg, settings))
    template = jax.device_get(progs.init(streams.stream(t.setup.run_keys, "baseline")))
    ts, meta = R.load_checkpoint(path / "checkpoint", template)
    if meta["chunks"] != settings["checks"]:
        raise ConfigError(
            f"{path} stopped after chunk {meta['chunks']} of {settings['checks']}: resume it "
            "(python -m experiments.baselines ... --resume) before evaluating it"
        )
    return cfg, settings, progs, ts


def _check_record(progs, ts, cfg, index: int, k: int) -> dict:
    s = progs.t.setup
    keys = streams.episode_keys(s.keys("check"), index, k)
    p = s.params["sim_test"]
    which = jnp.asarray(0, jnp.int32)
    tot = progs.episodes(ts, p, s.poses(k)["sim_test"], keys, which, cfg["run"]["eval_steps"])
    tot = jax.device_get(tot)
    speed, c100 = pooled(tot, p.dt)
    c = jax.device_get(ts.env_state.counters)
    return {
        "env_steps": np.asarray(jax.device_get(ts.global_step)).astype(np.int64).tolist(),
        "trials": np.asarray(c.trials).sum(-1).tolist(),
        "train_collisions": np.asarray(c.collisions).sum(-1).tolist(),
        "speed": speed.tolist(),
        "collisions_per_100m": c100.tolist(),
        "meets": meets_criterion(speed, c100, s.params["criterion"]).tolist(),
    }


def final_evaluation(progs, ts, cfg) -> dict:
    """Episode totals ``{condition: {distance, collisions, steps}}`` (host ``[R, K]``) of every
    condition of :data:`CONDITIONS`, on the DCS final evaluation's episodes."""
    s = progs.t.setup
    k = cfg["evaluation"]["episodes"]
    poses = poses_of(cfg, k, (s.worlds["train"], s.worlds["test"]))
    worlds = dict(
        zip(("sim_train", "sim_test"), same_slots(s.params["sim_train"], s.params["sim_test"]))
    )
    final = s.keys("final")
    out = {}
    for i, (name, (world, policy)) in enumerate(CONDITIONS.items()):
        which = jnp.asarray(Program.POLICIES.index(policy), jnp.int32)
        keys = streams.episode_keys(final, i, k)
        tot = progs.episodes(ts, worlds[world], poses[world], keys, which, cfg["run"]["eval_steps"])
        out[name] = jax.device_get(tot)
    return out


def n_parameters(ts) -> int:
    """Learned parameters of one seed (actor and critic, SAC's temperature; not the target
    copies, the optimizer state or the replay buffer)."""
    trees = [ts.actor_ts.params, ts.critic_ts.params]
    if hasattr(ts, "alpha_ts"):
        trees.append(ts.alpha_ts.params)
    return int(sum(np.prod(np.shape(x)[1:]) for x in jax.tree.leaves(trees)))


def state_bytes(ts) -> int:
    """Bytes of one seed's whole training state (parameters, optimizer, envs, replay buffer)."""
    return int(sum(np.asarray(x).nbytes // np.shape(x)[0] for x in jax.tree.leaves(ts)))


def train(
    cfg: dict,
    settings: dict,
    out: str | Path | None = None,
    *,
    resume: bool = False,
    overwrite: bool = False,
    log=None,
    argv: list[str] | None = None,
):
    """Train ``run.seeds`` seeds of a baseline (``settings``: :func:`make_settings`) on the
    task of DCS configuration ``cfg`` in one vmapped program, with a periodic check before
    learning and after each chunk and the final evaluation at the end; returns the results
    dataset. ``out``: a results directory (``config.json``, a checkpoint after every chunk for
    ``resume``, ``results.npz/json``, ``summary.json``); refused when not empty unless
    ``overwrite``."""
    from experiments.avoidance.outdir import claim

    say = (lambda m: None) if log is False else (log or (lambda m: print(m, flush=True)))
    expect = {"config": cfg, "baseline": settings}
    with claim(None if out is None else Path(out), resume, overwrite, expect) as odir:
        prov = provenance(argv or [], PROG)
        if odir is not None and not resume:
            R.atomic_write_text(
                odir / "config.json", json.dumps({**expect, "provenance": prov}, indent=1)
            )
        t = task(cfg)
        algo = make_algo(t, cfg, settings)
        progs = Programs(t, algo)
        n_seeds = cfg["run"]["seeds"]
        k = cfg["evaluation"]["check_episodes"] or DEFAULT_CHECK_EPISODES
        n_chunks, per_chunk = settings["checks"], chunk_steps(settings)
        say(
            f"training {settings['algo'].upper()} (rejax) on {n_seeds} seeds x "
            f"{n_chunks * per_chunk:,} env steps in one vmapped program; {n_chunks} chunks, a "
            f"check of {k} episodes before learning and after each"
            + (f"; results in {odir}/" if odir is not None else "")
        )
        ts = progs.init(streams.stream(t.setup.run_keys, "baseline"))
        checks, seconds, start = [], [], 0
        ckpt = None if odir is None else odir / "checkpoint"
        if resume and ckpt is not None and (ckpt.with_suffix(".json")).exists():
            ts, meta = R.load_checkpoint(ckpt, jax.device_get(ts))
            checks, seconds, start = meta["checks"], meta["seconds"], meta["chunks"]
            say(f"resumed after chunk {start} of {n_chunks}")
        if not checks:
            checks.append(_check_record(progs, ts, cfg, 0, k))
        t_run = time.perf_counter() - (sum(seconds) if seconds else 0.0)
        for c in range(start, n_chunks):
            t0 = time.perf_counter()
            ts = jax.block_until_ready(progs.chunk(ts))
            seconds.append(time.perf_counter() - t0)
            checks.append(_check_record(progs, ts, cfg, c + 1, k))
            if ckpt is not None:
                R.save_checkpoint(ckpt, ts, {"checks": checks, "seconds": seconds, "chunks": c + 1})
            last = checks[-1]
            say(
                f"chunk {c + 1:4d}/{n_chunks} | env steps {last['env_steps'][0]:,} per seed | "
                f"check: criterion met {sum(last['meets'])} of {n_seeds} | training collisions "
                f"(median) {int(np.median(last['train_collisions'])):,} | "
                f"{n_seeds * per_chunk / seconds[-1]:,.0f} env-steps/s"
            )
        t_final = time.perf_counter()
        fin = final_evaluation(progs, ts, cfg)
        arrays, meta, summary = _results(cfg, settings, t, ts, checks, seconds, fin)
        summary["seconds"] = {
            "training_and_checks": t_final - t_run,
            "final_evaluation": time.perf_counter() - t_final,
        }
        summary["wall_seconds"] = sum(summary["seconds"].values())  # as a DCS summary's
        write_results(odir, arrays, meta, summary, prov)
    return R.to_dataset(arrays, meta, {"config": cfg, "provenance": prov})


def _results(cfg, settings, t: Task, ts, checks: list[dict], seconds: list[float], fin: dict):
    """Arrays (the DCS run's variable names where they apply), their dims and the summary."""
    n = cfg["run"]["seeds"]
    arrays: dict[str, np.ndarray] = {"seed": np.arange(n)}
    dims: dict[str, list[str]] = {"seed": ["seed"]}
    summary: dict[str, Any] = {
        "learner": settings["algo"],
        "settings": settings,
        "seeds": n,
        "env_steps_per_seed": int(checks[-1]["env_steps"][0]),
    }
    final_arrays({"final": fin, "params": t.setup.params}, cfg, arrays, dims, summary)
    arrays["check"] = np.arange(len(checks))
    dims["check"] = ["check"]
    for key in ("env_steps", "trials", "train_collisions", "speed", "collisions_per_100m", "meets"):
        x = np.array([c[key] for c in checks]).T  # (seed, check)
        name = "check_trials" if key == "trials" else f"check_{key}"
        arrays[name] = x
        dims[name] = ["seed", "check"]
    meets = arrays["check_meets"].astype(bool)
    kept = np.ones_like(meets)
    first = first_true(meets)
    idx = np.arange(n)
    cumulative = np.concatenate([[0.0], np.cumsum(seconds)])
    for name, j in (("first", first), ("lasting", lasting_start(meets, kept, LASTING_CHECKS))):
        for var, src in (("trials", "check_trials"), ("env_steps", "check_env_steps")):
            arrays[f"{var}_to_{name}_check"] = np.where(j >= 0, arrays[src][idx, j], -1)
            dims[f"{var}_to_{name}_check"] = ["seed"]
    arrays["train_collisions_to_first_check"] = np.where(
        first >= 0, arrays["check_train_collisions"][idx, first], -1
    )
    arrays["seconds_to_first_check"] = np.where(first >= 0, cumulative[first], np.nan)
    c = jax.device_get(ts.env_state.counters)
    for var in ("collisions", "trials", "distance", "steps"):
        arrays[f"train_{var}"] = np.asarray(getattr(c, var)).sum(-1)
        dims[f"train_{var}"] = ["seed"]
    for name in ("train_collisions_to_first_check", "seconds_to_first_check"):
        dims[name] = ["seed"]
    k_first = int((first >= 0).sum())
    timed = seconds[1:] or seconds  # the first chunk compiles
    summary["checks"] = {
        "number": len(checks),
        "episodes": len(checks) and (cfg["evaluation"]["check_episodes"] or DEFAULT_CHECK_EPISODES),
        "fraction_met_at_a_check": k_first / n,
        "fraction_met_at_a_check_wilson95": list(wilson_interval(k_first, n)),
        "lasting_checks": LASTING_CHECKS,
        "fraction_lasting": float((arrays["env_steps_to_lasting_check"] >= 0).mean()),
        "env_steps_to_first_check_quartiles": reached_quartiles(arrays["env_steps_to_first_check"]),
        "train_collisions_to_first_check_quartiles": reached_quartiles(
            arrays["train_collisions_to_first_check"]
        ),
    }
    summary["training"] = {
        "collisions_quartiles": np.percentile(arrays["train_collisions"], [25, 50, 75]).tolist(),
        "trials_median": float(np.median(arrays["train_trials"])),
        "env_steps_per_second": n * chunk_steps(settings) * len(timed) / max(sum(timed), 1e-9),
        "parameters_per_seed": n_parameters(ts),
        "state_bytes_per_seed": state_bytes(ts),
    }
    meta = {
        "dims": dims,
        "coords": ["seed", "check", "condition", "episode", "bound"],
        "attrs": {"baseline": json.dumps(settings)},
    }
    return arrays, meta, summary
