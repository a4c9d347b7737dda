"""Exact 2-D geometry for the simulator: segments, rays, sonar wedges and the robot footprint.

All functions are pure ``jax.numpy`` and broadcast over leading axes of the segment arrays, so
one call handles all ``S`` wall segments of a world (``a, b: f32[S, 2]``). Invalid (padding)
segments are masked by the callers with ``+inf``.

Conventions: a point is ``f32[2]``; an angle is in radians, counter-clockwise from +x; a pose is
``(x, y, theta)``.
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
    ab = b - a
    ap = p - a
    t = jnp.clip(dot2(ap, ab) / jnp.maximum(dot2(ab, ab), _EPS), 0.0, 1.0)
    return _norm(ap - t[..., None] * ab)


def ray_segment_distance(p, u, a, b):
    """Distance along the ray ``p + s u`` (``s >= 0``, ``u`` a unit vector) to each segment.

    ``+inf`` where the ray misses. A segment collinear with the ray counts as a miss (a set of
    measure zero; the wedge routine below still sees it).
    """
    ab = b - a
    ap = a - p
    den = cross2(u, ab)
    ok = jnp.abs(den) > 1e-12
    safe = jnp.where(ok, den, 1.0)
    s = cross2(ap, ab) / safe
    t = cross2(ap, u) / safe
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
    # behind the barrier the trigonometry is computed once per wedge; without it XLA fuses
    # the cos/sin into every (wedge, segment) element of the consumers below (measured in the
    # compiled sonar cast: ~5 % of the training step at 1024 seeds on CPU; same values)
    d, dl, dr = jax.lax.optimization_barrier(
        (unit(direction), unit(direction + half_angle), unit(direction - half_angle))
    )
    ab = b - a
    w0 = a - p
    lo = jnp.zeros(ab.shape[:-1], ab.dtype)
    hi = jnp.ones(ab.shape[:-1], ab.dtype)
    # right of the left edge: cross(dl, w) <= 0
    lo, hi = _clip_interval(lo, hi, -cross2(dl, w0), -cross2(dl, ab))
    # left of the right edge: cross(dr, w) >= 0
    lo, hi = _clip_interval(lo, hi, cross2(dr, w0), cross2(dr, ab))
    if include_ray:
        # in front of the apex: dot(d, w) >= 0 (only binding for half_angle = 0: for
        # 0 < half_angle < pi/2 the two edge half-planes already cut out exactly the wedge)
        lo, hi = _clip_interval(lo, hi, dot2(d, w0), dot2(d, ab))
    tp = -dot2(w0, ab) / jnp.maximum(dot2(ab, ab), _EPS)
    t = jnp.clip(tp, lo, hi)
    dist = _norm(w0 + t[..., None] * ab)
    dist = jnp.where(lo <= hi, dist, INF)
    if not include_ray:
        return dist
    return jnp.minimum(dist, ray_segment_distance(p, d, a, b))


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
    inter = box_segment_intersects(hx, hy, a, b)
    ab = b - a
    inv = 1.0 / jnp.maximum(dot2(ab, ab), _EPS)
    ax, ay = a[..., 0], a[..., 1]
    abx, aby = ab[..., 0], ab[..., 1]
    d2 = jnp.inf
    for sx, sy in ((1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)):
        wx, wy = sx * hx - ax, sy * hy - ay
        t = jnp.clip((wx * abx + wy * aby) * inv, 0.0, 1.0)
        dx, dy = wx - t * abx, wy - t * aby
        d2 = jnp.minimum(d2, dx * dx + dy * dy)
    for q in (a, b):
        qx = jnp.maximum(jnp.abs(q[..., 0]) - hx, 0.0)
        qy = jnp.maximum(jnp.abs(q[..., 1]) - hy, 0.0)
        d2 = jnp.minimum(d2, qx * qx + qy * qy)
    return jnp.where(inter, 0.0, jnp.sqrt(d2))


def footprint_clearance(pose, half_length, half_width, radius, a, b, offset=0.0):
    """Clearance from the robot footprint to each segment (``<= 0``: contact).

    The footprint is a rounded box: the box ``|x| <= half_length, |y| <= half_width`` in the
    robot frame, grown by ``radius`` (``radius = 0``: a square/rectangle; half sizes 0: a
    circle). ``offset`` shifts the box along the robot's x axis (used for swept shapes).
    """
    aa = to_frame(pose, a) - jnp.stack([offset, 0.0 * offset])
    bb = to_frame(pose, b) - jnp.stack([offset, 0.0 * offset])
    return box_segment_distance(half_length, half_width, aa, bb) - radius
