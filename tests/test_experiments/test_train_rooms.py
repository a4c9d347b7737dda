"""Training across rooms (``run.train_family``): a stack of one world is today's run bit for
bit, a run changes room only at the end of a segment and then starts at the new room's start
and senses its walls, the rooms follow the ``worlds`` stream, and bad settings are refused
before anything compiles."""

from __future__ import annotations

import dataclasses
import json

import jax
import numpy as np
import pytest

import sim
from dcsjax.validation import ConfigError
from experiments.avoidance import resolve, streams
from sim import family


def _chunks(setup, n_chunks: int, n_steps: int = 60):
    p = setup.program
    c = p.init(setup.run_keys, setup.params)
    for _ in range(n_chunks):
        c = p.chunk(c, setup.keys("train"), setup.params, "sim_train", n_steps, True, True)
    return c


def _with_stack(setup, worlds, room_trials: int = 1):
    st = dataclasses.replace(setup.static, train_rooms=len(worlds), room_trials=room_trials)
    return dataclasses.replace(
        setup, static=st, params={**setup.params, "rooms": family.room_stack(worlds)}
    )


def _equal(a, b) -> bool:
    return all(
        np.array_equal(np.asarray(x), np.asarray(y), equal_nan=True)
        for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True)
    )


def test_a_stack_of_the_training_world_alone_is_todays_run_bit_for_bit(tiny_setup):
    s = tiny_setup()
    base = _chunks(s, 3)
    one = _chunks(_with_stack(s, [s.worlds["train"]]), 3)
    assert _equal(base["buffer"], one["buffer"])  # every trial record
    assert _equal((base["agent"], base["sim"]), (one["agent"], one["sim"]))
    assert np.all(np.asarray(one["room"]) == 0)
    # and the records are not trivially equal: trials ended and were recorded
    assert np.isfinite(np.asarray(base["buffer"]["steps"])).sum() >= 2


