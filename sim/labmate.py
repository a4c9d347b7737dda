"""A pure-JAX simulator of the TRC Labmate with eight cone sonars (paper §4.1-4.2).

Gymnax-shaped (without depending on gymnax)::

    env = LabmateEnv(SimConfig())
    params = make_params(world=training_world())          # validated, outside jit
    obs, state = env.reset(key, params)
    obs, state, reward, done, info = env.step(key, state, action, params)

``SimConfig`` (frozen, hashable) holds everything that fixes a shape or a loop length;
``SimParams`` is a pytree of ``float32`` arrays (including the world) that may be swept under
``vmap`` without recompiling. SI units: m, rad, s.

Model, per control period ``dt``:

* **Drive** (jog mode): the command ``(v, omega)`` is clipped to ``[v_min, v_max] x
  [-omega_max, omega_max]``; in each of ``n_substeps`` sub-steps the velocities move towards it
  by at most ``acc * h`` and the pose follows the exact circular arc for constant ``(v, omega)``.
  If the footprint would touch a wall the robot stops at the last free sub-step pose (bumper).
* **Sonars**: reading ``i`` is the exact minimum distance from the sensor to any wall inside
  its cone (``cone_width``; 0 = one ray), times ``1 + noise * N(0, 1)``, clipped to
  ``[x_min, x_max]``; no echo within ``x_max`` -> ``x_max`` (time-out).
* **Trial end** (§4.2): a collision (bumper, or a trigger sonar's noise-free distance below
  ``trigger_dist``) or ``max_trial_steps`` steps. Then the orientation behaviour
  (:func:`orient`) backs up if needed and turns the robot: after a collision towards free space,
  after a time-out by a uniformly random angle. The robot is never teleported.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from . import geometry as g
from .culling import step_params
from .params import SimConfig, SimParams, make_params
from .reward import paper_reward
from .worlds import World

# --------------------------------------------------------------------------- state


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class SimState:
    pose: jax.Array  # f32[3] (x, y, theta)
    vel: jax.Array  # f32[2] current (v, omega)
    t: jax.Array  # i32 steps in the current trial
    trial_distance: jax.Array  # f32 distance travelled in the current trial (m)
    readings: jax.Array  # f32[K] last sonar readings (the observation)
    pending: jax.Array  # i32 0: none, 1: collision, 2: time-out awaiting orientation

    def replace(self, **kw) -> SimState:
        return dataclasses.replace(self, **kw)


# --------------------------------------------------------------------------- kinematics


def arc_step(pose, v, omega, h):
    """Exact pose after driving ``h`` seconds at constant ``(v, omega)`` (circular arc).

    ``Delta x = v h cos(theta + omega h / 2) sinc(omega h / 2)`` (same with sin for y), which
    equals ``v/omega (sin(theta + omega h) - sin theta)`` and stays exact as omega -> 0.
    """
    half = 0.5 * omega * h
    s = jnp.sinc(half / jnp.pi)
    mid = pose[2] + half
    step = v * h * s
    return jnp.stack(
        [pose[0] + step * jnp.cos(mid), pose[1] + step * jnp.sin(mid), pose[2] + omega * h]
    )


def wrap_angle(a):
    return jnp.mod(a + jnp.pi, 2 * jnp.pi) - jnp.pi


def clearance(pose, params: SimParams, offset=0.0, extra_length=0.0):
    """Minimum footprint-to-wall clearance (m, ``<= 0``: contact) over valid segments."""
    w = params.world
    c = g.footprint_clearance(
        pose,
        params.half_length + extra_length,
        params.half_width,
        params.radius,
        w.walls[:, 0],
        w.walls[:, 1],
        offset,
    )
    return jnp.min(jnp.where(w.valid, c, jnp.inf))


def sonar_distances(pose, params: SimParams):
    """Noise-free sonar distances ``f32[K]``: exact wedge minimum (``inf`` = nothing in cone)."""
    w = params.world
    m = params.mounts
    p = g.from_frame(pose, m[:, :2])[:, None, :]  # [K, 1, 2]
    ang = (pose[2] + m[:, 2])[:, None]
    a, b = w.walls[None, :, 0], w.walls[None, :, 1]
    half = 0.5 * params.cone_width

    def wedge(_):
        return g.wedge_segment_distance(p, ang, half, a, b, include_ray=False)

    def ray(_):
        return g.ray_segment_distance(p, g.unit(ang), a, b)

    # [decision] cones narrower than 0.1 deg are cast as one ray (the idealized sonar); a
    # real branch unless cone_width itself is batched under vmap
    d = jax.lax.cond(half > 1e-3, wedge, ray, None)  # [K, S]
    return jnp.min(jnp.where(w.valid[None, :], d, jnp.inf), axis=1)


def in_contact(pose, params: SimParams):
    """Does the footprint touch a wall? (``clearance <= 0``; a separating-axis test when the
    footprint has no rounded corners, which is a real branch unless ``radius`` is batched)."""
    w = params.world

    def box(_):
        hit = g.pose_box_intersects(
            pose, params.half_length, params.half_width, w.walls[:, 0], w.walls[:, 1]
        )
        return jnp.any(w.valid & hit)

    def rounded(_):
        return clearance(pose, params) <= 0.0

    return jax.lax.cond(params.radius > 0.0, rounded, box, None)


def sonar_readings(key, distances, params: SimParams):
    """Readings from true distances: 5 % relative noise, clip to [x_min, x_max], time-out."""
    eps = jax.random.normal(key, distances.shape, jnp.float32)
    # [decision] noise multiplies echoes only; a time-out reads exactly x_max
    noisy = jnp.clip(distances * (1.0 + params.noise * eps), params.x_min, params.x_max)
    return jnp.where(distances >= params.x_max, params.x_max, noisy).astype(jnp.float32)


def drive(pose, vel, action, params: SimParams, n_substeps: int):
    """Integrate one control period. Returns ``(pose, vel, bumped, distance)``."""
    h = params.dt / n_substeps
    cmd_v = jnp.clip(action[0], params.v_min, params.v_max)
    cmd_w = jnp.clip(action[1], -params.omega_max, params.omega_max)

    def body(carry, _):
        pose, v, w, stopped, dist = carry
        v1 = v + jnp.clip(cmd_v - v, -params.acc_v * h, params.acc_v * h)
        w1 = w + jnp.clip(cmd_w - w, -params.acc_omega * h, params.acc_omega * h)
        new = arc_step(pose, v1, w1, h)
        hit = in_contact(new, params)
        move = ~stopped & ~hit
        pose = jnp.where(move, new, pose)
        dist = dist + jnp.where(move, jnp.abs(v1) * h, 0.0)
        stopped = stopped | hit
        v = jnp.where(stopped, 0.0, v1)
        w = jnp.where(stopped, 0.0, w1)
        return (pose, v, w, stopped, dist), None

    init = (pose, vel[0], vel[1], jnp.array(False), jnp.array(0.0, jnp.float32))
    (pose, v, w, bumped, dist), _ = jax.lax.scan(body, init, None, length=n_substeps)
    return pose, jnp.stack([v, w]), bumped, dist


# --------------------------------------------------------------------------- orientation


def orient_pose(
    key, pose, collided, params: SimParams, config: SimConfig, arcs: bool | None = None
):
    """The orientation behaviour (paper §4.2) as one cheap, analytic pass.

    1. **Back up** (only if needed): the first distance ``b`` in ``config.orient_backups`` for
       which the straight path to ``pose - b * heading`` is free (the swept footprint, a
       longer rounded box, has clearance > 0) and at the new pivot a disc of the footprint's
       circumscribed radius + ``orient_margin`` is free, so the robot can then turn on the
       spot to *any* heading without touching a wall.
    2. **Turn.** After a time-out: by a uniformly random angle. After a collision: towards free
       space. From the pivot, a polar profile of exact wedge minima (``orient_bins`` wedges)
       gives, for each candidate heading, a lower bound on every trigger sonar's distance
       (a wall point within distance ``r`` of a sensor mounted ``|m|`` from the pivot lies
       within ``r + |m|`` of the pivot, in the polar sector spanned by the mount direction and
       the cone). [decision] Pick the smallest turn whose bound is ``>= free_dist``; if none,
       the most open heading.

    ``arcs``: ``None`` (default) — straight back-ups, then the arcs below where none frees the
    robot; ``False`` / ``True`` — only the one or the other (:func:`orient_where` runs the
    arcs in a second compacted pass). With ``arcs=True`` — the fallback when no straight
    back-up frees the robot, e.g. flush against a side wall, where a differential drive cannot
    turn on the spot — the back-up is a straight part of ``config.orient_arc_starts`` metres
    followed by an arc (every length of ``config.orient_arc_lengths`` at every curvature of
    ``config.orient_arcs``) whose swept footprint is checked at ``orient_arc_samples`` poses
    along it; the arc moves the pivot sideways, and the turn counts from the arc's end heading.
    [decision]

    Cost: ``len(orient_backups)`` point/box distances + ``orient_bins`` wedges per segment,
    independent of the outcome (the arc fallback: one footprint clearance per arc sample).
    Returns ``(pose, ok, backup, turn)``; ``ok`` means the final
    pose is collision-free with margin and every trigger sonar's true distance is
    ``>= trigger_dist + orient_margin`` (after a collision) — guaranteed by construction.
    """
    if arcs is None:  # straight back-ups, and the arc fallback where none frees the robot
        out = orient_pose(key, pose, collided, params, config, arcs=False)
        if not config.orient_arcs:
            return out

        def with_arcs(_):
            return orient_pose(key, pose, collided, params, config, arcs=True)

        return jax.lax.cond(out[1], lambda _: out, with_arcs, None)
    w = params.world
    a, b = w.walls[:, 0], w.walls[:, 1]
    th = pose[2]
    u = jnp.stack([jnp.cos(th), jnp.sin(th)])
    backs = jnp.asarray(config.orient_backups, jnp.float32)
    rc = jnp.hypot(params.half_length, params.half_width) + params.radius

    def feasible(bk):
        pivot = pose[:2] - bk * u
        disc = jnp.min(jnp.where(w.valid, g.point_segment_distance(pivot, a, b), jnp.inf))
        swept = clearance(pose, params, offset=-0.5 * bk, extra_length=0.5 * jnp.abs(bk))
        path = swept > 0.0
        return path & (disc >= rc + params.orient_margin), path & (disc > rc), pivot

    if not arcs:
        ok_margin, ok_tight, pivots = jax.vmap(feasible)(backs)
        # [decision] a robot flush against a wall may have no pivot with the full margin
        # (backing up along its heading does not move it away from a side wall); then accept
        # a pivot where turning on the spot is merely free (disc > circumscribed radius),
        # rather than leave it trapped in a loop of one-step trials
        ok_b = jnp.where(jnp.any(ok_margin), ok_margin, ok_tight)
        any_b = jnp.any(ok_b)
        ib = jnp.argmax(ok_b)
        backup = jnp.where(any_b, backs[ib], 0.0)
        pivot = jnp.where(any_b, pivots[ib], pose[:2])
    else:
        grid = np.meshgrid(
            config.orient_arc_starts, config.orient_arc_lengths, config.orient_arcs, indexing="ij"
        )
        pre, dist, kap = (jnp.asarray(x, jnp.float32).ravel() for x in grid)
        frac = jnp.linspace(0.0, 1.0, config.orient_arc_samples + 1, dtype=jnp.float32)[1:]

        def arc_feasible(b0, bk, kappa):
            straight = clearance(pose, params, offset=-0.5 * b0, extra_length=0.5 * b0) > 0.0
            start = jnp.concatenate([pose[:2] - b0 * u, pose[2:]])
            along = jax.vmap(lambda f: arc_step(start, -bk, -bk * kappa, f))(frac)
            path = straight & jnp.all(jax.vmap(lambda q: clearance(q, params))(along) > 0.0)
            end = along[-1]
            disc = jnp.min(jnp.where(w.valid, g.point_segment_distance(end[:2], a, b), jnp.inf))
            return path & (disc >= rc + params.orient_margin), path & (disc > rc), end

        ok_margin, ok_tight, ends = jax.vmap(arc_feasible)(pre, dist, kap)
        ok_b = jnp.where(jnp.any(ok_margin), ok_margin, ok_tight)
        any_b = jnp.any(ok_b)
        ib = jnp.argmax(ok_b)
        backup = jnp.where(any_b, pre[ib] + dist[ib], 0.0)
        pivot = jnp.where(any_b, ends[ib, :2], pose[:2])
        th = jnp.where(any_b, ends[ib, 2], th)  # the turn counts from the arc's end heading

    # polar profile around the pivot, bins relative to the current heading
    nb = config.orient_bins
    delta = 2 * math.pi / nb
    rel = delta * jnp.arange(nb, dtype=jnp.float32)
    prof = g.wedge_segment_distance(
        pivot[None, None, :],
        (th + rel)[:, None],
        0.5 * delta + 1e-4,
        a[None],
        b[None],
        include_ray=False,
    )
    prof = jnp.min(jnp.where(w.valid[None, :], prof, jnp.inf), axis=1)  # [nb]
    # sector of each sonar relative to the robot heading: hull of mount direction and cone
    m = params.mounts
    rm = jnp.hypot(m[:, 0], m[:, 1])
    gam = jnp.where(rm > 1e-6, jnp.arctan2(m[:, 1], m[:, 0]), m[:, 2])
    off = wrap_angle(gam - m[:, 2])
    half = 0.5 * params.cone_width
    lo = m[:, 2] + jnp.minimum(off, -half)
    hi = m[:, 2] + jnp.maximum(off, half)
    mid, hw = 0.5 * (lo + hi), 0.5 * (hi - lo)
    # bin j seen from candidate heading k sits at relative angle (j - k) delta
    overlap = jnp.abs(wrap_angle(rel[None, :] - mid[:, None])) <= 0.5 * delta + hw[:, None] + 1e-4
    idx = (np.arange(nb)[:, None] + np.arange(nb)[None, :]) % nb  # [k, j - k]
    shifted = prof[idx]  # [k, m] = prof[k + m]
    bound = jnp.min(jnp.where(overlap[None], shifted[:, None, :], jnp.inf), axis=2) - rm[None]
    opening = jnp.min(jnp.where(params.trigger_mask[None], bound, jnp.inf), axis=1)  # [nb]
    opening = jnp.minimum(opening, params.x_max)
    turn_k = wrap_angle(rel)
    free = opening >= params.free_dist
    score = jnp.where(free, 10.0 - jnp.abs(turn_k), opening - 10.0)
    k = jnp.argmax(score)
    rand_turn = jax.random.uniform(key, (), jnp.float32, -jnp.pi, jnp.pi)
    turn = jnp.where(collided, turn_k[k], rand_turn)
    turn = jnp.where(any_b, turn, 0.0)
    new_pose = jnp.stack([pivot[0], pivot[1], wrap_angle(th + turn)])
    ok = any_b & (~collided | (opening[k] >= params.trigger_dist + params.orient_margin))
    return new_pose, ok, backup, turn


def orient(key, state: SimState, params: SimParams, config: SimConfig, arcs: bool | None = None):
    """Apply the orientation behaviour to a state whose trial just ended (``state.pending``).
    ``arcs``: ``None`` — straight back-ups, then the arc fallback where none frees the robot
    (:func:`orient_pose`); ``False`` / ``True`` — only the one or the other.

    Returns the new state of the next trial (``t = 0``, stopped, fresh readings) and an info
    dict ``{orient_ok, orient_backup, orient_turn}``. Exposed separately so that batched
    callers can run it in its own pass over only the robots that need it.
    """
    k_rot, k_noise = jax.random.split(key)
    collided = state.pending == 1
    pose, ok, backup, turn = orient_pose(k_rot, state.pose, collided, params, config, arcs)
    readings = sonar_readings(k_noise, sonar_distances(pose, params), params)
    new = SimState(
        pose=pose,
        vel=jnp.zeros(2, jnp.float32),
        t=jnp.array(0, jnp.int32),
        trial_distance=jnp.array(0.0, jnp.float32),
        readings=readings,
        pending=jnp.array(0, jnp.int32),
    )
    return new, {"orient_ok": ok, "orient_backup": backup, "orient_turn": turn}


def orient_where(keys, states, mask, params, config: SimConfig, params_axis=None):
    """The orientation behaviour for the robots in ``mask`` only, over a batch.

    Under ``vmap`` both branches of ``lax.cond`` run for every robot; here the indices of the
    masked robots are compacted into fixed-size chunks of ``config.orient_pass_size`` rows
    (default ``max(4, batch // 32)``) processed by a ``lax.while_loop`` until none is left
    (zero passes when the mask is empty). Unmasked robots keep their state. Returns the new
    states and the per-robot orientation info (``orient_ok`` etc.; defaults where unmasked).
    ``params_axis`` as in :meth:`LabmateEnv.batch_step`.
    """
    from dcsjax.batching import apply_where

    n = keys.shape[0]
    cap = min(config.orient_pass_size or max(4, n // 32), n)
    z = jnp.zeros(n, jnp.float32)
    oinfo0 = {"orient_ok": jnp.ones(n, bool), "orient_backup": z, "orient_turn": z}

    def one(carry, key, p):
        return orient(key, carry[0], p, config=config, arcs=False)

    new, oinfo = apply_where(
        one, mask, (states, oinfo0), (keys, params), arg_axes=(0, params_axis), cap=cap
    )
    if not config.orient_arcs:
        return new, oinfo

    # the arc fallback, in a second compacted pass over the (rare) robots no straight back-up
    # freed, from their states before the first pass (zero passes when there is none)
    def arc(carry, key, p, st):
        return orient(key, st, p, config=config, arcs=True)

    stuck = mask & ~oinfo["orient_ok"]
    return apply_where(
        arc, stuck, (new, oinfo), (keys, params, states), arg_axes=(0, params_axis, 0), cap=cap
    )


# --------------------------------------------------------------------------- env


class LabmateEnv:
    """The simulator with a fixed static config (hashable; safe to close over in ``jit``)."""

    def __init__(self, config: SimConfig | None = None, reward_fn: Callable | None = None):
        self.config = config or SimConfig()
        # [decision] the environment's reward is the paper's (eqs. 17-18, r_final; sim.reward)
        self.reward_fn = reward_fn or paper_reward

    def default_params(self, world: World | None = None, **kw) -> SimParams:
        return make_params(world, config=self.config, **kw)

    # ---- gymnax-shaped API
    def reset(self, key, params: SimParams):
        """Robot at the world's start position, heading + U(-heading_jitter, heading_jitter)."""
        k_h, k_n = jax.random.split(key)
        start = params.world.start
        th = start[2] + jax.random.uniform(k_h, (), jnp.float32, -1.0, 1.0) * params.heading_jitter
        pose = jnp.stack([start[0], start[1], wrap_angle(th)]).astype(jnp.float32)
        readings = sonar_readings(k_n, sonar_distances(pose, params), params)
        state = SimState(
            pose=pose,
            vel=jnp.zeros(2, jnp.float32),
            t=jnp.array(0, jnp.int32),
            trial_distance=jnp.array(0.0, jnp.float32),
            readings=readings,
            pending=jnp.array(0, jnp.int32),
        )
        return readings, state

    def step_core(self, key, state: SimState, action, params: SimParams):
        """Drive, sense and detect the trial end; no orientation. Returns
        ``(terminal_state, reward, info, orient_key)``; ``terminal_state.pending`` is 1 after a
        collision, 2 after a time-out."""
        k_noise, k_orient = jax.random.split(key)
        action = jnp.asarray(action, jnp.float32)
        # the walls this step can reach (config.cull_slots; the full world when off): exact
        # for the drive and the sensing of this step, see sim.culling
        near = step_params(state.pose, params, self.config)
        pose, vel, bumped, dist = drive(state.pose, state.vel, action, near, self.config.n_substeps)
        true = sonar_distances(pose, near)
        readings = sonar_readings(k_noise, true, params)
        # [decision] the trigger uses the noise-free distance, so noise cannot end a trial
        triggered = jnp.any(params.trigger_mask & (true < params.trigger_dist))
        collision = bumped | triggered
        t = state.t + 1
        timeout = ~collision & (t >= self.config.max_trial_steps)
        done = collision | timeout
        term = SimState(
            pose=pose,
            vel=vel,
            t=t,
            trial_distance=state.trial_distance + dist,
            readings=readings,
            pending=jnp.where(collision, 1, jnp.where(timeout, 2, 0)).astype(jnp.int32),
        )
        info = {
            "collision": collision,
            "bumper": bumped,
            "sonar_trigger": triggered,
            "timeout": timeout,
            "done": done,
            "distance": dist,
            "trial_distance": term.trial_distance,
            "trial_steps": t,
            "pose": pose,
            "terminal_obs": readings,
            "true_distances": true,
        }
        reward = self.reward_fn(state, action, term, info, params)
        return term, reward, info, k_orient

    def step(self, key, state: SimState, action, params: SimParams):
        """``(obs, state, reward, done, info)``; on ``done`` the returned state/obs are those of
        the next trial (after the orientation behaviour), the terminal ones are in ``info``."""
        term, reward, info, k_orient = self.step_core(key, state, action, params)
        if not self.config.orient_in_step:
            return term.readings, term, reward, info["done"], info

        def do(_):
            return orient(k_orient, term, params, self.config)

        def skip(_):
            z = jnp.array(0.0, jnp.float32)
            return term, {"orient_ok": jnp.array(True), "orient_backup": z, "orient_turn": z}

        new, oinfo = jax.lax.cond(info["done"], do, skip, None)
        info = {**info, **oinfo}
        return new.readings, new, reward, info["done"], info

    def orient(self, key, state: SimState, params: SimParams):
        return orient(key, state, params, self.config)

    def advance(self, keys, orient_keys, states, actions, params, params_axis=None):
        """One iteration of the experiment's loop over a batch: the one transition that
        training and the evaluations share (:mod:`experiments.avoidance.program`).

        A robot whose trial ended at the previous iteration (``states.pending`` 1 after a
        collision, 2 after a time-out) runs the orientation behaviour now (with
        ``orient_keys``; it does not drive); the others drive, sense and detect the trial end
        (:meth:`step_core` with ``keys``). So the controller sees the terminal readings, with
        the trial's last reinforcement, one iteration before the next trial starts: that is
        when it learns from the collision (paper §3, eqs. 11-14). [decision] The iteration
        that orients costs one control period of loop time and no driving time; the
        evaluations count only driving iterations in their time.

        Returns ``(states, info)``: the merged states, and :meth:`step_core`'s info for every
        robot (meaningful where ``~pending``: the caller masks it) plus ``"pending"``, the
        mask of the robots that oriented. Equals :meth:`batch_step` over two iterations when
        ``orient_keys`` are the orientation keys :meth:`step_core` would split off (tested).
        ``params_axis`` as in :meth:`batch_step`."""
        pending = states.pending > 0
        term, _, info, _ = jax.vmap(self.step_core, in_axes=(0, 0, 0, params_axis))(
            keys, states, actions, params
        )
        oriented, _ = orient_where(orient_keys, states, pending, params, self.config, params_axis)
        n = pending.shape[0]
        new = jax.tree.map(
            lambda a, b: jnp.where(pending.reshape((n,) + (1,) * (a.ndim - 1)), a, b),
            oriented,
            term,
        )
        return new, {**info, "pending": pending, "vel": term.vel}

    def batch_step(self, keys, states, actions, params, params_axis=None):
        """``vmap(step)`` over a batch, with the orientation behaviour in a separate pass.

        Under ``vmap`` both branches of ``lax.cond`` run for every robot; here the (costly)
        orientation runs only for the robots whose trial ended: their indices are compacted
        into fixed-size chunks of ``orient_pass_size`` rows (default ``max(4, batch // 32)``)
        processed by a ``lax.while_loop`` until none is left (zero passes when no trial
        ended). The result equals ``vmap(step)`` with the same keys.
        ``params_axis``: ``None`` (shared params) or a ``vmap`` in_axes prefix (e.g. ``0``, or a
        ``SimParams`` with ``world=0`` and ``None`` elsewhere for per-robot worlds).
        """
        core = jax.vmap(self.step_core, in_axes=(0, 0, 0, params_axis))
        term, reward, info, k_or = core(keys, states, actions, params)
        done = info["done"]
        new, oinfo = orient_where(k_or, term, done, params, self.config, params_axis)
        info = {**info, **oinfo}
        return new.readings, new, reward, done, info


# --------------------------------------------------------------------------- functional API


def _env(config):
    return LabmateEnv(config) if config is not None else LabmateEnv()


def reset(key, params: SimParams, config: SimConfig | None = None):
    """Functional form of :meth:`LabmateEnv.reset`."""
    return _env(config).reset(key, params)


def step(key, state: SimState, action, params: SimParams, config: SimConfig | None = None):
    """Functional form of :meth:`LabmateEnv.step` (the paper's reward)."""
    return _env(config).step(key, state, action, params)
