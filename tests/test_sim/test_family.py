"""The world family (sim.family): every room it draws is valid, the same seed gives the same
room, bad families are refused naming the field, and the stored held-out set is what its
seeds and its difficulty protocol give."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from matplotlib.path import Path as MplPath

import sim
from dcsjax.validation import ConfigError
from sim import family as F
from sim.worlds import MIN_START_CLEARANCE, np_point_segment_distance, outline_segments

# cheap families (small gaps place quickly); the held-out levels are checked on the stored set
FAMILIES = [
    F.Family(min_gap=1.1, obstacles=(2, 5), name="test-a"),
    F.Family(min_gap=1.5, width=(8.0, 12.0), height=(6.0, 9.0), name="test-b"),
    F.Family(min_gap=1.3, shapes=("doorway", "corridor", "post"), name="test-c"),
]


def _segments(room):
    return np.concatenate([outline_segments(np.asarray(p)) for p in room["polygons"]])


def _standing_cells_reachable(room, cell=0.1):
    """Flood fill over a grid: every cell where the robot can stand (clearance >= the start's
    MIN_START_CLEARANCE, outside every obstacle) is reachable from the start through cells
    with clearance >= 0.5 m (half a 1.0 m gap: the footprint's half-width 0.375 m plus a
    margin). Independent of the generator's own gap test."""
    seg = _segments(room)
    xs = np.arange(cell / 2, room["width"], cell)
    ys = np.arange(cell / 2, room["height"], cell)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    pts = np.stack([gx.ravel(), gy.ravel()], -1)
    clear = np.min(np_point_segment_distance(pts[:, None], seg[None, :, 0], seg[None, :, 1]), 1)
    inside = np.zeros(len(pts), bool)
    for poly in room["polygons"][1:]:
        inside |= MplPath(np.asarray(poly)).contains_points(pts)
    clear = np.where(inside, 0.0, clear).reshape(gx.shape)
    passable, stand = clear >= 0.5, clear >= MIN_START_CLEARANCE
    start = room["start"]
    i0 = (int(start[0] / cell), int(start[1] / cell))
    seen = np.zeros_like(passable)
    seen[i0] = True
    todo = [i0]
    while todo:
        i, j = todo.pop()
        for a, b in ((i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1)):
            if 0 <= a < xs.size and 0 <= b < ys.size and passable[a, b] and not seen[a, b]:
                seen[a, b] = True
                todo.append((a, b))
    return bool(np.all(seen[stand])), int(stand.sum())


@settings(max_examples=12, deadline=None)
@given(which=st.sampled_from(range(len(FAMILIES))), seed=st.integers(0, 2**31))
def test_every_drawn_room_holds_its_gaps_has_a_free_start_and_is_connected(which, seed):
    fam = FAMILIES[which]
    room = F.sample_room(fam, seed)
    assert room == F.sample_room(fam, seed)  # the same seed, the same room
    assert fam.width[0] <= room["width"] <= fam.width[1]
    assert fam.height[0] <= room["height"] <= fam.height[1]
    assert fam.obstacles[0] <= len(room["shapes"]) <= fam.obstacles[1]
    assert set(room["shapes"]) <= set(fam.shapes) and room["shapes"].count("doorway") <= 1
    assert F.least_gap(room) >= fam.min_gap - 1e-5  # coordinates are rounded to 1e-6 m
    seg = _segments(room)
    start = np.asarray(room["start"][:2])
    assert np_point_segment_distance(start, seg[:, 0], seg[:, 1]).min() >= MIN_START_CLEARANCE
    assert not any(MplPath(np.asarray(p)).contains_point(start) for p in room["polygons"][1:])
    ok, n_stand = _standing_cells_reachable(room)
    assert ok and n_stand > 0
    world = F.room_world(room)  # make_world's own checks: closed, free start, sizes
    assert int(np.asarray(world.valid).sum()) == len(seg) <= fam.max_segments


def test_least_gap_against_a_hand_built_room():
    """Two boxes 1.2 m apart in a 10 m room, the nearer 2.0 m from a wall: gap 1.2; a doorway
    piece touching the walls does not count against them, its door does."""
    room = {
        "polygons": [
            sim.worlds.box(5, 5, 10, 10),
            sim.worlds.box(3.0, 5.0, 2.0, 1.0),  # x in [2, 4]
            sim.worlds.box(5.7, 5.0, 1.0, 1.0),  # x in [5.2, 6.2]: 1.2 m from the first
        ]
    }
    assert F.least_gap(room) == pytest.approx(1.2)
    room["polygons"] += [sim.worlds.box(8.5, 1.0, 0.2, 2.0), sim.worlds.box(8.5, 6.5, 0.2, 7.0)]
    # the door between the pieces spans y in [2, 3]: 1.0 m
    assert F.least_gap(room) == pytest.approx(1.0)


