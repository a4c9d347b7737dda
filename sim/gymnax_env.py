"""The Labmate simulator as a gymnax 1.x ``Environment`` (optional extra: ``dcsjax[gymnax]``).

::

    from sim.gymnax_env import LabmateGymnax

    env = LabmateGymnax()                         # training world, realistic sonar, orient mode
    params = env.default_params                   # LabmateEnvParams(sim=SimParams, max_steps...)
    obs, state = env.reset(key, params)
    obs, state, reward, terminated, truncated, info = env.step(key, state, action, params)

* **Observation**: the eight sonar readings (m), ``Box(x_min, x_max, (n_sonars,))``.
* **Action**: ``(v, omega)``, ``Box([v_min, -omega_max], [v_max, omega_max], (2,))``; the
  simulator clips out-of-range commands.
* **Reward**: the paper's reinforcement (eqs. 17-18, :func:`sim.reinforcement`), i.e.
  ``Psi(s_t) - Psi(s_{t-1})`` and ``reward_collision`` (-100) on the step that collides.
* **terminated**: a collision (bumper contact or a front sonar's noise-free distance below
  ``trigger_dist``). **truncated**: ``time >= max_steps_in_episode`` on a step that did not
  collide. The two are never both true. The simulator's own static time-out
  (``SimConfig.max_trial_steps``) is disabled inside the client (its ``sim_config`` sets it to
  ``2**31 - 1``); ``config.max_trial_steps`` only gives the default ``max_steps_in_episode``,
  which is traced (change it without recompiling).
* **Reset modes** (what the auto-reset of ``step`` does when an episode ends):
  ``"orient"`` (default, the paper's protocol §4.2: no teleport; the orientation behaviour
  :func:`sim.orient` backs the robot up if needed and turns it, towards free space after a
  collision, by a random angle after a truncation, and the next episode starts there) or
  ``"teleport"`` (the usual gymnax auto-reset: ``reset_env``, the world's start position with
  a random heading). The first ``reset`` is the same in both modes.

See docs/gymnax.md.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp

try:
    from flax import struct
    from gymnax.environments import environment, spaces
except ImportError as err:  # pragma: no cover - exercised by a test that hides gymnax
    raise ImportError(
        "sim.gymnax_env needs gymnax (>= 1.1) and flax, which are an optional extra of this "
        "project: install them with `pip install 'dcsjax[gymnax]'` (or `pip install gymnax`)"
    ) from err

from dcsjax.validation import ConfigError, check_int

from .labmate import LabmateEnv, SimState, orient, orient_where
from .params import SimConfig, SimParams, make_params, validate_params
from .reward import paper_reward
from .worlds import World, fit_world, stack_worlds, training_world

__all__ = ["RESET_MODES", "LabmateEnvParams", "LabmateEnvState", "LabmateGymnax"]

RESET_MODES = ("orient", "teleport")

# [decision] the simulator's own static time-out is pushed out of reach (int32 max) so that
# only gymnax's traced `max_steps_in_episode` truncates; a truncation then runs the
# orientation behaviour as the simulator's time-out would (random turn)
_NO_TIMEOUT = 2**31 - 1


@struct.dataclass
class LabmateEnvState(environment.EnvState):
    """gymnax state: ``time`` (steps in the current episode, int32; equals ``sim.t``) and the
    simulator's :class:`sim.SimState` (pose, velocities, last readings)."""

    sim: SimState


@struct.dataclass
class LabmateEnvParams(environment.EnvParams):
    """Traced parameters: the simulator's :class:`sim.SimParams` (world, sonar model, limits,
    reward weights ``psi_weights`` and ``reward_collision``) and ``max_steps_in_episode``
    (int32, gymnax-style truncation). Changing any value does not recompile; build them with
    :meth:`LabmateGymnax.make_params` (validated) or ``params.replace(...)`` on arrays."""

    # redeclared without gymnax's default (1) so that `sim` (no default) may follow
    max_steps_in_episode: jax.Array = struct.field()
    sim: SimParams


