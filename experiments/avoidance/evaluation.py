"""The final evaluation: many episodes per seed at once, so that settings can be ranked.

One stochastic 150 s episode per evaluation cannot tell a lasting policy from a lucky draw
(docs/design.md §10: controllers frozen when they first passed passed their later
re-evaluations with median probability 0.10). After training, every seed's frozen controller
therefore drives ``evaluation.episodes`` (K, 32 by default: see the variance study in
docs/results.md) episodes of
``run.eval_steps`` controller steps at once (vmapped),
from K different start poses (:func:`sim.free_poses`: the world's start and K − 1 free poses
reachable from it, the same for every seed), in the **test** and in the **training** world, with
the **mean action** u = μ and with **sampled actions** u ~ N(μ, σ²) (eq. 10). The simulator's
hand-coded wanderer (:func:`sim.render.wander_policy`) drives the same episodes as a reference.

Per seed and condition (pooled over its K episodes): mean speed (m/s: distance over driving
time) and collisions per 100 m (collisions over max(distance, 1 m)), each with a 95 %
percentile-bootstrap interval over episodes (seeded). **"Learned at the end"** ([decision]):
the mean-action controller in the test world meets the criterion — speed ≥ ``criterion.speed``
and collisions per 100 m ≤ ``criterion.collisions_per_100m`` — on its pooled K episodes.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

import sim
from experiments.avoidance import streams
from experiments.avoidance.build import load_worlds
from experiments.avoidance.program import at

# condition -> (world, policy); the order is the dataset's `condition` coordinate
CONDITIONS = {
    "test_mean": ("sim_test", "mean"),
    "test_sample": ("sim_test", "sample"),
    "train_mean": ("sim_train", "mean"),
    "train_sample": ("sim_train", "sample"),
    "wanderer_test": ("sim_test", "wanderer"),
    "wanderer_train": ("sim_train", "wanderer"),
}
HEADLINE = "test_mean"
N_BOOT = 1000
BOOT_SEED = streams.SEEDS["bootstrap"]  # [decision] a fixed seed: reproducible intervals


def poses_of(cfg: dict, k: int | None = None, worlds: tuple | None = None) -> dict:
    """The K start poses per world (the same for every seed and every grid point); ``k``
    defaults to ``evaluation.episodes``; ``worlds``: the (training, test) worlds, when they
    are loaded already."""
    k = cfg["evaluation"]["episodes"] if k is None else k
    seed = cfg["evaluation"]["pose_seed"]
    train, test = load_worlds(cfg) if worlds is None else worlds
    return {
        "sim_train": sim.free_poses(train, k, seed=seed),
        "sim_test": sim.free_poses(test, k, seed=seed + 1),
    }


def per_run_params(prog, tree, n: int):
    """Every leaf of ``tree`` (the agent's traced parameters) with a leading run axis of ``n``:
    the leaves every run shares (:meth:`Program.map_runs`) are broadcast."""
    return prog.map_runs(
        tree, at("agent"), lambda x: x, lambda x: jnp.broadcast_to(x, (n,) + jnp.shape(x))
    )


def same_slots(p_a, p_b):
    """Both worlds padded to the same number of wall slots (masked), so one compiled
    evaluation program serves both; a padded world gives the same distances."""
    n = max(p_a.world.walls.shape[-3], p_b.world.walls.shape[-3])

    def pad(p):
        w = p.world
        extra = n - w.walls.shape[-3]
        if extra == 0:
            return p
        lead = w.walls.ndim - 3
        walls = jnp.pad(w.walls, [(0, 0)] * lead + [(0, extra), (0, 0), (0, 0)])
        valid = jnp.pad(w.valid, [(0, 0)] * lead + [(0, extra)])
        return p.replace(world=w.replace(walls=walls, valid=valid))

    return pad(p_a), pad(p_b)


def run_final_evaluation(prog, agents, params, skeys, cfg: dict) -> dict:
    """Episode totals ``{condition: {distance, collisions, steps}}`` (host arrays ``[R, K]``)
    of the frozen ``agents`` (a leading run axis) under every condition of :data:`CONDITIONS`.
    Keys derive from each run's key, so a run's evaluation does not depend on its batch-mates."""
    k = cfg["evaluation"]["episodes"]
    n_steps = cfg["run"]["eval_steps"]
    poses = poses_of(cfg)
    n = skeys.shape[0]
    agent_p = per_run_params(prog, params["agent"], n)
    worlds = dict(
        zip(("sim_train", "sim_test"), same_slots(params["sim_train"], params["sim_test"]))
    )
    out = {}
    final = streams.stream(skeys, "final")
    for i, (name, (world, policy)) in enumerate(CONDITIONS.items()):
        keys = streams.episode_keys(final, i, k)
        out[name] = prog.run_episodes(
            policy, agents, agent_p, worlds[world], poses[world], keys, n_steps, world
        )
    return out


def run_check(prog, agents, params, skeys, cfg: dict, index: int, stream: str = "check") -> dict:
    """The periodic check number ``index`` (early stopping, ``criterion.early_stop``): the
    headline condition (mean action, test world) on ``evaluation.check_episodes`` episodes of
    ``run.eval_steps`` steps from fixed start poses. Per run (host arrays): pooled ``speed``,
    ``collisions_per_100m`` and ``meets``, as :func:`metrics` pools them. ``stream``: the key
    stream its episodes draw from ("start_check" for the check at trial 0)."""
    k = cfg["evaluation"]["check_episodes"]
    world, policy = CONDITIONS[HEADLINE]
    n = skeys.shape[0]
    keys = streams.episode_keys(streams.stream(skeys, stream), index, k)
    tot = prog.run_episodes(
        policy,
        agents,
        per_run_params(prog, params["agent"], n),
        params[world],
        poses_of(cfg, k)[world],
        keys,
        cfg["run"]["eval_steps"],
        world,
    )
    speed, c100 = pooled(tot, params[world].dt)
    return {
        "speed": speed,
        "collisions_per_100m": c100,
        "meets": meets_criterion(speed, c100, params["criterion"]),
    }


def pooled(totals: dict, dt) -> tuple[np.ndarray, np.ndarray]:
    """Per run, over its episodes (``totals`` arrays ``[R, K]``): mean speed (m/s: distance
    over driving time) and collisions per 100 m (collisions over max(distance, 1 m))."""
    return _pooled(*_episode_arrays(totals, dt))


def _episode_arrays(totals: dict, dt):
    """Distance, collisions and driving time per run and episode (float64 ``[R, K]``)."""
    dt = np.asarray(dt, np.float64).reshape(-1, 1) if np.ndim(dt) else float(dt)
    d = np.asarray(totals["distance"], np.float64)
    c = np.asarray(totals["collisions"], np.float64)
    return d, c, np.asarray(totals["steps"], np.float64) * dt


def _pooled(d, c, t):
    """Speed and collisions per 100 m of the episodes summed along the last axis."""
    return d.sum(-1) / np.maximum(t.sum(-1), 1e-9), 100.0 * c.sum(-1) / np.maximum(d.sum(-1), 1.0)


def meets_criterion(speed, c100, criterion: dict):
    """Speed ≥ ``criterion.speed`` and collisions per 100 m ≤ ``criterion.collisions_per_100m``
    (thresholds scalar or per run; ``speed`` ``[R]`` or ``[R, C]``)."""
    speed, c100 = np.asarray(speed), np.asarray(c100)
    shape = (-1,) + (1,) * (speed.ndim - 1)
    lo = np.asarray(criterion["speed"], np.float64).reshape(shape)
    hi = np.asarray(criterion["collisions_per_100m"], np.float64).reshape(shape)
    return (speed >= lo) & (c100 <= hi)


def metrics(totals: dict, dt, criterion: dict) -> dict:
    """Per run and condition: pooled speed and collisions per 100 m with 95 % bootstrap
    intervals over episodes, and whether the criterion is met. Arrays ``[R, C]`` (and
    ``[R, C, 2]`` for the intervals), ``C`` in :data:`CONDITIONS` order."""
    rng = np.random.default_rng(BOOT_SEED)
    names = list(CONDITIONS)
    k = totals[names[0]]["distance"].shape[1]
    idx = rng.integers(0, k, size=(N_BOOT, k))
    speed, c100, speed_ci, c100_ci = [], [], [], []
    for name in names:
        d, c, t = _episode_arrays(totals[name], dt)
        sp, cc = _pooled(d, c, t)
        speed.append(sp)
        c100.append(cc)
        bsp, bcc = _pooled(d[:, idx], c[:, idx], t[:, idx])  # [R, B] resampled episodes
        speed_ci.append(np.percentile(bsp, [2.5, 97.5], axis=1).T)
        c100_ci.append(np.percentile(bcc, [2.5, 97.5], axis=1).T)
    speed, c100 = np.stack(speed, 1), np.stack(c100, 1)
    meets = meets_criterion(speed, c100, criterion)
    return {
        "speed": speed.astype(np.float32),
        "collisions_per_100m": c100.astype(np.float32),
        "speed_ci": np.stack(speed_ci, 1).astype(np.float32),
        "collisions_per_100m_ci": np.stack(c100_ci, 1).astype(np.float32),
        "meets": meets,
    }