def test_family_names_give_disjoint_rooms():
    a = F.Family(name="one")
    b = F.Family(name="two")
    assert F.sample_room(a, 3)["polygons"] != F.sample_room(b, 3)["polygons"]
    assert F.sample_room(a, 3)["polygons"] != F.sample_room(a, 4)["polygons"]


@pytest.mark.parametrize(
    "kw, field",
    [
        ({"width": (-1.0, 8.0)}, "Family.width[0]"),
        ({"height": (9.0, 8.0)}, "Family.height"),
        ({"min_gap": 0.1}, "Family.min_gap"),
        ({"width": (3.0, 4.0), "height": (3.0, 4.0), "min_gap": 1.5}, "Family.min_gap"),
        ({"obstacles": (2, 20)}, "Family.obstacles"),
        ({"obstacles": (3, 2)}, "Family.obstacles"),
        ({"shapes": ("box", "star")}, "Family.shapes"),
        ({"shapes": ()}, "Family.shapes"),
        ({"max_segments": 16}, "Family.max_segments"),
    ],
)
def test_bad_families_are_refused_naming_the_field(kw, field):
    with pytest.raises(ConfigError) as e:
        F.Family(**kw)
    msg = str(e.value)
    assert field in msg and "\n" not in msg


def test_a_family_that_fits_on_paper_but_not_in_practice_names_the_obstacles():
    # 10 L-shapes pass the disc-packing bound in 12 m rooms at 1.5 m, but cannot be placed
    fam = F.Family(width=(12.0, 12.0), height=(12.0, 12.0), obstacles=(10, 10), shapes=("l",))
    with pytest.raises(ConfigError, match=r"Family\.obstacles"):
        F.sample_room(fam, 0, attempts=2, tries=50)


# ---- the stored held-out set


@pytest.fixture(scope="module")
def heldout():
    return F.heldout_rooms()


def test_the_heldout_set_has_its_levels_and_each_room_holds_its_gap(heldout):
    for gap in F.HELDOUT_GAPS:
        rooms = [r for r in heldout if r["min_gap"] == gap]
        assert [r["seed"] for r in rooms] == list(range(F.HELDOUT_ROOMS))
        for r in rooms:
            assert F.least_gap(r) >= gap - 1e-5
            assert r["wanderer_collisions_per_100m"] >= 0.0 and r["wanderer_speed"] > 0.0
    assert F.heldout_rooms(1.5) == [r for r in heldout if r["min_gap"] == 1.5]
    with pytest.raises(ConfigError, match="gaps"):
        F.heldout_rooms(1.2)


def test_the_heldout_rooms_are_their_seeds_rooms(heldout):
    """The stored geometry is what the generator draws for the stored seeds (a changed
    generator, or a NumPy whose streams changed, shows here: the set is then a new version)."""
    for gap in F.HELDOUT_GAPS:
        fam = F.heldout_family(gap)
        for r in [r for r in heldout if r["min_gap"] == gap][:2]:
            drawn = F.sample_room(fam, r["seed"], attempts=F.HELDOUT_ATTEMPTS)
            assert drawn == {k: v for k, v in r.items() if k in drawn}


def test_the_heldout_difficulty_regenerates(heldout):
    room = heldout[0]
    (d,) = F.difficulty([room], batch=1, log=lambda *_: None)
    # the stored value was measured in a batch of 50 rooms with its own keys: same protocol,
    # other episodes keys unless the room is the batch's first (it is)
    assert d == {k: room[k] for k in d}


def test_heldout_names_are_reserved():
    with pytest.raises(ConfigError, match="held-out"):
        F.refuse_heldout(F.heldout_family(1.1))
    F.refuse_heldout(F.Family(name="train"))


def test_validation_rooms_are_the_familys_rooms_that_no_stack_holds():
    fam = F.load_family("train-v1")
    val = F.validation_rooms(fam, 2)
    assert [r["seed"] for r in val] == [F.VALIDATION_OFFSET, F.VALIDATION_OFFSET + 1]
    assert val[0]["polygons"] == F.sample_room(fam, F.VALIDATION_OFFSET)["polygons"]
    stack = F.training_rooms(fam, 3)
    assert all(v["polygons"] != t["polygons"] for v in val for t in stack)
    with pytest.raises(ConfigError, match="held-out"):
        F.validation_rooms(F.heldout_family(1.1), 2)