class LabmateGymnax(environment.Environment):
    """The TRC Labmate simulator as a gymnax ``Environment`` (continuous actions).

    Args:
        config: static :class:`sim.SimConfig` (shapes, sub-steps, orientation candidates);
            ``config.max_trial_steps`` becomes the default ``max_steps_in_episode``.
        world: the default world (one :class:`sim.World`; default
            ``sim.training_world(config.max_segments)``); it is stored fitted
            (:func:`sim.fit_world`, bit-identical results in fewer segment slots).
        sonar: ``"realistic"`` (20 deg cones, 5 % noise) or ``"ideal"`` (one ray, no noise),
            as in :func:`sim.make_params`.
        reset_mode: ``"orient"`` (default; after an episode ends the robot is not teleported,
            the next episode starts where the orientation behaviour leaves it) or
            ``"teleport"`` (gymnax's usual auto-reset to the start position, random heading).
        reward_fn: the simulator's reward hook (default :func:`sim.paper_reward`).

    ``self.config`` is the config as given; ``self.sim_config`` the one the simulator runs
    with (``max_segments`` of the fitted world, ``max_trial_steps`` out of reach).
    """

    def __init__(
        self,
        config: SimConfig | None = None,
        world: World | None = None,
        sonar: str = "realistic",
        reset_mode: str = "orient",
        *,
        reward_fn: Callable | None = None,
    ):
        super().__init__()
        if reset_mode not in RESET_MODES:
            raise ConfigError(
                f"LabmateGymnax: reset_mode = {reset_mode!r} is not allowed: one of {RESET_MODES}"
            )
        config = config or SimConfig()
        if not isinstance(config, SimConfig):
            raise ConfigError(f"LabmateGymnax: config must be a sim.SimConfig, not {config!r}")
        world = training_world(config.max_segments) if world is None else world
        if not isinstance(world, World) or world.walls.ndim != 3:
            raise ConfigError(
                "LabmateGymnax: world must be one sim.World (for one world per env use "
                "LabmateGymnax.params_for_worlds)"
            )
        # [decision] the default world is stored fitted: same results, fewer segment slots
        self.world = fit_world(world)
        self.config = config
        self.sonar = sonar
        self.reset_mode = reset_mode
        self.sim_config = dataclasses.replace(
            config, max_segments=self.world.max_segments, max_trial_steps=_NO_TIMEOUT
        )
        self.sim_env = LabmateEnv(self.sim_config, reward_fn or paper_reward)
        self._default_params = self.make_params()

    # ------------------------------------------------------------------ parameters

    def make_params(
        self,
        world: World | None = None,
        *,
        max_steps_in_episode: int | None = None,
        **overrides,
    ) -> LabmateEnvParams:
        """Validated params for one world (default: the env's world), ``sonar`` as the env,
        any :class:`sim.SimParams` field overridden by keyword (e.g. ``reward_collision``)."""
        world = self.world if world is None else fit_world(world)
        cfg = dataclasses.replace(self.sim_config, max_segments=world.max_segments)
        sim_params = make_params(world, sonar=self.sonar, config=cfg, **overrides)
        steps = max_steps_in_episode
        steps = self.config.max_trial_steps if steps is None else steps
        check_int("LabmateGymnax max_steps_in_episode", steps, lo=1, hi=_NO_TIMEOUT - 1)
        return LabmateEnvParams(max_steps_in_episode=jnp.asarray(steps, jnp.int32), sim=sim_params)

    @property
    def default_params(self) -> LabmateEnvParams:
        """The env's world with the defaults of :func:`sim.make_params` (built once)."""
        return self._default_params

    def params_for_worlds(
        self,
        worlds: Sequence[World] | World,
        params: LabmateEnvParams | None = None,
        *,
        broadcast: bool = True,
    ) -> LabmateEnvParams:
        """Params with one world per env: a leading env axis ``M`` on every leaf.

        ``worlds``: a list of single worlds or a stacked ``World`` (leading axis ``M``). Each is
        fitted (:func:`sim.fit_world`) and padded to the largest fitted size, then stacked; the
        other fields of ``params`` (default :attr:`default_params`, unbatched) are broadcast,
        so ``jax.vmap(env.step, in_axes=(0, 0, 0, 0))`` needs no hand-written ``in_axes``.
        Padding rows are masked, so each env sees exactly its own world.

        ``broadcast=False`` batches the world only (the other fields stay shared); use it with
        ``in_axes=(0, 0, 0, env.params_axes(params))`` or :meth:`batch_step`. It is faster:
        a batched ``cone_width`` or ``radius`` turns the simulator's sonar-model and footprint
        branches (``lax.cond``) into both-branch selects under ``vmap``.
        """
        if isinstance(worlds, World):
            if worlds.walls.ndim == 3:
                worlds = [worlds]
            elif worlds.walls.ndim == 4:
                m = worlds.walls.shape[0]
                worlds = [jax.tree.map(lambda x, i=i: x[i], worlds) for i in range(m)]
            else:
                raise ConfigError(
                    f"params_for_worlds: World.walls has shape {worlds.walls.shape}: expected "
                    "[S, 2, 2] or a stack [M, S, 2, 2]"
                )
        worlds = list(worlds)
        if not worlds or not all(isinstance(w, World) and w.walls.ndim == 3 for w in worlds):
            raise ConfigError("params_for_worlds: give a non-empty list of single sim.World")
        base = self.default_params if params is None else params
        if self.params_axes(base) is not None:
            raise ConfigError("params_for_worlds: params are already batched (give unbatched)")
        fitted = [fit_world(w) for w in worlds]
        size = max(w.max_segments for w in fitted)
        # fit_world with multiple = cap = size pads every world to exactly `size` slots
        stacked = stack_worlds([fit_world(w, multiple=size, max_segments=size) for w in fitted])
        n = len(worlds)

        def bc(x):
            x = jnp.asarray(x)
            return jnp.broadcast_to(x, (n,) + x.shape) if broadcast else x

        names = [f.name for f in dataclasses.fields(SimParams) if f.name != "world"]
        sim_params = SimParams(**{k: bc(getattr(base.sim, k)) for k in names}, world=stacked)
        validate_params(sim_params, dataclasses.replace(self.sim_config, max_segments=size))
        return LabmateEnvParams(max_steps_in_episode=bc(base.max_steps_in_episode), sim=sim_params)

    def params_axes(self, params: LabmateEnvParams):
        """The ``vmap`` in_axes of ``params``: ``None`` (nothing batched), ``0`` (every leaf has
        a leading env axis) or a ``LabmateEnvParams`` prefix with ``0``/``None`` per leaf. A leaf
        counts as batched when it has one axis more than in :attr:`default_params`."""
        ref = self.default_params

        def axis(x, r):
            d = jnp.ndim(x) - jnp.ndim(r)
            if d not in (0, 1):
                raise ConfigError(
                    f"LabmateGymnax: a params leaf has shape {jnp.shape(x)}, expected "
                    f"{jnp.shape(r)} or one leading env axis more"
                )
            return 0 if d == 1 else None

        axes = jax.tree.map(axis, params, ref)
        flags = [a == 0 for a in jax.tree.leaves(axes)]  # the None entries are not leaves
        n_leaves = len(jax.tree.leaves(ref))
        if not flags:
            return None
        return 0 if len(flags) == n_leaves else axes

    # ------------------------------------------------------------------ gymnax interface

    @property
    def name(self) -> str:
        return "Labmate"

    @property
    def num_actions(self) -> int:
        return 2

    def action_space(self, params: LabmateEnvParams | None = None) -> spaces.Box:
        """``(v, omega)`` in ``[v_min, v_max] x [-omega_max, omega_max]`` (unbatched params)."""
        p = (self.default_params if params is None else params).sim
        low = jnp.stack([p.v_min, -p.omega_max]).astype(jnp.float32)
        high = jnp.stack([p.v_max, p.omega_max]).astype(jnp.float32)
        return spaces.Box(low, high, (2,), jnp.float32)

    def observation_space(self, params: LabmateEnvParams | None = None) -> spaces.Box:
        """Sonar readings in ``[x_min, x_max]`` (m), one per sonar (unbatched params)."""
        p = (self.default_params if params is None else params).sim
        return spaces.Box(p.x_min, p.x_max, (self.sim_config.n_sonars,), jnp.float32)

    def observe(self, key, state: LabmateEnvState, action, params: LabmateEnvParams):
        del key, action, params
        return state.sim.readings

    def get_obs(self, state: LabmateEnvState, params=None, key=None):
        return state.sim.readings

    def is_terminated(self, state: LabmateEnvState, params: LabmateEnvParams) -> jax.Array:
        """A collision ended the step that produced ``state`` (``sim.pending == 1``)."""
        return state.sim.pending == 1

    def reset_env(self, key, params: LabmateEnvParams):
        """Start position of the world, heading + U(-heading_jitter, heading_jitter)."""
        obs, s = self.sim_env.reset(key, params.sim)
        return obs, LabmateEnvState(time=jnp.zeros((), jnp.int32), sim=s)

    def step_env(self, key, state: LabmateEnvState, action, params: LabmateEnvParams):
        """The raw transition (:meth:`sim.LabmateEnv.step_core`): drive, sense, reward;
        ``terminated`` = collision. No time limit, no reset."""
        term, reward, info, _ = self.sim_env.step_core(key, state.sim, action, params.sim)
        new = LabmateEnvState(time=state.time + 1, sim=term)
        return term.readings, new, reward, info["collision"], info

    @partial(jax.jit, static_argnames=("self",))
    def reset_to_pose(self, key, pose, params: LabmateEnvParams | None = None):
        """``(obs, state)`` of a new episode with the robot at ``pose = (x, y, theta)``, stopped,
        with fresh readings (noise from ``key``). The pose is not checked for collisions."""
        p = (self.default_params if params is None else params).sim
        pose = jnp.asarray(pose, jnp.float32)
        # [decision] the simulator's own reset with the start moved to `pose` and no heading
        # jitter, so the state is built (and kept consistent) by the simulator alone
        at = p.replace(world=p.world.replace(start=pose), heading_jitter=jnp.zeros_like(p.dt))
        readings, s = self.sim_env.reset(key, at)
        return readings, LabmateEnvState(time=jnp.zeros((), jnp.int32), sim=s)

    def next_episode(self, key, ended: LabmateEnvState, params: LabmateEnvParams):
        """The auto-reset: ``(obs, state, orient_info)`` of the episode after ``ended`` (whose
        ``sim.pending`` is 1 after a collision, 2 after a truncation)."""
        if self.reset_mode == "orient":
            s, oinfo = orient(key, ended.sim, params.sim, self.sim_config)
            return s.readings, LabmateEnvState(time=jnp.zeros((), jnp.int32), sim=s), oinfo
        obs, state = self.reset_env(key, params)
        return obs, state, _no_orient(())

    @partial(jax.jit, static_argnames=("self",))
    def step(
        self,
        key: jax.Array,
        state: LabmateEnvState,
        action: jax.Array,
        params: LabmateEnvParams | None = None,
    ) -> tuple[Any, LabmateEnvState, jax.Array, jax.Array, jax.Array, dict[str, Any]]:
        """gymnax's ``step``: ``(obs, state, reward, terminated, truncated, info)``.

        When the episode ends, ``obs``/``state`` already belong to the next episode
        (:meth:`next_episode`: oriented in place or teleported, per ``reset_mode``); the last
        observation of the ended one is ``info["final_observation"]``. ``info`` also holds the
        simulator's entries (``collision``, ``bumper``, ``sonar_trigger``, ``pose``,
        ``distance``, ``true_distances``, ``orient_ok``, ...), with ``timeout`` = truncated.
        """
        # overridden (not gymnax's step) because the base auto-reset cannot see the ended
        # state, which the orientation behaviour starts from
        if params is None:
            params = self.default_params
        key_step, key_reset = jax.random.split(key)
        obs_st, state_st, reward, terminated, info = self.step_env(key_step, state, action, params)
        truncated, ended = self._truncate(state_st, terminated, params)
        done = terminated | truncated

        def restart(_):
            return self.next_episode(key_reset, ended, params)

        def keep(_):
            return obs_st, state_st, _no_orient(())

        # [decision] lax.cond: a single env pays for the auto-reset only when an episode ends
        obs, new, oinfo = jax.lax.cond(done, restart, keep, None)
        info = _info(info, oinfo, terminated, truncated, obs_st)
        obs, new = _detach(obs, new)
        return obs, new, reward, terminated, truncated, info

    @partial(jax.jit, static_argnames=("self",))
    def batch_step(self, keys, states, actions, params: LabmateEnvParams | None = None):
        """``jax.vmap(env.step)`` over a batch (same keys, same results), faster.

        Under ``vmap`` both branches of the auto-reset's ``lax.cond`` run for every env, so
        the orientation behaviour would be paid on every step; here it runs only for the envs
        whose episode ended (:func:`sim.labmate.orient_where`, compacted passes). ``params``: shared
        (unbatched), batched on every leaf (:meth:`params_for_worlds`) or on some leaves; the
        in_axes are found by :meth:`params_axes`.
        """
        if params is None:
            params = self.default_params
        # [decision] batched leaves are recognised by their shape (one axis more than default)
        pax = self.params_axes(params)
        ks = jax.vmap(jax.random.split)(keys)
        key_step, key_reset = ks[:, 0], ks[:, 1]
        obs_st, state_st, reward, terminated, info = jax.vmap(
            self.step_env, in_axes=(0, 0, 0, pax)
        )(key_step, states, actions, params)
        truncated, ended = jax.vmap(self._truncate, in_axes=(0, 0, pax))(
            state_st, terminated, params
        )
        done = terminated | truncated
        n = done.shape[0]
        if self.reset_mode == "orient":
            sax = pax.sim if isinstance(pax, LabmateEnvParams) else pax
            sim_new, oinfo = orient_where(
                key_reset, ended.sim, done, params.sim, self.sim_config, sax
            )
            new = LabmateEnvState(time=jnp.where(done, 0, state_st.time), sim=sim_new)
            obs = sim_new.readings
        else:
            obs_re, state_re = jax.vmap(self.reset_env, in_axes=(0, pax))(key_reset, params)

            def pick(a, b):
                return jnp.where(done.reshape((n,) + (1,) * (a.ndim - 1)), a, b)

            new = jax.tree.map(pick, state_re, state_st)
            obs = pick(obs_re, obs_st)
            oinfo = jax.vmap(_no_orient)(jnp.zeros(n))
        info = _info(info, oinfo, terminated, truncated, obs_st)
        obs, new = _detach(obs, new)
        return obs, new, reward, terminated, truncated, info

    # ------------------------------------------------------------------ helpers

    def _truncate(self, state_st: LabmateEnvState, terminated, params: LabmateEnvParams):
        # [decision] truncated only without a collision: terminated and truncated are exclusive
        truncated = self.is_truncated(state_st, params) & ~terminated
        pending = jnp.where(truncated, 2, state_st.sim.pending).astype(jnp.int32)
        return truncated, state_st.replace(sim=state_st.sim.replace(pending=pending))


def _detach(obs, state):
    # [decision] no differentiable transitions (gymnax's default policy): outputs are detached
    return jax.tree.map(jax.lax.stop_gradient, (obs, state))


def _no_orient(_):
    z = jnp.zeros((), jnp.float32)
    return {"orient_ok": jnp.array(True), "orient_backup": z, "orient_turn": z}


def _info(info, oinfo, terminated, truncated, obs_st):
    done = terminated | truncated
    return {
        **info,
        **oinfo,
        "timeout": truncated,
        "done": done,
        "terminated": terminated,
        "truncated": truncated,
        "final_observation": obs_st,
    }
