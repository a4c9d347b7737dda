"""Per-robot wall culling: each step casts the sonar wedges and tests the footprint against a
fixed-size list of the ``K = SimConfig.cull_slots`` wall segments nearest to the robot instead
of every slot of the world, with the results of the full cast (see the caveat below).

**The candidate list.** At the start of a step (the pose before the drive), the distance from
the robot's centre to every valid segment (:func:`sim.geometry.point_segment_distance`, one
cheap distance per slot) ranks the slots, and the ``K`` nearest (``jax.lax.top_k``; padding
slots rank last) are gathered into a ``K``-slot world (:func:`cull_world`) that the step's
drive (every sub-step's contact test) and its sonar cast use in place of the full one. Nothing
is stored between steps (no state, no refresh to keep consistent with a changed pose), and
every shape is static.

**Why the results are exact.** Let ``R`` be the safe radius (:func:`safe_radius`): the
largest sonar mount distance from the centre plus ``x_max``, or the footprint's circumscribed
radius if larger, plus the farthest the centre can move in one control period
(``dt * max(v_max, -v_min)``: the velocity moves towards the clipped command without
overshoot, and an arc is never longer than its speed times its time) and a margin for the
float32 rounding of the ranking distances. Then

* a wall point that a sonar sees closer than ``x_max`` after the drive, or that touches the
  footprint at any sub-step pose, belongs to a segment within ``R`` of the centre before the
  drive;
* if at most ``K`` valid segments lie within ``R`` of the centre, the ``K`` nearest contain
  them all (ties at the boundary included: every segment outside ``R`` ranks behind them);
* every element of the cast (one wedge against one segment, one footprint test against one
  segment) is computed from the same floats by the same elementwise code, and a minimum (or
  an any) over a subset that contains the minimizing segment equals the minimum over all: the
  minimum is exact and does not depend on the order of its reduction.

So the step's pose, velocity, bumper, readings, trigger and reward equal the unculled ones,
and ``info["true_distances"]`` equals them below ``x_max``; at or beyond ``x_max`` (a time-out
either way, reading exactly ``x_max``) a culled true distance is some value ``>= x_max``,
possibly ``inf``, where the unculled one is the distance to a farther wall. The orientation
behaviour, :func:`sim.reset` and :func:`sim.orient` always cast against the full world (they
move the robot farther than one step; the compacted orientation pass is rare).

*The one caveat: fused multiply-adds.* "The same elementwise code" gives the same floats only
if XLA compiles it the same way, and XLA's CPU backend contracts a product and a sum into one
fused multiply-add (one rounding instead of two) per fusion and vector shape, which the
culled (``K`` per-robot slots) and the full (``S`` shared slots) casts need not share. Probed
on the 2-core development CPU (AVX-512) with rollouts of 100 steps, parameters traced as the
experiment passes them: bit-identical in 31 of 32 configurations (the shipped and random
worlds, 1-256 robots, realistic and ideal sonar, box and rounded footprints) and in the
experiment's training records (8 seeds x 60 trials and 64 seeds x 100 trials, both worlds,
``run.cull_slots = 17``); ``K = 16`` of 64 slots at 256 robots differed by one ulp in 0.01 %
of the distances from the first step on (then the trajectories part, as they do across batch
sizes). With the parameters baked into the program as constants, other fusions gave one-ulp
differences too. The candidates themselves are exact: the segment that attains every
minimum below ``x_max`` is always among them.

**[decision] Too many segments near the robot: a configuration error, not a fallback.** Under
``vmap`` a per-robot fallback to the full cast (``lax.cond`` on a batched predicate) runs both
branches for every robot, which would cost more than never culling. Instead
:func:`sim.make_params` (:func:`check_cull_slots`) computes, for the world and parameters it
validates, a conservative static bound on the number of valid segments within ``R`` of *any*
point of the plane (:func:`max_segments_within`: a grid over the world's bounding box grown by
``R``, each cell counting the segments within ``R`` plus half its diagonal of its centre) and
raises :class:`CullSlotsError` (a :class:`ConfigError`) naming ``SimConfig.cull_slots`` and the
allowed values when ``K`` is smaller. The bound covers every pose, also poses in contact or
inside obstacles, so the guarantee does not depend on where the robots drive. It assumes what
the simulator itself maintains: parameters as validated (a world or ``x_max`` swapped into the
parameters after :func:`sim.make_params` is not re-checked) and velocities within the limits
(every state the simulator produces). ``K >=`` the world's slots casts against all of them
(culling off for that world), so one ``K`` can serve a small and a large world. With the
default robot and sonar, ``R`` = 2.54 m and the shipped worlds need ``K >= 11`` (training, 22
segments in 24 slots) and ``K >= 17`` (test, 33 in 40), so the experiment needs
``run.cull_slots >= 17``.

**Speed: off by default** (``cull_slots = 0``). Measured on the 2-core development CPU with two
other jobs running, A/B in one process, chunks alternating: the training step at 1,024 seeds
with ``run.cull_slots = 17`` ran at 0.96x the full cast's speed (median of 6 pairs,
``python -m experiments.bench.train --seeds 1024 --steps 500 --repeats 6 --cull-slots 17
--ab``), with the same trial records. The simulator's step alone (1,024 robots): 0.66x in the
training world (``K`` = 16 of 24 slots) and 0.60x in the test world (24 of 40). Two costs
eat the smaller cast: the ranking (``top_k`` over the slots, on this CPU more than half of
the step's whole cast), and the per-robot segment arrays themselves, which are slower to
stream than the shared ones of the full cast (the same gathers with the ranking left out:
0.95x and 0.99x). In a 30 x 30 m world with 178 segments (184 slots, ``K`` = 24) the cast
without the ranking would be 2.4x faster, but with it 0.9x: a cheaper ranking, or a candidate
list refreshed every few steps by a batch-level pass (a real branch, outside ``vmap``), is
what large worlds would need.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from dcsjax.validation import ConfigError

from . import geometry as g
from .worlds import World, np_point_segment_distance

# [decision] the rounding margin of the ranking distances (m), plus a part relative to the
# largest coordinate: float32 point-segment distances are off by a few ulps of the
# coordinates, far below both
MARGIN_ABS = 0.01
MARGIN_REL = 1e-5
# [decision] the static bound's grid: cells of CELL m, at most MAX_CELLS per axis (coarser
# cells give a looser, still valid bound)
CELL = 0.1
MAX_CELLS = 400


# --------------------------------------------------------------------------- in the step (jnp)


def candidates(pose, world: World, k: int):
    """Indices ``i32[k]`` of the ``k`` slots of ``world`` nearest to the centre ``pose[:2]``
    (valid segments first, by point-segment distance; padding slots rank last)."""
    w = world.walls
    d = g.point_segment_distance_xy(
        pose[0], pose[1], w[:, 0, 0], w[:, 0, 1], w[:, 1, 0], w[:, 1, 1]
    )
    d = jnp.where(world.valid, d, jnp.inf)
    return jax.lax.top_k(-d, k)[1]


def cull_world(world: World, idx) -> World:
    """The slots ``idx`` of ``world`` as a world of their own (the same floats, gathered)."""
    return world.replace(walls=world.walls[idx], valid=world.valid[idx])


def step_params(pose, params, config):
    """``params`` with its world culled to the ``config.cull_slots`` slots nearest to
    ``pose`` (the parameters of one step, exact for it, see the module docstring); ``params``
    itself when culling is off or the world has no more slots than that."""
    k = config.cull_slots
    if k <= 0 or k >= params.world.walls.shape[-3]:
        return params
    world = params.world
    return params.replace(world=cull_world(world, candidates(pose, world, k)))


# --------------------------------------------------------------------------- static (NumPy)


def safe_radius(params, max_coord: float = 0.0) -> float:
    """The safe radius ``R`` (m) of the module docstring for validated ``params`` (scalars or
    arrays: the largest value over them), ``max_coord`` the largest ``|coordinate|`` of the
    world (for the rounding margin)."""
    f = lambda x: float(np.max(np.asarray(x, np.float64)))  # noqa: E731
    m = np.asarray(params.mounts, np.float64)
    mount = float(np.max(np.hypot(m[..., 0], m[..., 1])))
    hl, hw = np.asarray(params.half_length, np.float64), np.asarray(params.half_width, np.float64)
    circ = float(np.max(np.hypot(hl, hw) + np.asarray(params.radius, np.float64)))
    travel = f(params.dt) * max(f(params.v_max), -float(np.min(np.asarray(params.v_min))), 0.0)
    reach = max(mount + f(params.x_max), circ)
    return reach + travel + MARGIN_ABS + MARGIN_REL * max_coord


def max_segments_within(world: World, radius: float) -> int:
    """An upper bound on the number of valid segments of ``world`` (one world or a stack:
    the largest over them) within ``radius`` of any point of the plane.

    A grid of square cells (side ``CELL``, coarser for very large worlds) covers the
    segments' bounding box grown by ``radius``; a point of a cell is within half the cell's
    diagonal of its centre, so every segment within ``radius`` of the point is within
    ``radius`` + half diagonal of the centre, and the largest such count over the centres
    bounds the count at every point of the box. Outside the grown box no segment is within
    ``radius``."""
    walls = np.asarray(world.walls, np.float64)
    valid = np.asarray(world.valid, bool)
    walls = walls.reshape((-1,) + walls.shape[-3:])
    valid = valid.reshape((-1,) + valid.shape[-1:])
    best = 0
    for w, v in zip(walls, valid):
        seg = w[v]
        if len(seg) == 0:
            continue
        pts = seg.reshape(-1, 2)
        lo, hi = pts.min(0) - radius, pts.max(0) + radius
        cell = max(CELL, float(np.max(hi - lo)) / MAX_CELLS)
        nx, ny = (int(math.ceil(float(e) / cell)) for e in hi - lo)
        xs = lo[0] + cell * (np.arange(max(nx, 1)) + 0.5)
        ys = lo[1] + cell * (np.arange(max(ny, 1)) + 0.5)
        reach = radius + cell * math.sqrt(0.5)
        for y in ys:  # one row of cells at a time (bounded memory)
            centres = np.stack([xs, np.full_like(xs, y)], -1)[:, None]  # [P, 1, 2]
            d = np_point_segment_distance(centres, seg[None, :, 0], seg[None, :, 1])  # [P, S]
            best = max(best, int(np.max(np.sum(d <= reach, axis=1))))
    return best


def required_slots(params) -> tuple[int, float]:
    """``(K_min, R)``: the smallest ``SimConfig.cull_slots`` that is exact for the world and
    parameters of ``params`` (:func:`max_segments_within` at the safe radius ``R``)."""
    w = np.asarray(params.world.walls)
    v = np.asarray(params.world.valid, bool)
    coords = np.abs(w[v]) if v.any() else np.zeros(1)
    r = safe_radius(params, float(np.max(coords)))
    return max_segments_within(params.world, r), r


class CullSlotsError(ConfigError):
    """``SimConfig.cull_slots`` too small for exact culling in a world (a :class:`ConfigError`
    that callers naming the setting otherwise, such as the experiment's ``run.cull_slots``,
    can catch by type)."""


def check_cull_slots(params, config) -> None:
    """Raise :class:`CullSlotsError` when ``config.cull_slots`` is on (``> 0``) and smaller
    than the world's slots, but too small for exact culling in ``params``' world."""
    k = config.cull_slots
    slots = params.world.walls.shape[-3]
    if k <= 0 or k >= slots:
        return
    need, r = required_slots(params)
    if k < need:
        raise CullSlotsError(
            f"SimConfig.cull_slots = {k} is too small for this world: up to {need} valid wall "
            f"segments lie within the safe radius {r:.3f} m of a robot (sonar reach x_max + "
            f"mount offset, plus one step's travel), so the {k} nearest can miss one; allowed: "
            f"0 (off) or an integer >= {need} ({slots} or more casts against all {slots} slots)"
        )
