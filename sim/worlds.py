"""Worlds: fixed-size wall-segment arrays, the built-in maps, a seeded generator and JSON loading.

A world is ``walls f32[S, 2, 2]`` (segment ``i`` runs from ``walls[i, 0]`` to ``walls[i, 1]``),
``valid bool[S]`` (padding rows are ``False``) and a start pose ``start f32[3] = (x, y, theta)``.
Worlds with the same ``S`` stack to ``[M, S, 2, 2]`` (:func:`stack_worlds`), so every seed of a
``vmap`` can drive in its own map.

The geometry of the maps is ours (the paper's Fig. 5 is not in our copy) **[decision]**: both
built-in worlds are 10 x 10 m rooms whose obstacles are at least ``MIN_GAP = 1.5`` m from each
other and from the walls, enough for the 0.75 m footprint plus the 20 cm trigger margin on each
side and for turning on the spot (circumscribed diameter 1.06 m + 2 x 0.2 m).
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from dcsjax.validation import ConfigError, check_int, check_keys

# [decision] minimum free gap between obstacles (and to the walls) in built-in/random worlds
MIN_GAP = 1.5
# [decision] default minimum distance from the start position to any wall: sonar mount radius
# (0.48 m) + trigger distance (0.2 m) + margin, so the start is free at every heading
MIN_START_CLEARANCE = 0.75
DEFAULT_MAX_SEGMENTS = 64
# [decision] largest allowed |coordinate| (m): float32 keeps ~1 mm resolution up to here
MAX_COORD = 1e4


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class World:
    """A padded wall map (a pytree; leading axes allowed for stacks of worlds)."""

    walls: jax.Array  # f32[..., S, 2, 2]
    valid: jax.Array  # bool[..., S]
    start: jax.Array  # f32[..., 3]

    @property
    def max_segments(self) -> int:
        return self.walls.shape[-3]

    def replace(self, **kw) -> World:
        return dataclasses.replace(self, **kw)

    def select(self, index) -> World:
        """The world(s) of a stack (:func:`stack_worlds`) at ``index`` along its leading axis:
        one index, or one per row (traced values allowed: a gather)."""
        return jax.tree.map(lambda x: x[index], self)


# --------------------------------------------------------------------------- shapes (NumPy)


def box(cx, cy, w, h, angle=0.0) -> np.ndarray:
    """Closed outline (vertices ``f64[4, 2]``) of a ``w x h`` box centred at ``(cx, cy)``."""
    c, s = math.cos(angle), math.sin(angle)
    pts = np.array([[-w / 2, -h / 2], [w / 2, -h / 2], [w / 2, h / 2], [-w / 2, h / 2]])
    return pts @ np.array([[c, s], [-s, c]]) + np.array([cx, cy])


def regular_polygon(cx, cy, r, n=8, angle=0.0) -> np.ndarray:
    a = angle + 2 * np.pi * np.arange(n) / n
    return np.stack([cx + r * np.cos(a), cy + r * np.sin(a)], axis=1)


def l_shape(cx, cy, size, thick, angle=0.0) -> np.ndarray:
    """An L of outer side ``size`` and arm thickness ``thick`` with its corner near (cx, cy)."""
    pts = np.array([[0, 0], [size, 0], [size, thick], [thick, thick], [thick, size], [0, size]])
    pts = pts - size / 2
    c, s = math.cos(angle), math.sin(angle)
    return pts @ np.array([[c, s], [-s, c]]) + np.array([cx, cy])


def outline_segments(poly) -> np.ndarray:
    """Segments ``f64[n, 2, 2]`` of a closed polygon outline."""
    poly = np.asarray(poly, np.float64)
    return np.stack([poly, np.roll(poly, -1, axis=0)], axis=1)


# --------------------------------------------------------------------------- NumPy geometry


def np_point_segment_distance(p, a, b):
    ab = b - a
    t = np.clip(np.sum((p - a) * ab, -1) / np.maximum(np.sum(ab * ab, -1), 1e-12), 0, 1)
    return np.linalg.norm(p - a - t[..., None] * ab, axis=-1)


def np_segment_segment_distance(a, b, c, d):
    """Minimum distance between segments ``[a, b]`` and ``[c, d]`` (broadcasting)."""

    def cr(u, v):
        return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]

    r, s = b - a, d - c
    den = cr(r, s)
    safe = np.where(np.abs(den) > 1e-12, den, 1.0)
    t = cr(c - a, s) / safe
    u = cr(c - a, r) / safe
    inter = (np.abs(den) > 1e-12) & (t >= 0) & (t <= 1) & (u >= 0) & (u <= 1)
    dmin = np.minimum(
        np.minimum(np_point_segment_distance(a, c, d), np_point_segment_distance(b, c, d)),
        np.minimum(np_point_segment_distance(c, a, b), np_point_segment_distance(d, a, b)),
    )
    return np.where(inter, 0.0, dmin)


def _np_ray_hits(p, angles, segs):
    """Distance along rays from p at ``angles`` to the nearest segment (inf: escapes)."""
    u = np.stack([np.cos(angles), np.sin(angles)], -1)[:, None, :]
    a, b = segs[None, :, 0], segs[None, :, 1]
    ab = b - a
    ap = a - p
    den = u[..., 0] * ab[..., 1] - u[..., 1] * ab[..., 0]
    safe = np.where(np.abs(den) > 1e-12, den, 1.0)
    s = (ap[..., 0] * ab[..., 1] - ap[..., 1] * ab[..., 0]) / safe
    t = (ap[..., 0] * u[..., 1] - ap[..., 1] * u[..., 0]) / safe
    hit = (np.abs(den) > 1e-12) & (s >= 0) & (t >= 0) & (t <= 1)
    return np.min(np.where(hit, s, np.inf), axis=1)


# --------------------------------------------------------------------------- building


def make_world(
    segments,
    start,
    *,
    max_segments: int = DEFAULT_MAX_SEGMENTS,
    min_start_clearance: float = MIN_START_CLEARANCE,
    name: str = "world",
) -> World:
    """Validate wall segments ``[n, 2, 2]`` and a start pose and pad them into a :class:`World`.

    Raises :class:`ConfigError` for a wrong shape, non-finite coordinates or coordinates
    beyond ``MAX_COORD``, zero-length
    segments, more than ``max_segments`` segments, a start whose distance to the nearest wall
    is below ``min_start_clearance`` (not collision-free), or a map that is not closed around
    the start (one of 360 rays from the start escapes).
    """
    try:
        seg = np.asarray(segments, np.float64)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: walls must be numbers [[x0, y0, x1, y1], ...]") from None
    if seg.size == 0:
        raise ConfigError(f"{name}: the world has no wall segments")
    if seg.ndim == 2 and seg.shape[1] == 4:
        seg = seg.reshape(-1, 2, 2)
    if seg.ndim != 3 or seg.shape[1:] != (2, 2):
        raise ConfigError(f"{name}: walls have shape {seg.shape}: expected (n, 2, 2) or (n, 4)")
    if not np.all(np.isfinite(seg)):
        bad = int(np.argwhere(~np.isfinite(seg).all(axis=(1, 2)))[0, 0])
        raise ConfigError(
            f"{name}: wall segment {bad} has non-finite coordinates {seg[bad].tolist()}"
        )
    if np.any(np.abs(seg) > MAX_COORD):
        bad = int(np.argwhere((np.abs(seg) > MAX_COORD).any(axis=(1, 2)))[0, 0])
        raise ConfigError(
            f"{name}: wall segment {bad} has coordinates {seg[bad].tolist()} beyond "
            f"+-{MAX_COORD:g} m (float32 would lose the footprint's precision)"
        )
    n = seg.shape[0]
    if n > max_segments:
        raise ConfigError(
            f"{name}: {n} wall segments is too many: max_segments = {max_segments} "
            "(raise SimConfig.max_segments)"
        )
    length = np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1)
    if np.any(length <= 1e-6):
        bad = int(np.argmax(length <= 1e-6))
        raise ConfigError(f"{name}: wall segment {bad} has zero length")
    try:
        st = np.asarray(start, np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: start must be [x, y, theta]") from None
    if st.shape != (3,) or not np.all(np.isfinite(st)) or np.any(np.abs(st) > MAX_COORD):
        raise ConfigError(
            f"{name}: start = {start!r} must be three finite numbers [x, y, theta] "
            f"within +-{MAX_COORD:g}"
        )
    clear = float(np.min(np_point_segment_distance(st[:2], seg[:, 0], seg[:, 1])))
    if clear < min_start_clearance:
        raise ConfigError(
            f"{name}: start pose {st.tolist()} is not collision-free: nearest wall at "
            f"{clear:.3f} m, need >= {min_start_clearance} m (footprint + sonar trigger margin)"
        )
    angles = np.linspace(0, 2 * np.pi, 360, endpoint=False)
    hits = _np_ray_hits(st[:2], angles, seg)
    if np.any(~np.isfinite(hits)):
        a = float(np.degrees(angles[np.argmax(~np.isfinite(hits))]))
        raise ConfigError(
            f"{name}: the world is not closed: a ray from the start at {a:.0f} deg meets no wall"
        )
    return _padded(seg, st, max_segments)


def _padded(seg: np.ndarray, start, size: int) -> World:
    """Segments ``[n, 2, 2]`` in the first ``n`` of ``size`` slots, the rest masked."""
    walls = np.zeros((size, 2, 2), np.float32)
    walls[: len(seg)] = seg
    valid = np.arange(size) < len(seg)
    return World(jnp.asarray(walls), jnp.asarray(valid), jnp.asarray(start, jnp.float32))


def segments_of(world: World) -> np.ndarray:
    """The valid segments of a single (unstacked) world as a NumPy array ``[n, 2, 2]``."""
    return np.asarray(world.walls)[np.asarray(world.valid)]


def free_poses(
    world: World,
    n: int,
    seed: int = 0,
    min_clearance: float = MIN_START_CLEARANCE,
    cell: float = 0.1,
) -> np.ndarray:
    """``n`` start poses ``[n, 3]`` spread over the free space a robot can reach from the
    world's start; pose 0 is the start itself.

    [decision] A pose is a cell centre of a ``cell``-metre grid whose distance to every wall is
    at least ``min_clearance`` (the world start's own condition: free at every heading) and
    which is connected to the start through cells at least ``0.5 * min_clearance`` from every
    wall (so a pose behind a closed obstacle outline or outside the room is never chosen); the
    others are drawn without replacement from those cells (seeded), with uniform headings.
    """
    from collections import deque

    check_int("free_poses: n", n, lo=1, hi=100_000)
    seg = segments_of(world)
    start = np.asarray(world.start, np.float64)
    lo = seg.reshape(-1, 2).min(0)
    hi = seg.reshape(-1, 2).max(0)
    xs = np.arange(lo[0] + cell / 2, hi[0], cell)
    ys = np.arange(lo[1] + cell / 2, hi[1], cell)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    pts = np.stack([gx.ravel(), gy.ravel()], -1)
    clear = np.min(np_point_segment_distance(pts[:, None], seg[None, :, 0], seg[None, :, 1]), 1)
    clear = clear.reshape(gx.shape)
    passable = clear >= 0.5 * min_clearance
    i0 = (
        int(np.clip(np.rint((start[0] - xs[0]) / cell), 0, xs.size - 1)),
        int(np.clip(np.rint((start[1] - ys[0]) / cell), 0, ys.size - 1)),
    )
    seen = np.zeros_like(passable)
    seen[i0] = passable[i0]
    todo = deque([i0] if passable[i0] else [])
    while todo:
        i, j = todo.popleft()
        for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            a, b = i + di, j + dj
            if 0 <= a < xs.size and 0 <= b < ys.size and passable[a, b] and not seen[a, b]:
                seen[a, b] = True
                todo.append((a, b))
    ok = np.flatnonzero((seen & (clear >= min_clearance)).ravel())
    if ok.size < n - 1:
        raise ConfigError(
            f"free_poses: the world has {ok.size} free cells of {cell} m reachable from the "
            f"start with {min_clearance} m clearance, fewer than the {n - 1} poses asked for"
        )
    rng = np.random.default_rng(seed)
    pick = rng.choice(ok, size=n - 1, replace=False)
    heading = rng.uniform(-np.pi, np.pi, size=n - 1)
    poses = np.concatenate([start[None], np.c_[pts[pick], heading]], 0)
    return poses.astype(np.float32)


def fit_world(world: World, multiple: int = 8, max_segments: int | None = None) -> World:
    """The same single world in the fewest segment slots that hold its valid segments, rounded
    up to a ``multiple`` (and at most ``max_segments``, default the world's own size).

    Every per-step cost of the simulator (8 sonar wedges and 4 footprint tests per sub-step)
    is paid for each slot, padding included, while padding rows only ever enter minimum and
    any-reductions as ``+inf``/``False``: a fitted world gives bit-identical results, faster
    (the training world's 22 segments in 24 slots instead of 64). ``multiple = 8`` keeps the
    segment axis a whole number of 8-float vectors **[decision]**."""
    if world.walls.ndim != 3:
        raise ConfigError("fit_world: give one world, not a stack (fit each, then stack_worlds)")
    check_int("fit_world multiple", multiple, lo=1, hi=4096)
    cap = world.max_segments if max_segments is None else max_segments
    seg = segments_of(world)
    n = max(1, seg.shape[0])
    return _padded(seg, world.start, min(max(cap, n), -(-n // multiple) * multiple))


def stack_worlds(worlds) -> World:
    """Stack worlds with the same ``max_segments`` into one ``World`` with a leading axis M."""
    worlds = list(worlds)
    sizes = {w.max_segments for w in worlds}
    if len(sizes) != 1:
        raise ConfigError(f"stack_worlds: worlds have different max_segments {sorted(sizes)}")
    return jax.tree.map(lambda *xs: jnp.stack(xs), *worlds)


def room(width=10.0, height=10.0) -> list[np.ndarray]:
    return [outline_segments(box(width / 2, height / 2, width, height))]


def _build(parts, start, max_segments, name) -> World:
    return make_world(np.concatenate(parts), start, max_segments=max_segments, name=name)


def training_world(max_segments: int = DEFAULT_MAX_SEGMENTS) -> World:
    """The built-in training environment: a 10 x 10 m room with a box, a post, an L and a cube.

    [decision] our layout (the paper's Fig. 5 is unavailable); all gaps >= MIN_GAP.
    """
    obstacles = [
        box(2.8, 3.0, 1.6, 1.0),  # long box
        box(7.0, 2.5, 0.3, 0.3),  # thin post
        np.array([[5.5, 5.5], [8.0, 5.5], [8.0, 6.2], [6.2, 6.2], [6.2, 8.0], [5.5, 8.0]]),
        box(2.5, 7.5, 1.0, 1.0),  # cube
    ]
    parts = room() + [outline_segments(p) for p in obstacles]
    return _build(parts, (5.0, 4.0, 0.0), max_segments, "training world")


def test_world(max_segments: int = DEFAULT_MAX_SEGMENTS) -> World:
    """The built-in test environment: two 10 m rooms joined by a 2.4 m door, other obstacles.

    Different from the training world in layout and shapes (a partition wall, an octagonal
    pillar, a triangle, a rotated box and an L). [decision] our layout; all gaps >= MIN_GAP.
    """
    obstacles = [
        box(5.0, 1.9, 0.2, 3.8),  # partition, lower part
        box(5.0, 8.1, 0.2, 3.8),  # partition, upper part (door y in [3.8, 6.2])
        regular_polygon(2.5, 2.5, 0.3, 8),  # octagonal pillar
        np.array([[1.6, 6.8], [3.2, 6.9], [2.2, 8.4]]),  # triangle
        box(7.5, 7.2, 1.2, 0.8, math.radians(30)),  # rotated box
        np.array([[6.8, 1.6], [8.4, 1.6], [8.4, 3.6], [7.7, 3.6], [7.7, 2.3], [6.8, 2.3]]),
    ]
    parts = room() + [outline_segments(p) for p in obstacles]
    return _build(parts, (7.5, 5.0, math.pi), max_segments, "test world")


def builtin_obstacles(which: str) -> list[np.ndarray]:
    """Obstacle outlines of a built-in world (for gap checks in tests and plots)."""
    w = training_world() if which == "training" else test_world()
    seg = segments_of(w)[4:]
    # outlines are stored consecutively; split where a segment does not start at the last end
    groups, cur = [], [seg[0]]
    for s in seg[1:]:
        if np.allclose(s[0], cur[-1][1]):
            cur.append(s)
        else:
            groups.append(np.array(cur))
            cur = [s]
    groups.append(np.array(cur))
    return groups


def random_world(
    seed: int,
    *,
    n_obstacles: int = 5,
    width: float = 10.0,
    height: float = 10.0,
    min_gap: float = MIN_GAP,
    max_segments: int = DEFAULT_MAX_SEGMENTS,
    max_tries: int = 2000,
) -> World:
    """A seeded random room: ``n_obstacles`` boxes, posts, L-shapes and triangles.

    Obstacles are placed by rejection sampling (NumPy, outside ``jit``) so that every pair and
    every obstacle and the outer walls are at least ``min_gap`` apart; the start is a random
    point at least ``MIN_START_CLEARANCE`` from every wall. Same seed, same world.
    """
    rng = np.random.default_rng(seed)
    outer = room(width, height)[0]
    placed: list[np.ndarray] = []
    tries = 0
    while len(placed) < n_obstacles:
        tries += 1
        if tries > max_tries:
            raise ConfigError(
                f"random_world(seed={seed}): could not place {n_obstacles} obstacles with "
                f"gaps >= {min_gap} m in {width} x {height} m; use fewer obstacles"
            )
        kind = rng.integers(4)
        cx, cy = rng.uniform(0, width), rng.uniform(0, height)
        ang = rng.uniform(0, np.pi)
        if kind == 0:
            poly = box(cx, cy, rng.uniform(0.5, 1.8), rng.uniform(0.4, 1.2), ang)
        elif kind == 1:
            poly = regular_polygon(cx, cy, rng.uniform(0.1, 0.25), int(rng.choice([4, 6, 8])), ang)
        elif kind == 2:
            poly = l_shape(cx, cy, rng.uniform(1.2, 2.2), rng.uniform(0.3, 0.6), ang)
        else:
            poly = regular_polygon(cx, cy, rng.uniform(0.4, 0.8), 3, ang)
        if (
            np.any(poly < min_gap)
            or np.any(poly[:, 0] > width - min_gap)
            or np.any(poly[:, 1] > height - min_gap)
        ):
            continue
        segs = outline_segments(poly)
        ok = True
        for other in placed:
            o = outline_segments(other)
            d = np_segment_segment_distance(
                segs[:, None, 0], segs[:, None, 1], o[None, :, 0], o[None, :, 1]
            )
            if np.min(d) < min_gap:
                ok = False
                break
        if ok:
            placed.append(poly)
    segs = np.concatenate([outer] + [outline_segments(p) for p in placed])
    for _ in range(max_tries):
        p = rng.uniform([0, 0], [width, height])
        if np.min(np_point_segment_distance(p, segs[:, 0], segs[:, 1])) >= MIN_START_CLEARANCE:
            inside = any(point_in_polygon(p, poly) for poly in placed)
            if not inside:
                start = (p[0], p[1], rng.uniform(-np.pi, np.pi))
                return make_world(
                    segs, start, max_segments=max_segments, name=f"random_world(seed={seed})"
                )
    raise ConfigError(f"random_world(seed={seed}): found no free start pose")


def point_in_polygon(p, poly) -> bool:
    """Even-odd point-in-polygon test."""
    x, y = p
    inside = False
    n = len(poly)
    for i in range(n):
        (x0, y0), (x1, y1) = poly[i], poly[(i + 1) % n]
        if (y0 > y) != (y1 > y) and x < x0 + (y - y0) * (x1 - x0) / (y1 - y0):
            inside = not inside
    return inside


# --------------------------------------------------------------------------- JSON

WORLD_KEYS = ("name", "description", "walls", "polygons", "start")


def world_from_dict(
    spec: Any,
    *,
    max_segments: int = DEFAULT_MAX_SEGMENTS,
    min_start_clearance: float = MIN_START_CLEARANCE,
) -> World:
    """Build a world from the JSON structure documented in ``docs/simulator.md``::

    {"name": "...", "description": "...",
     "walls": [[x0, y0, x1, y1], ...],          # open wall segments (m)
     "polygons": [[[x, y], [x, y], ...], ...],  # closed outlines (rooms, obstacles)
     "start": [x, y, theta]}                    # m, m, rad
    """
    if not isinstance(spec, dict):
        raise ConfigError(f"world: expected a JSON object, got {type(spec).__name__}")
    check_keys("world", spec.keys(), WORLD_KEYS)
    name = str(spec.get("name", "world"))
    if "start" not in spec:
        raise ConfigError(f"{name}: missing key 'start' ([x, y, theta])")
    parts = []
    walls = spec.get("walls", [])
    polygons = spec.get("polygons", [])
    for key, value in (("walls", walls), ("polygons", polygons)):
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{name}: {key!r} must be a list, got {type(value).__name__}")
    try:
        w = np.asarray(walls, np.float64) if len(walls) else np.zeros((0, 4))
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: 'walls' must be a list of [x0, y0, x1, y1]") from None
    # exactly [[x0, y0, x1, y1], ...] (or [[[x0, y0], [x1, y1]], ...]): a list of points
    # [[x, y], ...] must not be silently paired into segments
    if not ((w.ndim == 2 and w.shape[1] == 4) or (w.ndim == 3 and w.shape[1:] == (2, 2))):
        raise ConfigError(
            f"{name}: 'walls' has shape {w.shape}: expected a list of [x0, y0, x1, y1] "
            "(closed outlines go under 'polygons')"
        )
    parts.append(w.reshape(-1, 2, 2))
    if np.ndim(spec["start"]) != 1:
        raise ConfigError(f"{name}: start = {spec['start']!r} must be a list [x, y, theta]")
    for i, poly in enumerate(polygons):
        try:
            pts = np.asarray(poly, np.float64)
        except (TypeError, ValueError):
            raise ConfigError(f"{name}: polygon {i} must be a list of [x, y] points") from None
        if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 3:
            raise ConfigError(f"{name}: polygon {i} must have at least 3 [x, y] points")
        parts.append(outline_segments(pts))
    return make_world(
        np.concatenate(parts),
        spec["start"],
        max_segments=max_segments,
        min_start_clearance=min_start_clearance,
        name=name,
    )


def load_world(path, **kw) -> World:
    """Load and validate a world from a JSON file (see :func:`world_from_dict`)."""
    try:
        # allow NaN/Infinity literals so that they reach validation with a clear message
        spec = json.loads(Path(path).read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ConfigError(f"{path}: not valid JSON: {e}") from None
    except OSError as e:  # missing, a directory, unreadable
        raise ConfigError(f"{path}: cannot read the world file: {e.strerror or e}") from None
    return world_from_dict(spec, **kw)


def world_to_dict(world: World, name: str = "world") -> dict:
    """The JSON structure of a single world (segments as ``walls``)."""
    seg = segments_of(world)
    return {
        "name": name,
        "walls": seg.reshape(-1, 4).round(6).tolist(),
        "start": np.asarray(world.start, np.float64).round(6).tolist(),
    }
