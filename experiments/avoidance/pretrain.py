"""Supervised pre-training of the controller on a hand-coded behaviour (paper §2, Fig. 2:
combining learning paradigms; §4's "augmented by ... additional self-supervised learning").

``controller.init = "pretrained"``: before REINFORCE starts, the simulator's reactive wanderer
(:func:`sim.render.wander_policy`: sonar readings → ``(v, ω)``) drives the robot in the
training world and the controller's prototypical actions ``μ_j`` are fitted to its actions
with the library's supervised DCS rule (:class:`dcsjax.supervised.Supervised`: the gradient of
``½‖μ(s) − u_wander(s)‖²`` on the output weights of eq. 1/9, growth by error- and
distance-driven insertion, competitive Hebbian topology, eq. 4, Kohonen centers, eq. 15). The
fitted network becomes the controller's: same centers, lateral connections and ``μ``; the
certainties and values are set as below; REINFORCE then starts from it (eqs. 10-14).

1. :func:`demonstrations` — ``n`` (readings, wanderer action) pairs: ``N_POSES`` robots from
   :func:`sim.free_poses` of the training world, driven for ``ceil(n / N_POSES)`` steps each in
   one jitted, vmapped scan (``env.batch_step``: after a collision or time-out the orientation
   behaviour turns the robot, as in training), with a fixed seed.
2. :func:`fit_mu` — a growing supervised DCS of at most ``n_units`` units on the shuffled
   pairs: one growing pass, then one fine-tuning pass with frozen centers and no growth (two
   jitted scans of :meth:`Supervised.fit`; the same program, only values change).
3. :func:`controller_network` — the controller's network: ``σ_j = (σ_v⁰, σ_ω⁰)`` and
   ``V_j = 0`` for every unit, resources 0.

Measured (2-core CPU, the defaults: 32,000 demonstrations, 50 units, d = 1 m): on 16,000
held-out readings (other start poses and noise) μ differs from the wanderer's action by an RMSE
of 0.043 m/s in v and 0.27 rad/s in ω (the wanderer's own spread: 0.11 and 0.56). The
least-squares output weights for the same centers and neighbourhoods reach 0.040 and 0.24, so
the limit is the width d and the neighbourhood readout, not the on-line fit: the wanderer's ω
saturates at ±1 within a few dm of reading. The sign of ω agrees on 92 % of the readings where
the wanderer turns at more than 0.3 rad/s. Driven by its mean action (16 robots × 150 s) it
goes 0.42 m/s with 3.4 collisions per 100 m in the training world (the wanderer: 0.43 m/s,
4.1), 0.37 m/s and 21 per 100 m in the test world (the wanderer: 0.34 m/s, 22). About 20 s,
mostly compiling.

:func:`pretrained_network` runs the first two once per process for each distinct input (a
small cache), so that a sweep's grid points, a resume and loading a run's agents do not repeat
them.
"""

from __future__ import annotations

import hashlib
import math

import jax
import jax.numpy as jnp
import numpy as np

import sim
from dcsjax import network as net
from dcsjax.network import DCSConfig, DCSParams, DCSState
from dcsjax.reinforce import ReinforceDCS
from dcsjax.supervised import Supervised, SupervisedParams
from dcsjax.validation import check_int
from experiments.avoidance import streams

# [decision] 16 demonstration robots, each from its own pose of sim.free_poses (pose 0 is the
# world's start), so the demonstrations cover the training world, not one trajectory
N_POSES = 16
# [decision] one fixed seed for the demonstrations' start poses, sonar noise and shuffling:
# the pre-trained controller is the same for every seed of a run and every run
SEED = streams.SEEDS["pretrain"]
# [decision] the supervised rule's own rates and thresholds (not the controller's, which are
# calibrated to TD errors of -100): steps as the probe problems' (dcsjax.probes), in units of
# (m/s, rad/s) squared errors; d, alpha and theta are the controller's (the readout and the
# topology must be those REINFORCE continues with)
GROW = dict(eps_b=0.01, eps_n=0.001, err_threshold=0.5, act_threshold=0.05, resource_decay=0.999)
TUNE = dict(eps_b=0.0, eps_n=0.0, err_threshold=1e9, act_threshold=0.0, resource_decay=0.999)
LEARNING_RATE = 0.5  # growing pass
TUNE_RATE = 0.1  # fine-tuning pass


def demonstrations(
    env: sim.LabmateEnv, p_sim: sim.SimParams, n: int, seed: int = SEED, n_poses: int = N_POSES
) -> tuple[np.ndarray, np.ndarray]:
    """``(readings f32[n, K], actions f32[n, 2])``: what the wanderer saw and did, robot after
    robot within each step (host arrays). ``seed`` picks the start poses (``sim.free_poses``)
    and the sonar noise; another seed gives held-out demonstrations."""
    check_int("demonstrations: n", n, lo=1)
    steps = math.ceil(n / n_poses)
    poses = jnp.asarray(sim.free_poses(p_sim.world, n_poses, seed=seed), jnp.float32)
    reads, acts = _drive(env, steps)(p_sim, poses, jax.random.key(seed))
    k = reads.shape[-1]
    return np.asarray(reads).reshape(-1, k)[:n], np.asarray(acts).reshape(-1, 2)[:n]


_DRIVES: dict = {}


