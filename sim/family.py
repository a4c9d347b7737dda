"""A family of rooms: a seeded generator whose difficulty knob is the least gap, and the
named, versioned held-out set drawn from it (docs/simulator.md, "World family").

A :class:`Family` gives ranges (room width and height, number of obstacles), the obstacle
shapes to draw from and the least gap ``min_gap`` (m) that every pair of obstacles, and every
obstacle and the outer walls, keep. :func:`sample_room` turns a family and a seed into a room
(the JSON structure of :func:`sim.world_from_dict`: its closed ``polygons`` and ``start``),
and :func:`sample_world` into a padded :class:`~sim.worlds.World`. Sampling is NumPy
rejection sampling outside ``jit``; the same family and seed give the same room.

Shapes (``SHAPES``):

* ``box``: a rotated box, 0.5-1.8 x 0.4-1.2 m;
* ``post``: a thin square, hexagonal or octagonal post, radius 0.1-0.25 m;
* ``l``: an L, outer side 1.2-2.2 m, arms 0.3-0.6 m thick;
* ``triangle``: a triangle, radius 0.4-0.8 m;
* ``doorway``: a 0.2 m partition across the room (parallel to a side) with one door whose
  width is at least the least gap (up to ``min_gap + 1`` m); its two pieces touch the outer
  walls (the only obstacles that may), so the door is the gap between them;
* ``corridor``: two parallel 0.2 m walls 2.5-5 m long, ``min_gap`` to ``min_gap + 0.6`` m
  apart, at any angle.

[decision] The gap is measured between outlines (segment to segment), as in
:func:`sim.random_world`; the Labmate's 0.75 m square footprint needs 1.06 m to turn on the
spot, so gaps below that leave places it can enter only straight.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import zlib
from pathlib import Path

import numpy as np

from dcsjax.validation import ConfigError, check_int, check_real

from .worlds import (
    DEFAULT_MAX_SEGMENTS,
    MIN_START_CLEARANCE,
    World,
    box,
    l_shape,
    np_point_segment_distance,
    np_segment_segment_distance,
    outline_segments,
    point_in_polygon,
    regular_polygon,
    world_from_dict,
)

SHAPES = ("box", "post", "l", "triangle", "doorway", "corridor")
# segments each shape adds at most (a post has up to 8 sides)
SHAPE_SEGMENTS = {"box": 4, "post": 8, "l": 6, "triangle": 3, "doorway": 8, "corridor": 8}
# [decision] documented ranges of a family's parameters
SIZE_RANGE = (3.0, 50.0)  # room width and height (m)
GAP_RANGE = (0.5, 5.0)  # the least gap (m)
MAX_OBSTACLES = 20
WALL = 0.2  # thickness of partitions and corridor walls (m)
# the smallest footprint any shape can have: a post of radius 0.1 m
_SMALLEST_RADIUS = 0.1


@dataclasses.dataclass(frozen=True)
class Family:
    """Ranges a room is drawn from (uniformly; ``obstacles`` inclusive). ``name`` seeds the
    family's own random streams: two families with different names never share a room, so
    the held-out set's name (:data:`HELDOUT`) is reserved for it."""

    width: tuple[float, float] = (6.0, 12.0)
    height: tuple[float, float] = (6.0, 12.0)
    obstacles: tuple[int, int] = (2, 6)
    shapes: tuple[str, ...] = SHAPES
    min_gap: float = 1.5
    name: str = "family"
    max_segments: int = DEFAULT_MAX_SEGMENTS

    def __post_init__(self):
        validate_family(self)

    def replace(self, **kw) -> Family:
        return dataclasses.replace(self, **kw)


def _pair(field: str, value, lo: float, hi: float, integer: bool = False) -> tuple:
    try:
        a, b = value
    except (TypeError, ValueError):
        raise ConfigError(f"Family.{field} = {value!r}: expected a range (low, high)") from None
    check = check_int if integer else check_real
    check(f"Family.{field}[0]", a, lo=lo, hi=hi)
    check(f"Family.{field}[1]", b, lo=lo, hi=hi)
    if b < a:
        raise ConfigError(f"Family.{field} = {tuple(value)}: the high end is below the low end")
    return a, b


