"""Exact 2-D geometry for the simulator: segments, rays, sonar wedges and the robot footprint.

All functions are pure ``jax.numpy`` and broadcast over leading axes of the segment arrays, so
one call handles all ``S`` wall segments of a world (``a, b: f32[S, 2]``). Invalid (padding)
segments are masked by the callers with ``+inf``.

Conventions: a point is ``f32[2]``; an angle is in radians, counter-clockwise from +x; a pose is
``(x, y, theta)``.

**Layout.** Each distance routine has a ``*_xy`` core that takes every coordinate as its own
array (``ax, ay, bx, by`` for the segments); the stacked form (``a, b: f32[..., 2]``) is a thin
wrapper that splits its arguments and calls the core, so the arithmetic is written once. Under
``vmap`` the cores never form a per-robot ``[..., 2]`` intermediate (such as ``a - p``) whose
interleaved x/y the vectorized loops would read with a stride. Measured at 1,024 seeds on the
2-core development CPU (two other jobs running; both versions compiled in one process, chunks
of 500 steps alternating, 16 pairs): the whole training step ran ×1.15 faster (pairs 0.92 to
1.33) than with the stacked arithmetic before it, the sonar cast alone ×1.5, with bit-identical
training records (training 1,024 seeds x 5,500 steps; 8 seeds x 60 trials, realistic and ideal
sonar; 64 seeds x 100 trials on two devices, where a few evaluation distance totals, 3 of 576
periodic and 3 of 1,536 final episodes, moved by an ulp or two, collisions and verdicts
equal). The formulas are the same; XLA's CPU backend may contract a product and a sum into
one fused multiply-add in one fusion and not in another (also in unchanged code next to a
changed one), so taken alone the two forms agree to an ulp or two, as the stacked form
already did between batched and unbatched calls.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

_EPS = 1e-12
INF = jnp.inf


def cross2(u, v):
    """z-component of the 2-D cross product, broadcasting over leading axes."""
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def dot2(u, v):
    return u[..., 0] * v[..., 0] + u[..., 1] * v[..., 1]


def unit(angle):
    """Unit vector(s) at ``angle``: ``f32[..., 2]``."""
    return jnp.stack([jnp.cos(angle), jnp.sin(angle)], axis=-1)


def _norm(w):
    return jnp.sqrt(jnp.maximum(dot2(w, w), 0.0))


def point_segment_distance(p, a, b):
    """Euclidean distance from point ``p`` to the segments ``[a, b]`` (``f32[...]``)."""
    return point_segment_distance_xy(
        p[..., 0], p[..., 1], a[..., 0], a[..., 1], b[..., 0], b[..., 1]
    )


def point_segment_distance_xy(px, py, ax, ay, bx, by):
    """:func:`point_segment_distance` on separate coordinate arrays."""
    abx, aby = bx - ax, by - ay
    apx, apy = px - ax, py - ay
    t = jnp.clip((apx * abx + apy * aby) / jnp.maximum(abx * abx + aby * aby, _EPS), 0.0, 1.0)
    dx, dy = apx - t * abx, apy - t * aby
    return jnp.sqrt(jnp.maximum(dx * dx + dy * dy, 0.0))


def ray_segment_distance(p, u, a, b):
    """Distance along the ray ``p + s u`` (``s >= 0``, ``u`` a unit vector) to each segment.

    ``+inf`` where the ray misses. A segment collinear with the ray counts as a miss (a set of
    measure zero; the wedge routine below still sees it).
    """
    return ray_segment_distance_xy(
        p[..., 0], p[..., 1], u[..., 0], u[..., 1], a[..., 0], a[..., 1], b[..., 0], b[..., 1]
    )


def ray_segment_distance_xy(px, py, ux, uy, ax, ay, bx, by):
    """:func:`ray_segment_distance` on separate coordinate arrays."""
    abx, aby = bx - ax, by - ay
    apx, apy = ax - px, ay - py
    den = ux * aby - uy * abx
    ok = jnp.abs(den) > 1e-12
    safe = jnp.where(ok, den, 1.0)
    s = (apx * aby - apy * abx) / safe
    t = (apx * uy - apy * ux) / safe
    hit = ok & (s >= 0.0) & (t >= 0.0) & (t <= 1.0)
    return jnp.where(hit, s, INF)


def _clip_interval(lo, hi, c0, c1):
    """Parametric clipping: intersect ``[lo, hi]`` with ``{t : c0 + c1 t >= 0}`` (elementwise)."""
    pos = c1 > 0.0
    neg = c1 < 0.0
    safe = jnp.where(c1 == 0.0, 1.0, c1)
    root = -c0 / safe
    lo = jnp.where(pos, jnp.maximum(lo, root), lo)
    hi = jnp.where(neg, jnp.minimum(hi, root), hi)
    # c1 == 0: the constraint holds for every t or for none.
    bad = (c1 == 0.0) & (c0 < 0.0)
    hi = jnp.where(bad, -1.0, hi)
    return lo, hi


def wedge_segment_distance(p, direction, half_angle, a, b, include_ray=True):
    """Exact minimum distance from the apex ``p`` to the part of each segment inside a wedge.

    The wedge (a sonar cone) has its apex at ``p``, axis angle ``direction`` and half-opening
    ``half_angle`` (``0 <= half_angle < pi/2``); it is unbounded in range. The part of a segment
    inside the (convex) wedge is one sub-segment ``t in [lo, hi]``, found by clipping the
    segment's parameter against the wedge's three half-planes (parametric clipping); the distance is
    then the point-to-sub-segment distance. ``half_angle = 0`` (an idealized beam) degenerates
    to a ray cast, which is also taken as an upper bound for every width (the axis lies in the
    wedge), so the result is exact for both. Returns ``f32[...]``, ``+inf`` where the segment
    does not enter the wedge.
    """
    return wedge_segment_distance_xy(
        p[..., 0], p[..., 1], direction, half_angle,
        a[..., 0], a[..., 1], b[..., 0], b[..., 1], include_ray,
    )  # fmt: skip


def wedge_segment_distance_xy(px, py, direction, half_angle, ax, ay, bx, by, include_ray=True):
    """:func:`wedge_segment_distance` on separate coordinate arrays (apex ``px, py``)."""
    # behind the barrier the trigonometry is computed once per wedge; without it XLA fuses
    # the cos/sin into every (wedge, segment) element of the consumers below (measured in the
    # compiled sonar cast: ~5 % of the training step at 1024 seeds on CPU; same values)
    d, dl, dr = jax.lax.optimization_barrier(
        (unit(direction), unit(direction + half_angle), unit(direction - half_angle))
    )
    abx, aby = bx - ax, by - ay
    w0x, w0y = ax - px, ay - py
    lo = jnp.zeros(abx.shape, abx.dtype)
    hi = jnp.ones(abx.shape, abx.dtype)
    # right of the left edge: cross(dl, w) <= 0
    lo, hi = _clip_interval(
        lo, hi, -(dl[..., 0] * w0y - dl[..., 1] * w0x), -(dl[..., 0] * aby - dl[..., 1] * abx)
    )
    # left of the right edge: cross(dr, w) >= 0
    lo, hi = _clip_interval(
        lo, hi, dr[..., 0] * w0y - dr[..., 1] * w0x, dr[..., 0] * aby - dr[..., 1] * abx
    )
    if include_ray:
        # in front of the apex: dot(d, w) >= 0 (only binding for half_angle = 0: for
        # 0 < half_angle < pi/2 the two edge half-planes already cut out exactly the wedge)
        lo, hi = _clip_interval(
            lo, hi, d[..., 0] * w0x + d[..., 1] * w0y, d[..., 0] * abx + d[..., 1] * aby
        )
    tp = -(w0x * abx + w0y * aby) / jnp.maximum(abx * abx + aby * aby, _EPS)
    t = jnp.clip(tp, lo, hi)
    qx, qy = w0x + t * abx, w0y + t * aby
    dist = jnp.sqrt(jnp.maximum(qx * qx + qy * qy, 0.0))
    dist = jnp.where(lo <= hi, dist, INF)
    if not include_ray:
        return dist
    return jnp.minimum(dist, ray_segment_distance_xy(px, py, d[..., 0], d[..., 1], ax, ay, bx, by))


def _to_frame_xy(pose, px, py):
    """:func:`to_frame` on separate coordinate arrays."""
    c, s = jnp.cos(pose[2]), jnp.sin(pose[2])
    wx, wy = px - pose[0], py - pose[1]
    return c * wx + s * wy, -s * wx + c * wy


def to_frame(pose, pts):
    """Express world points ``pts [..., 2]`` in the frame of ``pose = (x, y, theta)``."""
    return jnp.stack(_to_frame_xy(pose, pts[..., 0], pts[..., 1]), axis=-1)


def from_frame(pose, pts):
    """Map points given in the frame of ``pose`` to world coordinates."""
    c, s = jnp.cos(pose[2]), jnp.sin(pose[2])
    x = c * pts[..., 0] - s * pts[..., 1] + pose[0]
    y = s * pts[..., 0] + c * pts[..., 1] + pose[1]
    return jnp.stack([x, y], axis=-1)


def box_segment_intersects(hx, hy, a, b):
    """Separating-axis test: does the box ``|x| <= hx, |y| <= hy`` meet segments ``[a, b]``?"""
    return _box_intersects_xy(hx, hy, a[..., 0], a[..., 1], b[..., 0], b[..., 1])


def _box_intersects_xy(hx, hy, ax, ay, bx, by):
    ex, ey = 0.5 * (bx - ax), 0.5 * (by - ay)
    cx, cy = 0.5 * (ax + bx), 0.5 * (ay + by)
    aex, aey = jnp.abs(ex), jnp.abs(ey)
    return (
        (jnp.abs(cx) <= hx + aex)
        & (jnp.abs(cy) <= hy + aey)
        & (jnp.abs(ex * cy - ey * cx) <= hx * aey + hy * aex)
    )


def pose_box_intersects(pose, hx, hy, a, b):
    """:func:`box_segment_intersects` for the box at ``pose``, segments in world coordinates:
    the same arithmetic as ``box_segment_intersects(hx, hy, to_frame(pose, a), to_frame(pose,
    b))`` on separate x/y arrays, so no stacked ``[..., 2]`` intermediate is materialized (the
    simulator runs it in every sub-step)."""
    ax, ay = _to_frame_xy(pose, a[..., 0], a[..., 1])
    bx, by = _to_frame_xy(pose, b[..., 0], b[..., 1])
    return _box_intersects_xy(hx, hy, ax, ay, bx, by)


def box_segment_distance(hx, hy, a, b):
    """Distance between the axis-aligned box ``|x| <= hx, |y| <= hy`` and segments ``[a, b]``.

    Zero where they intersect. Exact: for disjoint convex sets the minimum is attained at a
    vertex of one of them, so it is the minimum over the box corners to the segment and the
    segment end points to the box; intersection is a separating-axis test (axes x, y and the
    segment normal). ``hx = hy = 0`` gives the point-segment distance (a circular robot).
    Written with squared distances and one square root (this is the simulator's inner loop).
    """
    return box_segment_distance_xy(hx, hy, a[..., 0], a[..., 1], b[..., 0], b[..., 1])


def box_segment_distance_xy(hx, hy, ax, ay, bx, by):
    """:func:`box_segment_distance` on separate coordinate arrays."""
    inter = _box_intersects_xy(hx, hy, ax, ay, bx, by)
    abx, aby = bx - ax, by - ay
    inv = 1.0 / jnp.maximum(abx * abx + aby * aby, _EPS)
    d2 = jnp.inf
    for sx, sy in ((1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)):
        wx, wy = sx * hx - ax, sy * hy - ay
        t = jnp.clip((wx * abx + wy * aby) * inv, 0.0, 1.0)
        dx, dy = wx - t * abx, wy - t * aby
        d2 = jnp.minimum(d2, dx * dx + dy * dy)
    for qx, qy in ((ax, ay), (bx, by)):
        qx = jnp.maximum(jnp.abs(qx) - hx, 0.0)
        qy = jnp.maximum(jnp.abs(qy) - hy, 0.0)
        d2 = jnp.minimum(d2, qx * qx + qy * qy)
    return jnp.where(inter, 0.0, jnp.sqrt(d2))


def footprint_clearance(pose, half_length, half_width, radius, a, b, offset=0.0):
    """Clearance from the robot footprint to each segment (``<= 0``: contact).

    The footprint is a rounded box: the box ``|x| <= half_length, |y| <= half_width`` in the
    robot frame, grown by ``radius`` (``radius = 0``: a square/rectangle; half sizes 0: a
    circle). ``offset`` shifts the box along the robot's x axis (used for swept shapes).
    """
    return footprint_clearance_xy(
        pose, half_length, half_width, radius, a[..., 0], a[..., 1], b[..., 0], b[..., 1], offset
    )


def footprint_clearance_xy(pose, half_length, half_width, radius, ax, ay, bx, by, offset=0.0):
    """:func:`footprint_clearance` on separate coordinate arrays."""
    ax, ay = _to_frame_xy(pose, ax, ay)
    bx, by = _to_frame_xy(pose, bx, by)
    # the same arithmetic as subtracting the stacked shift (offset, 0 * offset)
    ax, ay, bx, by = ax - offset, ay - 0.0 * offset, bx - offset, by - 0.0 * offset
    return box_segment_distance_xy(half_length, half_width, ax, ay, bx, by) - radius