def test_a_run_changes_room_only_at_a_segment_end_and_starts_there(tiny_setup):
    """Two rooms (the training and the test world, padded alike), 2 trials per segment, the
    ideal sonar (readings are the noise-free distances, clipped to the range): stepping one
    iteration at a time, a room changes only when a trial completes a segment, to the room
    the run's worlds stream draws for that segment; the robot is then at the new room's start
    and its readings are that room's distances, and everywhere the readings are those of the
    run's room."""
    s = tiny_setup("sim.sonar=ideal", trials=40)
    train, test = s.worlds["train"], s.worlds["test"]
    s2 = _with_stack(s, [train, test], room_trials=2)
    stack = s2.params["rooms"]
    prog = s2.program
    c = prog.init(s2.run_keys, s2.params)
    wkeys = streams.stream(s2.run_keys, "worlds")
    n = len(wkeys)
    # the room each segment draws, per run (segments 0 ... 40), as the stream table says:
    # uniform over the two rooms from fold_in(fold_in(worlds, j), 0)
    rand = jax.random
    draws = np.array(
        [
            [int(rand.randint(rand.fold_in(rand.fold_in(k, j), 0), (), 0, 2)) for k in wkeys]
            for j in range(41)
        ]
    )
    assert np.array_equal(np.asarray(c["room"]), draws[0])
    p_sim = s2.params["sim_train"]

    @jax.jit
    def readings_in(room, pose):  # the clipped noise-free readings in the run's room
        def one(r, q):
            p = p_sim.replace(world=stack.select(r))
            return jax.numpy.clip(sim.sonar_distances(q, p), p.x_min, p.x_max)

        return jax.vmap(one)(room, pose)

    log = []
    for _ in range(500):
        c = prog.chunk(c, s2.keys("train"), s2.params, "sim_train", 1, True, True)
        log.append(
            jax.device_get((c["room"], c["trial"], c["sim"].pose, c["sim"].readings, c["sim"].t))
        )
    room, trial, pose, readings, t = (np.stack(x) for x in zip(*log))
    prev_room = np.concatenate([draws[:1], room[:-1]])
    prev_trial = np.concatenate([np.zeros((1, n), int), trial[:-1]])
    counted = trial > prev_trial
    seg_end = counted & (trial % 2 == 0)
    # a segment that ends draws the next segment's room; the room changes nowhere else
    np.testing.assert_array_equal(room[seg_end], draws[trial // 2, np.arange(n)][seg_end])
    moved = room != prev_room
    assert not np.any(moved & ~seg_end)
    # a move starts the next trial at the new room's start
    start = np.asarray(stack.start)[room]
    np.testing.assert_array_equal(pose[moved][:, :2], start[moved][:, :2])
    assert np.all(t[moved] == 0)
    # everywhere, the readings are those of the run's own room
    got = np.asarray(readings_in(room.reshape(-1), pose.reshape(-1, 3))).reshape(readings.shape)
    np.testing.assert_allclose(readings, got, atol=1e-5)
    switches, stays = int(moved.sum()), int((seg_end & ~moved).sum())
    assert switches >= 2 and stays > 0


def test_a_family_run_draws_its_rooms_and_stays_valid(tiny_setup):
    s = tiny_setup("run.train_family=train-v1", "run.train_rooms=6")
    assert s.static.train_rooms == 6 and s.params["rooms"].walls.shape[0] == 6
    rooms = family.training_rooms(family.load_family("train-v1"), 6)
    want = family.room_stack(rooms)
    assert _equal(s.params["rooms"], want)
    c = _chunks(s, 2)
    assert set(np.asarray(c["room"]).tolist()) <= set(range(6))
    assert np.isfinite(np.asarray(c["buffer"]["steps"])).sum() >= 2


def test_bad_training_families_are_refused_before_compiling(tiny_config, tmp_path):
    held = tmp_path / "held.json"
    held.write_text(
        json.dumps({**family.family_to_dict(family.load_family("train-v1")), "name": "heldout-v1"})
    )
    with pytest.raises(ConfigError, match=r"run.train_family = .*held-out set"):
        tiny_config(f"run.train_family={held}")
    with pytest.raises(ConfigError, match=r"run.train_family = .*no such family file"):
        tiny_config(f"run.train_family={tmp_path / 'missing.json'}")
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"name": "mine", "width": [8, 12], "gap": 1.0}))
    with pytest.raises(ConfigError, match=r"unknown family key 'gap'"):
        tiny_config(f"run.train_family={bad}")
    wide = tmp_path / "wide.json"
    wide.write_text(json.dumps({"name": "mine", "width": [-1, 12]}))
    with pytest.raises(ConfigError, match=r"Family.width\[0\]"):
        tiny_config(f"run.train_family={wide}")
    with pytest.raises(ConfigError, match=r"run.train_rooms"):
        tiny_config("run.train_family=train-v1", "run.train_rooms=0")


def test_resolve_refuses_before_drawing_a_heldout_room():
    with pytest.raises(ConfigError, match="held-out"):
        family.training_rooms(family.heldout_family(1.1), 2)


def test_resolve_keeps_the_program_of_one_world_when_off(tiny_config):
    s = resolve(tiny_config())
    assert s.static.train_rooms == 0 and "rooms" not in s.params


def test_a_sweeps_grid_points_and_seeds_share_one_stack_of_rooms(tiny_config, tmp_path):
    """In a sweep the stack is a leaf no grid point changes: it is passed once, with no run axis
    (``Static.shared_params``), and equals the plain run's stack (nothing compiles here)."""
    from experiments import sweep as SW

    base = tiny_config("run.train_family=train-v1", "run.train_rooms=5", seeds=3)
    plan = SW.make_plan(base, SW.parse_grid(["beta_mu=1e-4,3e-4"]), n_devices=1)
    (job,) = SW.setups(plan, tmp_path)
    shared = set(job.static.shared_params)
    room_paths = {p for p in shared if p.startswith("['rooms']")}
    assert {"['rooms'].walls"} <= room_paths and "['agent'].beta_mu" not in shared
    want = family.room_stack(family.training_rooms(family.load_family("train-v1"), 5))
    assert _equal(job.params["rooms"], want)  # one stack, not one per run
    assert job.static.n_seeds == 6 and job.params["agent"].beta_mu.shape == (6,)