def _drive(env: sim.LabmateEnv, steps: int):
    """The jitted demonstration drive for ``env``'s static configuration (one per config)."""
    from sim.render import wander_policy  # (matplotlib is imported only when needed)

    key = (env.config, steps)
    if key not in _DRIVES:

        @jax.jit
        def run(p, poses, key):
            keys = jax.random.split(key, poses.shape[0])

            def start(k, pose):
                # [decision] each robot starts at its pose itself (no heading jitter)
                at = p.replace(world=p.world.replace(start=pose), heading_jitter=0.0 * p.dt)
                return env.reset(streams.reset_key(k), at)[1]

            states = jax.vmap(start)(keys, poses)
            base = jax.vmap(streams.step_base)(keys)

            def body(states, t):
                kt = jax.vmap(lambda k: jax.random.fold_in(k, t))(base)
                obs = states.readings
                u = jax.vmap(wander_policy, in_axes=(0, None))(obs, p)
                _, states, _, _, _ = env.batch_step(kt, states, u, p)
                return states, (obs, u)

            return jax.lax.scan(body, states, jnp.arange(steps))[1]

        _DRIVES[key] = run
    return _DRIVES[key]


def supervised_params(dcs: DCSParams) -> tuple[SupervisedParams, SupervisedParams]:
    """The growing and the fine-tuning pass's parameters for the controller's ``dcs``."""
    shared = dict(d=dcs.d, alpha=dcs.alpha, theta=dcs.theta)
    grow = SupervisedParams.create(
        learning_rate=LEARNING_RATE,
        insert_interval=100.0,
        dcs=DCSParams.create(**shared, **GROW),
    )
    tune = SupervisedParams.create(
        learning_rate=TUNE_RATE,
        insert_interval=100.0,
        dcs=DCSParams.create(**shared, **TUNE),
    )
    return grow, tune


def fit_mu(xs, ys, n_units: int, dcs: DCSParams, seed: int = SEED) -> DCSState:
    """A supervised DCS (one output leaf ``mu``) of at most ``n_units`` units fitted on-line to
    ``ys[i] = u(xs[i])`` (the samples shuffled with ``seed``): one growing pass, then one
    fine-tuning pass with frozen centers."""
    xs, ys = np.asarray(xs, np.float32), np.asarray(ys, np.float32)
    learner = Supervised(DCSConfig(n_max=n_units, dim=xs.shape[1], outputs={"mu": ys.shape[1]}))
    # [decision] shuffled: on-line SGD on consecutive steps of the same robots would chase
    # the current trajectory
    order = np.random.default_rng(seed).permutation(len(xs))
    xs, ys = jnp.asarray(xs[order]), jnp.asarray(ys[order])
    grow, tune = supervised_params(dcs)
    fit = jax.jit(learner.fit)
    state, _ = fit(learner.init(), xs, ys, grow)
    state, _ = fit(state, xs, ys, tune)
    return state.net


def controller_network(ctl: ReinforceDCS, fitted: DCSState, sigma_v0, sigma_w0) -> DCSState:
    """The controller's network from a fitted ``mu`` network: its active units (centers,
    lateral connections, ``μ``) in the first slots, ``σ_j = (σ_v⁰, σ_ω⁰)`` (eq. 16's
    certainties) **[decision]: the wanderer shows what to do, not how sure to be; the small
    certainties of eq. 16 let REINFORCE explore around it**, ``V_j = 0`` **[decision]: the
    critic has seen no reinforcement yet (eq. 16's rule starts at 0 too)** and resources 0
    **[decision]: the resource is the squared TD error from here on (§3.2)**."""
    active = np.asarray(fitted.active)
    idx = np.flatnonzero(active)
    k = len(idx)
    sigma0 = np.zeros((k, ctl.action_dim), np.float64)
    sigma0[:, 0] = float(sigma_v0)
    sigma0[:, 1:] = float(sigma_w0)
    return net.from_prototypes(
        ctl.config,
        np.asarray(fitted.centers)[idx],
        {
            "mu": np.asarray(fitted.outputs["mu"])[idx],
            "sigma": sigma0,
            "value": np.zeros((k,)),
        },
        lateral=np.asarray(fitted.lateral)[np.ix_(idx, idx)],
    )


_CACHE: dict = {}
CACHE_SIZE = 64  # [decision] the fitted networks of a run with several (each ~50 kB), per process


def pretrained_network(
    ctl: ReinforceDCS,
    env: sim.LabmateEnv,
    p_sim: sim.SimParams,
    dcs: DCSParams,
    sigma_v0,
    sigma_w0,
    n_samples: int,
    n_units: int,
    seed: int = SEED,
) -> DCSState:
    """The pre-trained controller network (see the module docstring) in ``ctl``'s layout. The
    demonstrations and the fit run once per process for each distinct input (keyed by every
    value they depend on); the certainties are set on each call."""
    check_int("pretrained_network: n_units", n_units, lo=1, hi=ctl.n_max)
    h = hashlib.sha256()
    for leaf in jax.tree.leaves((p_sim, dcs)):
        a = np.asarray(leaf)
        h.update(f"{a.dtype}{a.shape}".encode())
        h.update(a.tobytes())
    key = (ctl.obs_dim, ctl.action_dim, env.config, n_samples, n_units, seed, h.hexdigest())
    if key not in _CACHE:
        xs, ys = demonstrations(env, p_sim, n_samples, seed=seed)
        if len(_CACHE) >= CACHE_SIZE:
            _CACHE.pop(next(iter(_CACHE)))
        _CACHE[key] = fit_mu(xs, ys, n_units, dcs, seed=seed)
    return controller_network(ctl, _CACHE[key], sigma_v0, sigma_w0)


__all__ = [
    "N_POSES",
    "SEED",
    "controller_network",
    "demonstrations",
    "fit_mu",
    "pretrained_network",
    "supervised_params",
]