def validate_family(f: Family) -> None:
    """Refuse a family no room can be drawn from, with one line that names the field:
    sizes outside ``SIZE_RANGE``, a gap outside ``GAP_RANGE`` or one the smallest room cannot
    hold beside an obstacle, more obstacles than fit, unknown shapes, too few wall slots."""
    w = _pair("width", f.width, *SIZE_RANGE)
    h = _pair("height", f.height, *SIZE_RANGE)
    n = _pair("obstacles", f.obstacles, 0, MAX_OBSTACLES, integer=True)
    check_real("Family.min_gap", f.min_gap, lo=GAP_RANGE[0], hi=GAP_RANGE[1])
    check_int("Family.max_segments", f.max_segments, lo=4, hi=100_000)
    if not isinstance(f.shapes, tuple) or not f.shapes:
        raise ConfigError(f"Family.shapes = {f.shapes!r}: give a non-empty tuple of {SHAPES}")
    for s in f.shapes:
        if s not in SHAPES:
            raise ConfigError(f"Family.shapes: unknown shape {s!r}; allowed: {', '.join(SHAPES)}")
    if not isinstance(f.name, str) or not f.name:
        raise ConfigError("Family.name must be a non-empty string")
    g, side = f.min_gap, min(w[0], h[0])
    if n[1] > 0 and 2 * g + 2 * _SMALLEST_RADIUS > side:
        raise ConfigError(
            f"Family.min_gap = {g} m: no room of side {side} m holds an obstacle with that gap "
            f"to both walls (need min_gap <= {(side - 2 * _SMALLEST_RADIUS) / 2:.2f} m)"
        )
    if 2 * MIN_START_CLEARANCE > side:
        raise ConfigError(
            f"Family.width/height: a {side} m room has no start {MIN_START_CLEARANCE} m from "
            "every wall"
        )
    # pairwise gaps >= g make discs of radius g/2 + r around the obstacles disjoint, all
    # inside the smallest room shrunk by g/2: a necessary condition for n obstacles to fit
    disc = math.pi * (g / 2 + _SMALLEST_RADIUS) ** 2
    fit = int((w[0] - g) * (h[0] - g) // disc)
    if n[1] > fit:
        raise ConfigError(
            f"Family.obstacles = {tuple(f.obstacles)}: at most {fit} obstacles fit in a "
            f"{w[0]} x {h[0]} m room with gaps of {g} m"
        )
    need = 4 + n[1] * max(SHAPE_SEGMENTS[s] for s in f.shapes)
    if need > f.max_segments:
        raise ConfigError(
            f"Family.max_segments = {f.max_segments}: {n[1]} obstacles of these shapes may "
            f"need {need} wall slots"
        )


# --------------------------------------------------------------------------- drawing shapes


def _shape(kind: str, rng, w: float, h: float, g: float):
    """Polygons of one obstacle of ``kind`` and whether they touch the outer walls."""
    cx, cy, ang = rng.uniform(0, w), rng.uniform(0, h), rng.uniform(0, np.pi)
    if kind == "box":
        return [box(cx, cy, rng.uniform(0.5, 1.8), rng.uniform(0.4, 1.2), ang)], False
    if kind == "post":
        r, k = rng.uniform(0.1, 0.25), int(rng.choice([4, 6, 8]))
        return [regular_polygon(cx, cy, r, k, ang)], False
    if kind == "l":
        return [l_shape(cx, cy, rng.uniform(1.2, 2.2), rng.uniform(0.3, 0.6), ang)], False
    if kind == "triangle":
        return [regular_polygon(cx, cy, rng.uniform(0.4, 0.8), 3, ang)], False
    if kind == "corridor":
        length, width = rng.uniform(2.5, 5.0), rng.uniform(g, g + 0.6)
        off = (width + WALL) / 2
        nx, ny = -math.sin(ang), math.cos(ang)
        return [
            box(cx + s * off * nx, cy + s * off * ny, length, WALL, ang) for s in (-1.0, 1.0)
        ], False
    # doorway: a partition across the room, parallel to one side
    vertical = bool(rng.integers(2))
    span, across = (h, w) if vertical else (w, h)
    door = rng.uniform(g, g + 1.0)
    if door + 2 * 0.3 > span:
        return None, True
    at = rng.uniform(0.3, span - 0.3 - door)  # the door runs from `at` to `at + door`
    pos = rng.uniform(g + WALL / 2, across - g - WALL / 2)
    pieces = [(0.0, at), (at + door, span)]
    polys = []
    for a, b in pieces:
        mid, length = (a + b) / 2, b - a
        polys.append(box(pos, mid, WALL, length) if vertical else box(mid, pos, length, WALL))
    return polys, True


def _gap_ok(polys, attached: bool, placed, w: float, h: float, g: float) -> bool:
    pts = np.concatenate(polys)
    eps = 1e-9
    if not attached:
        if (
            np.any(pts < g - eps)
            or np.any(pts[:, 0] > w - g + eps)
            or np.any(pts[:, 1] > h - g + eps)
        ):
            return False
    elif np.any(pts < -eps) or np.any(pts[:, 0] > w + eps) or np.any(pts[:, 1] > h + eps):
        return False
    segs = np.concatenate([outline_segments(p) for p in polys])
    for other in placed:
        o = np.concatenate([outline_segments(p) for p in other])
        d = np_segment_segment_distance(
            segs[:, None, 0], segs[:, None, 1], o[None, :, 0], o[None, :, 1]
        )
        if np.min(d) < g - eps:
            return False
    return True


def _stream(family: Family, seed: int, attempt: int):
    tag = zlib.crc32(family.name.encode())
    return np.random.default_rng([tag, int(seed), attempt])


def sample_room(family: Family, seed: int, *, attempts: int = 50, tries: int = 400) -> dict:
    """The room of ``family`` for ``seed``: a dict in the JSON structure of
    :func:`sim.world_from_dict` (``name``, ``description``, ``polygons``, ``start``) plus
    ``width``, ``height``, ``min_gap`` and ``shapes`` (one entry per obstacle).

    The width, height and number of obstacles are drawn first; each obstacle then draws its
    shape and gets up to ``tries`` draws of place, size and angle until its gaps hold (at most
    one doorway per room); when one cannot be placed,
    the whole room is drawn again from the next of ``attempts`` streams. Every room returned
    holds its gaps and has a start at least ``MIN_START_CLEARANCE`` from every wall, outside
    every obstacle. Raises :class:`ConfigError` (naming ``Family.obstacles``) when no attempt
    succeeds."""
    check_int("sample_room: seed", seed, lo=0, hi=2**63 - 1)
    g = family.min_gap
    for attempt in range(attempts):
        rng = _stream(family, seed, attempt)
        w = float(np.round(rng.uniform(*family.width), 2))
        h = float(np.round(rng.uniform(*family.height), 2))
        n = int(rng.integers(family.obstacles[0], family.obstacles[1] + 1))
        placed, kinds = [], []
        for _ in range(n):
            # [decision] the shape is drawn once per obstacle (then only its place, size and
            # angle are redrawn), so hard-to-place shapes keep their share; at most one
            # doorway per room
            shapes = [s for s in family.shapes if s != "doorway" or "doorway" not in kinds]
            if not shapes:
                break
            kind = shapes[int(rng.integers(len(shapes)))]
            for _ in range(tries):
                polys, attached = _shape(kind, rng, w, h, g)
                if polys is not None and _gap_ok(polys, attached, placed, w, h, g):
                    placed.append(polys)
                    kinds.append(kind)
                    break
            else:
                break
        if len(placed) < n:
            continue
        outer = box(w / 2, h / 2, w, h)
        polys = [outer] + [p for obstacle in placed for p in obstacle]
        segs = np.concatenate([outline_segments(p) for p in polys])
        start = _free_start(rng, segs, polys[1:], w, h, tries)
        if start is None:
            continue
        return {
            "name": f"{family.name}/{seed}",
            "description": f"sim.family.sample_room({family.name!r}, seed={seed})",
            "polygons": [np.round(p, 6).tolist() for p in polys],
            "start": [round(float(v), 6) for v in start],
            "width": w,
            "height": h,
            "min_gap": g,
            "shapes": kinds,
        }
    raise ConfigError(
        f"Family.obstacles = {tuple(family.obstacles)}: room seed {seed} of family "
        f"{family.name!r} could not be drawn with gaps >= {g} m in {attempts} attempts; "
        "use fewer obstacles, a smaller gap or larger rooms"
    )


def _free_start(rng, segs, obstacles, w, h, tries):
    for _ in range(tries):
        p = rng.uniform([0, 0], [w, h])
        if np.min(np_point_segment_distance(p, segs[:, 0], segs[:, 1])) < MIN_START_CLEARANCE:
            continue
        if any(point_in_polygon(p, poly) for poly in obstacles):
            continue
        return (p[0], p[1], rng.uniform(-np.pi, np.pi))
    return None


ROOM_KEYS = ("name", "description", "polygons", "start")


def room_world(room: dict, max_segments: int = DEFAULT_MAX_SEGMENTS) -> World:
    """The padded :class:`~sim.worlds.World` of a room from :func:`sample_room` (or of the
    held-out set's stored rooms)."""
    return world_from_dict({k: room[k] for k in ROOM_KEYS}, max_segments=max_segments)


def sample_world(family: Family, seed: int) -> World:
    """:func:`sample_room` as a padded world of ``family.max_segments`` slots."""
    return room_world(sample_room(family, seed), family.max_segments)


def least_gap(room: dict) -> float:
    """The least segment-to-segment distance between any two obstacles of a room, and between
    an obstacle that does not touch the outer walls and those walls (m): the gap the room
    holds. Pieces of a doorway partition count as one obstacle each; the door between them is
    a gap like any other."""
    polys = [np.asarray(p) for p in room["polygons"]]
    outer, obstacles = outline_segments(polys[0]), [outline_segments(p) for p in polys[1:]]
    best = math.inf
    for i, a in enumerate(obstacles):
        d_out = np_segment_segment_distance(
            a[:, None, 0], a[:, None, 1], outer[None, :, 0], outer[None, :, 1]
        ).min()
        if d_out > 1e-9:  # attached pieces (doorways) touch the outer walls
            best = min(best, float(d_out))
        for b in obstacles[i + 1 :]:
            d = np_segment_segment_distance(
                a[:, None, 0], a[:, None, 1], b[None, :, 0], b[None, :, 1]
            )
            best = min(best, float(d.min()))
    return best


# --------------------------------------------------------------------------- the wanderer


def wanderer_totals(
    worlds: World,
    poses,
    key,
    n_steps: int,
    *,
    sonar: str = "realistic",
    config=None,
):
    """Episode totals ``{distance, collisions, steps}`` (host arrays ``[M, K]``) of the
    hand-coded wanderer (:func:`sim.render.wander_policy`) in each of ``M`` stacked worlds
    (:func:`sim.stack_worlds`) from ``poses[M, K, 3]``, ``n_steps`` iterations each, through
    the experiment's transition (:meth:`sim.LabmateEnv.advance`: a trial that ends is followed
    by the orientation behaviour, which counts no distance and no time). One compiled program
    for all rooms (cached per configuration and length). Episode ``(m, k)`` draws from
    ``fold_in(fold_in(key, m), k)``."""
    import jax
    import jax.numpy as jnp

    from .params import SimConfig, make_params

    m, k = np.shape(poses)[:2]
    config = config or SimConfig(max_segments=worlds.max_segments)
    base = make_params(sonar=sonar, config=config)
    flat = jax.tree.map(lambda x: jnp.repeat(x, k, axis=0), worlds)  # [M * K, ...]
    starts = jnp.asarray(poses, jnp.float32).reshape(m * k, 3)
    params = base.replace(world=flat.replace(start=starts), heading_jitter=jnp.float32(0.0))
    keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.fold_in(key, i // k), i % k))(
        jnp.arange(m * k)
    )
    tot = jax.device_get(_wanderer_program(config, n_steps)(keys, params))
    return {name: np.asarray(v).reshape(m, k) for name, v in tot.items()}


@functools.lru_cache(maxsize=4)
def _wanderer_program(config, n_steps: int):
    import jax
    import jax.numpy as jnp

    from .labmate import LabmateEnv
    from .render import wander_policy

    env = LabmateEnv(config)

    @jax.jit
    def run(keys, params):
        # one world per episode, every other parameter shared
        axes = jax.tree.map(lambda _: None, params).replace(
            world=jax.tree.map(lambda _: 0, params.world)
        )
        b = keys.shape[0]
        k_reset, k_run = jax.vmap(jax.random.split, out_axes=1)(keys)
        states = jax.vmap(lambda kk, p: env.reset(kk, p)[1], in_axes=(0, axes))(k_reset, params)
        wander = jax.vmap(wander_policy, in_axes=(0, axes))

        def body(c, t):
            states, tot = c
            kt = jax.vmap(lambda kk: jax.random.split(jax.random.fold_in(kk, t)))(k_run)
            u = wander(states.readings, params)
            states, info = env.advance(kt[:, 0], kt[:, 1], states, u, params, params_axis=axes)
            drove = ~info["pending"]
            tot = {
                "distance": tot["distance"] + jnp.where(drove, info["distance"], 0.0),
                "collisions": tot["collisions"] + (info["collision"] & drove),
                "steps": tot["steps"] + drove,
            }
            return (states, tot), None

        z = jnp.zeros((b,), jnp.float32)
        tot0 = {"distance": z, "collisions": z, "steps": z}
        (_, tot), _ = jax.lax.scan(body, (states, tot0), jnp.arange(n_steps))
        return tot

    return run


def collisions_per_100m(totals: dict) -> np.ndarray:
    """Collisions per 100 m of each row's episodes pooled (the last axis summed)."""
    dist = np.asarray(totals["distance"]).sum(-1)
    return 100.0 * np.asarray(totals["collisions"]).sum(-1) / np.maximum(dist, 1e-9)


# --------------------------------------------------------------------------- training rooms

FAMILY_KEYS = ("name", "width", "height", "obstacles", "shapes", "min_gap")
# [decision] the shipped training family: the held-out set's ranges (8-12 m sides, 3-5
# obstacles, every shape) at its tightest gap, under a name of its own, so its rooms are new
# draws of the same kind as the held-out rooms and never one of them
TRAIN_FAMILIES = {
    "train-v1": dict(
        name="train-v1",
        width=(8.0, 12.0),
        height=(8.0, 12.0),
        obstacles=(3, 5),
        shapes=SHAPES,
        min_gap=1.1,
    ),
}


def family_from_dict(data, where: str = "family") -> Family:
    """A validated :class:`Family` from its JSON structure (``name``, ``width``, ``height``,
    ``obstacles``, ``shapes``, ``min_gap``; ranges as two-element lists). Errors name the
    field; unknown keys are refused."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: a family is a JSON object with keys {', '.join(FAMILY_KEYS)}")
    unknown = sorted(set(data) - set(FAMILY_KEYS))
    if unknown:
        raise ConfigError(
            f"{where}: unknown family key {unknown[0]!r}; allowed: {', '.join(FAMILY_KEYS)}"
        )
    kw = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
    try:
        return Family(**kw)
    except ConfigError as e:
        raise ConfigError(f"{where}: {e}") from None


def family_to_dict(family: Family) -> dict:
    """The JSON structure of :func:`family_from_dict`."""
    out = {k: getattr(family, k) for k in FAMILY_KEYS}
    return {k: list(v) if isinstance(v, tuple) else v for k, v in out.items()}


def load_family(spec: str) -> Family:
    """The family ``spec`` names: a shipped one (:data:`TRAIN_FAMILIES`) or a JSON file of
    :func:`family_from_dict`'s structure."""
    if spec in TRAIN_FAMILIES:
        return Family(**TRAIN_FAMILIES[spec])
    p = Path(spec)
    if not p.is_file():
        raise ConfigError(
            f"{spec}: no such family file (shipped families: {', '.join(TRAIN_FAMILIES)})"
        )
    try:
        data = json.loads(p.read_text())
    except (OSError, ValueError) as e:
        raise ConfigError(f"{spec}: not a family JSON file: {e}") from None
    return family_from_dict(data, where=spec)


@functools.lru_cache(maxsize=16)
def training_rooms(family: Family, count: int) -> tuple[dict, ...]:
    """Rooms ``0 … count − 1`` of ``family`` (:func:`sample_room`), refusing the held-out
    set's families; cached, since a run's configuration is resolved more than once."""
    return tuple(_draw_rooms(family, count, 0, "training"))


def _draw_rooms(family: Family, count: int, first: int, what: str) -> list[dict]:
    """Rooms ``first … first + count − 1`` of ``family``, refusing the held-out set's."""
    refuse_heldout(family, what)
    check_int(f"{what}_rooms: count", count, lo=1, hi=100_000)
    return [
        sample_room(family, seed, attempts=HELDOUT_ATTEMPTS) for seed in range(first, first + count)
    ]


def by_least_gap(rooms) -> tuple[dict, ...]:
    """``rooms`` from the widest least gap (:func:`least_gap`) to the narrowest, rooms of equal
    gap in their order: the order a curriculum opens them in (``run.curriculum``). [decision]
    The least gap is the family's own difficulty knob and needs no simulation; cached by the
    rooms' contents, since a run's configuration is resolved more than once."""
    rooms = tuple(rooms)
    gaps = _least_gaps(tuple(json.dumps(r, sort_keys=True) for r in rooms))
    order = sorted(range(len(rooms)), key=lambda i: -gaps[i])
    return tuple(rooms[i] for i in order)


@functools.lru_cache(maxsize=8)
def _least_gaps(texts: tuple[str, ...]) -> tuple[float, ...]:
    return tuple(least_gap(json.loads(t)) for t in texts)


# [decision] validation rooms of a training family: its seeds from this offset on, beyond any
# stack (run.train_rooms is at most 100,000), so tuning can score rooms no run trained in
# without touching the held-out set
VALIDATION_OFFSET = 1_000_000


def validation_rooms(family: Family, count: int) -> list[dict]:
    """``count`` rooms of ``family`` that no training stack holds (its seeds
    ``VALIDATION_OFFSET`` onwards), each with its ``seed``: where to tune a setting trained
    across the family. Refuses the held-out set's families."""
    rooms = _draw_rooms(family, count, VALIDATION_OFFSET, "validation")
    return [{"seed": VALIDATION_OFFSET + i, **r} for i, r in enumerate(rooms)]


def room_stack(rooms, max_segments: int = DEFAULT_MAX_SEGMENTS, multiple: int = 8) -> World:
    """The rooms (dicts of :func:`sample_room`, or :class:`~sim.worlds.World` values) as one
    stacked :class:`~sim.worlds.World` with a leading room axis, each padded to the slots of
    the largest (the fewest, a multiple of ``multiple``, that hold it: :func:`sim.fit_world`)."""
    from .worlds import fit_world, segments_of, stack_worlds

    worlds = [r if isinstance(r, World) else room_world(r, max_segments) for r in rooms]
    need = max(max(1, len(segments_of(w))) for w in worlds)
    slots = min(max_segments, -(-need // multiple) * multiple)
    return stack_worlds([fit_world(w, multiple=slots, max_segments=slots) for w in worlds])


# --------------------------------------------------------------------------- the held-out set

# [decision] the held-out benchmark, version 1: 100 rooms at each least gap, drawn from one
# family that differs only in the gap. Its family names ("heldout-v1/gap1.1", ...) seed its
# rooms; nothing else may use a name that starts with HELDOUT_VERSION (refuse_heldout), so
# no training or tuning room is ever one of them. A new version gets a new name and file.
HELDOUT_VERSION = "heldout-v1"
HELDOUT_GAPS = (1.1, 1.3, 1.5, 2.0)
HELDOUT_ROOMS = 100
HELDOUT_FAMILY = dict(width=(8.0, 12.0), height=(8.0, 12.0), obstacles=(3, 5), shapes=SHAPES)
HELDOUT_ATTEMPTS = 500  # whole-room draws per seed before a seed is refused
# each room's difficulty: the wanderer's collisions per 100 m over these episodes
DIFFICULTY = dict(episodes=8, steps=1500, pose_seed=0, key=0, sonar="realistic")
HELDOUT_FILE = Path(__file__).with_name("data") / f"{HELDOUT_VERSION}.json"


def heldout_family(gap: float) -> Family:
    """The family of the held-out set's rooms at least gap ``gap`` (one of HELDOUT_GAPS)."""
    if gap not in HELDOUT_GAPS:
        raise ConfigError(f"heldout: gap = {gap!r}: the set has gaps {HELDOUT_GAPS}")
    return Family(min_gap=gap, name=f"{HELDOUT_VERSION}/gap{gap:g}", **HELDOUT_FAMILY)


def refuse_heldout(family: Family, what: str = "training") -> None:
    """Raise :class:`ConfigError` when ``family`` would draw the held-out set's rooms."""
    if family.name.startswith(HELDOUT_VERSION):
        raise ConfigError(
            f"Family.name = {family.name!r} is the held-out set's: {what} must not use its rooms"
        )


def heldout_rooms(gap: float | None = None, path=None) -> list[dict]:
    """The stored rooms of the held-out set (all levels, or the level ``gap``), each a room of
    :func:`sample_room` with its ``seed`` and its difficulty ``wanderer_collisions_per_100m``
    (and ``wanderer_speed``, m/s) under :data:`DIFFICULTY`. Build worlds with
    :func:`room_world`."""
    data = json.loads(Path(path or HELDOUT_FILE).read_text())
    if data.get("version") != HELDOUT_VERSION:
        raise ConfigError(f"{path or HELDOUT_FILE}: not the {HELDOUT_VERSION} held-out set")
    rooms = [r for level in data["levels"] for r in level["rooms"]]
    if gap is not None:
        heldout_family(gap)  # names the allowed gaps
        rooms = [r for r in rooms if r["min_gap"] == gap]
    return rooms


def difficulty(rooms: list[dict], batch: int = 50, log=print) -> list[dict]:
    """The wanderer's speed and collisions per 100 m in each room under :data:`DIFFICULTY`,
    ``batch`` rooms per call of one compiled program (the last batch padded)."""
    import jax

    from .params import make_params
    from .worlds import free_poses, stack_worlds

    d = DIFFICULTY
    dt = round(float(make_params(sonar=d["sonar"]).dt), 6)  # the control period, 0.1 s
    out = []
    for i in range(0, len(rooms), batch):
        part = rooms[i : i + batch]
        worlds = [room_world(r) for r in part]
        worlds += [worlds[-1]] * (batch - len(part))
        poses = np.stack([free_poses(w, d["episodes"], seed=d["pose_seed"]) for w in worlds])
        key = jax.random.fold_in(jax.random.key(d["key"]), i // batch)
        tot = wanderer_totals(stack_worlds(worlds), poses, key, d["steps"], sonar=d["sonar"])
        c100 = collisions_per_100m(tot)
        speed = tot["distance"].sum(-1) / np.maximum(tot["steps"].sum(-1) * dt, 1e-9)
        for j in range(len(part)):
            out.append(
                {
                    "wanderer_collisions_per_100m": round(float(c100[j]), 3),
                    "wanderer_speed": round(float(speed[j]), 4),
                }
            )
        log(f"difficulty: {min(i + batch, len(rooms))}/{len(rooms)} rooms")
    return out


def write_heldout(path=None, rooms: int = HELDOUT_ROOMS, log=print) -> Path:
    """Draw the held-out set, measure each room's difficulty and write it as JSON."""
    import time

    t0 = time.perf_counter()
    levels = []
    for gap in HELDOUT_GAPS:
        fam = heldout_family(gap)
        drawn = []
        for seed in range(rooms):
            r = sample_room(fam, seed, attempts=HELDOUT_ATTEMPTS)
            drawn.append({"seed": seed, **r})
        log(f"gap {gap:g} m: {rooms} rooms drawn ({time.perf_counter() - t0:.0f} s)")
        for r, dif in zip(drawn, difficulty(drawn, log=log)):
            r.update(dif)
        levels.append({"min_gap": gap, "family": fam.name, "rooms": drawn})
    data = {
        "version": HELDOUT_VERSION,
        "description": "held-out rooms of sim.family (docs/simulator.md): never used for "
        "training or tuning",
        "family": {k: list(v) if isinstance(v, tuple) else v for k, v in HELDOUT_FAMILY.items()},
        "difficulty": DIFFICULTY,
        "generated_by": "python -m sim.family --write-heldout",
        "numpy": np.__version__,
        "seconds": round(time.perf_counter() - t0, 1),
        "levels": levels,
    }
    path = Path(path or HELDOUT_FILE)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, separators=(",", ":")) + "\n")
    log(f"wrote {path} ({path.stat().st_size / 1e3:.0f} kB, {data['seconds']:.0f} s)")
    return path


def main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser(
        prog="python -m sim.family", description="The world family's held-out set."
    )
    ap.add_argument("--write-heldout", action="store_true", help="draw and write the set")
    ap.add_argument("--out", default=None, help=f"default {HELDOUT_FILE}")
    ap.add_argument("--rooms", type=int, default=HELDOUT_ROOMS, help="rooms per level")
    a = ap.parse_args(argv)
    if not a.write_heldout:
        ap.print_help()
        return 0
    try:
        check_int("--rooms", a.rooms, lo=1, hi=100_000)
        write_heldout(a.out, a.rooms)
    except ConfigError as e:
        print(f"error: {e}")
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