def test_a_curriculum_opens_the_stack_from_open_rooms_to_tight_ones(tiny_setup):
    """run.curriculum = least_gap: the stack holds the family's rooms from the widest least gap
    to the narrowest, and segment j draws uniformly from its first ceil(N * share) rooms,
    share = min(1, start + (1 - start) * j / curriculum_trials) (one trial per segment here):
    stepping one iteration at a time, every run is always in the room its worlds stream draws
    for its current trial from that share, computed here in NumPy; uniform draws over the
    whole stack would leave it in the first segments."""
    n, ramp, start = 8, 4, 0.25
    s = tiny_setup(
        "run.train_family=train-v1",
        f"run.train_rooms={n}",
        "run.curriculum=least_gap",
        f"run.curriculum_trials={ramp}",
        f"run.curriculum_start={start}",
        seeds=4,
        trials=30,
    )
    rooms = family.training_rooms(family.load_family("train-v1"), n)
    gaps = [family.least_gap(r) for r in rooms]
    order = sorted(range(n), key=lambda i: -gaps[i])
    assert order != list(range(n))  # the family's own order is not already sorted
    assert _equal(s.params["rooms"], family.room_stack([rooms[i] for i in order]))
    wkeys = streams.stream(s.run_keys, "worlds")
    rand = jax.random
    open_rooms = [
        int(np.clip(np.ceil(n * min(1.0, start + (1 - start) * j / ramp)), 1, n)) for j in range(31)
    ]
    assert open_rooms[0] == 2 and open_rooms[ramp] == n
    draws = np.array(
        [
            [int(rand.randint(rand.fold_in(rand.fold_in(k, j), 0), (), 0, m)) for k in wkeys]
            for j, m in enumerate(open_rooms)
        ]
    )
    uniform = np.array(
        [
            [int(rand.randint(rand.fold_in(rand.fold_in(k, j), 0), (), 0, n)) for k in wkeys]
            for j in range(ramp)
        ]
    )
    assert np.any(uniform >= np.array(open_rooms[:ramp])[:, None])  # the test can tell them apart
    prog = s.program
    c = prog.init(s.run_keys, s.params)
    room, trial = [np.asarray(c["room"])], [np.asarray(c["trial"])]
    for _ in range(500):
        c = prog.chunk(c, s.keys("train"), s.params, "sim_train", 1, True, True)
        got = jax.device_get((c["room"], c["trial"]))
        room.append(got[0])
        trial.append(np.minimum(got[1], 30))
    room, trial = np.stack(room), np.stack(trial)
    assert trial.max() >= ramp + 2, "too few trials to leave the ramp"
    np.testing.assert_array_equal(room, draws[trial, np.arange(room.shape[1])])


def test_a_sweep_varies_the_curriculum_without_a_program_per_value(tiny_config, tmp_path):
    """The ramp is traced: a grid over run.curriculum_trials is one program whose ramp leaves
    have a run axis; the switch and a curriculum without a family are refused, naming the key."""
    from experiments import sweep as SW

    on = ("run.train_family=train-v1", "run.train_rooms=4", "run.curriculum=least_gap")
    base = tiny_config(*on, seeds=2)
    plan = SW.make_plan(base, SW.parse_grid(["run.curriculum_trials=100,1000"]), n_devices=1)
    (job,) = SW.setups(plan, tmp_path)
    assert job.static.n_seeds == 4
    np.testing.assert_array_equal(job.params["curriculum"]["trials"], [100, 100, 1000, 1000])
    with pytest.raises(ConfigError, match="run.curriculum: this key fixes"):
        SW.parse_grid(["run.curriculum=off,least_gap"])
    with pytest.raises(ConfigError, match=r"run.curriculum = 'least_gap' .* set run.train_family"):
        tiny_config("run.curriculum=least_gap")
    with pytest.raises(ConfigError, match=r"run.curriculum_start"):
        tiny_config(*on, "run.curriculum_start=0")
    with pytest.raises(ConfigError, match=r"run.curriculum_trials"):
        tiny_config(*on, "run.curriculum_trials=0")
    off = tiny_config("run.train_family=train-v1", "run.train_rooms=4")
    assert "curriculum" not in resolve(off).params
