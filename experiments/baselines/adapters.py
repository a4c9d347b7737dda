"""What rejax needs to learn on the Labmate simulator, and what the project needs back from it.

rejax 0.1.3 drives a gymnax 0.x environment: a five-value ``step`` ``(obs, state, reward,
done, info)`` and ``jax.vmap(env.step)`` over its parallel envs. The simulator's gymnax client
(:class:`sim.gymnax_env.LabmateGymnax`) is gymnax 1.x: six values, ``terminated`` and
``truncated`` apart, and a :meth:`~sim.gymnax_env.LabmateGymnax.batch_step` that runs the
costly orientation behaviour only for the envs whose episode ended (under ``vmap`` its
``lax.cond`` would run it in every env at every step). The adapters:

* :class:`RejaxLabmate`: the five-value step with ``done = terminated | truncated`` (rejax
  bootstraps with ``1 - done``), and **counters in the env state** that survive the
  auto-reset (training collisions, trials, distance, driving steps: rejax never sees an
  episode's end, and a robot owner pays for every collision);
* :class:`BatchStep`: a mixin for rejax's algorithms whose ``vmap_step`` is the env's
  :meth:`RejaxLabmate.batch_step`;
* :data:`ALGOS`: rejax's PPO and SAC with that mixin;
* :func:`mean_action` and :func:`act`: the policy's deterministic output read from the actor's
  distribution (rejax's ``act`` samples), and one function for the mean and the sampled action
  of the evaluations (:mod:`experiments.baselines.run`).

The episodes of the evaluations do not go through this adapter: they are the DCS run's
episodes (:func:`experiments.avoidance.program.drive_episodes`), with the learner's action.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

try:
    import rejax
    from flax import struct
    from gymnax.environments import environment
except ImportError as err:  # pragma: no cover - exercised where the extra is missing
    raise ImportError(
        "experiments.baselines needs rejax (0.1.3), an optional extra of this project: "
        "install it with `pip install 'dcsjax[baselines]'`"
    ) from err

from sim.gymnax_env import LabmateGymnax

__all__ = ["ALGOS", "BatchStep", "Counters", "RejaxLabmate", "act", "mean_action"]


@struct.dataclass
class Counters:
    """Totals over the whole run of one env (never reset by the auto-reset): ``collisions``
    (trials ended by a collision), ``trials`` (ended by a collision or the time limit),
    ``distance`` (m) and ``steps`` (driving steps)."""

    collisions: jax.Array
    trials: jax.Array
    distance: jax.Array
    steps: jax.Array

    @classmethod
    def zeros(cls) -> Counters:
        z = jnp.zeros((), jnp.int32)
        return cls(collisions=z, trials=z, distance=jnp.zeros((), jnp.float32), steps=z)

    def add(self, terminated, truncated, distance) -> Counters:
        return Counters(
            collisions=self.collisions + terminated.astype(jnp.int32),
            trials=self.trials + (terminated | truncated).astype(jnp.int32),
            distance=self.distance + distance,
            steps=self.steps + 1,
        )


@struct.dataclass
class CountedState(environment.EnvState):
    """The wrapped env's state (``inner``) and its :class:`Counters`; ``time`` mirrors
    ``inner.time`` (gymnax's field)."""

    inner: Any
    counters: Counters


class RejaxLabmate(environment.Environment):
    """:class:`sim.gymnax_env.LabmateGymnax` as rejax steps it: ``(obs, state, reward, done,
    info)`` with ``done = terminated | truncated`` (``info`` keeps both), the counters of
    :class:`Counters` in the state, and :meth:`batch_step` for a batch of envs."""

    def __init__(self, env: LabmateGymnax):
        super().__init__()
        self.env = env

    @property
    def default_params(self):
        return self.env.default_params

    @property
    def name(self) -> str:
        return self.env.name

    @property
    def num_actions(self) -> int:
        return self.env.num_actions

    def action_space(self, params=None):
        return self.env.action_space(params)

    def observation_space(self, params=None):
        return self.env.observation_space(params)

    def reset(self, key, params=None):
        obs, inner = self.env.reset(key, params)
        return obs, CountedState(time=inner.time, inner=inner, counters=Counters.zeros())

    @staticmethod
    def _wrap(state: CountedState, inner, terminated, truncated, info) -> CountedState:
        counters = state.counters.add(terminated, truncated, info["distance"])
        return CountedState(time=inner.time, inner=inner, counters=counters)

    def step(self, key, state: CountedState, action, params=None):
        """One env: the wrapped env's step (auto-reset included) with the counters updated."""
        obs, inner, reward, term, trunc, info = self.env.step(key, state.inner, action, params)
        return obs, self._wrap(state, inner, term, trunc, info), reward, term | trunc, info

    def batch_step(self, keys, states: CountedState, actions, params=None):
        """``jax.vmap(self.step)`` over a batch (the same keys give the same results), through
        the wrapped env's :meth:`~sim.gymnax_env.LabmateGymnax.batch_step`."""
        obs, inner, reward, term, trunc, info = self.env.batch_step(
            keys, states.inner, actions, params
        )
        new = jax.vmap(self._wrap)(states, inner, term, trunc, info)
        return obs, new, reward, term | trunc, info


class BatchStep:
    """Mixin for a rejax algorithm: its vectorized step is the env's ``batch_step`` (rejax's
    own is ``jax.vmap(env.step, in_axes=(0, 0, 0, None))``, which pays the orientation
    behaviour's branch in every env)."""

    @property
    def vmap_step(self):
        return self.env.batch_step


class PPO(BatchStep, rejax.PPO):
    """rejax's PPO stepping through :meth:`RejaxLabmate.batch_step`."""


class SAC(BatchStep, rejax.SAC):
    """rejax's SAC stepping through :meth:`RejaxLabmate.batch_step`."""


ALGOS = {"ppo": PPO, "sac": SAC}


def _normalized(algo, ts, obs):
    if getattr(algo, "normalize_observations", False):
        return algo.normalize_obs(ts.obs_rms_state, obs)
    return obs


def mean_action(algo, ts, obs):
    """The deterministic output of the actor of ``algo`` (trained state ``ts``) at ``obs``
    (``[..., n_sonars]``): PPO's Gaussian mean clipped to the action box, as its ``act``
    clips a sample; SAC's tanh-squashed mean, scaled to the box. Observations are normalized
    as the algorithm normalizes them."""
    obs = _normalized(algo, ts, obs)
    dist = algo.actor.apply(ts.actor_ts.params, obs, method="_action_dist")
    mu = dist.mean()
    box = algo.action_space
    if isinstance(algo, rejax.SAC):
        loc, scale = (box.high + box.low) / 2, (box.high - box.low) / 2
        return loc + scale * jnp.tanh(mu)
    return jnp.clip(mu, box.low, box.high)


def act(algo, ts, obs, key, which):
    """The evaluations' action at ``obs[n, n_sonars]`` (keys ``[n, 2]``): the mean action
    (``which`` 0) or a sample of the policy as rejax's ``act`` draws it (``which`` 1)."""
    mean = mean_action(algo, ts, obs)
    o = _normalized(algo, ts, obs)

    def sample(o1, k):
        return algo.actor.apply(ts.actor_ts.params, o1[None], k, method="act")[0]

    drawn = jax.vmap(sample)(o, key)
    return jnp.where(which == 0, mean, drawn)
