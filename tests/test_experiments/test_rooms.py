"""Trained controllers in other rooms (experiments.avoidance.rooms): the behaviour measures do
not change the totals they ride along with, the wanderer drives the same episodes, and
"useful" is the criterion and the coverage rule computed from the stored episodes."""

import json

import jax
import numpy as np
import pytest

import sim
from dcsjax.validation import ConfigError
from experiments.avoidance import streams
from experiments.avoidance.evaluation import per_run_params, pooled
from experiments.avoidance.rooms import evaluate_rooms, rooms_summary

FAMILY = sim.family.Family(min_gap=1.3, obstacles=(2, 3), name="test-rooms")


@pytest.fixture(scope="module")
def run_dir(tiny_setup):
    """The tiny run's starting controllers (eq. 16's rule) with their configuration."""
    s = tiny_setup()
    return s.config, jax.device_get(s.program.init(s.run_keys, s.params))["agent"]


@pytest.fixture(scope="module")
def rooms():
    return [
        {**sim.family.sample_room(FAMILY, s), "min_gap": g, "wanderer_collisions_per_100m": 1.0}
        for s, g in ((0, 1.3), (1, 1.3), (2, 2.0))
    ]


@pytest.fixture(scope="module")
def ds(run_dir, rooms):
    return evaluate_rooms(run_dir, rooms, episodes=3, steps=50, log=None)


def test_behaviour_rides_along_without_changing_the_totals(tiny_setup):
    s = tiny_setup()
    carry = s.program.init(s.run_keys, s.params)
    agent_p = per_run_params(s.program, s.params["agent"], s.n_real)
    poses = sim.free_poses(s.worlds["test"], 3, seed=0)
    keys = streams.episode_keys(streams.stream(s.run_keys, "rooms"), 0, 3)
    args = (carry["agent"], agent_p, s.params["sim_test"], poses, keys, 40, "sim_test")
    for policy in ("mean", "wanderer"):
        plain = s.program.run_episodes(policy, *args)
        with_b = s.program.run_episodes(policy, *args, behaviour=True)
        for v in ("distance", "collisions", "steps"):
            np.testing.assert_array_equal(plain[v], with_b[v])
        assert set(with_b) - set(plain) == {"coverage", "gyration", "turning_s"}
        assert (with_b["coverage"] >= 1).all() and (with_b["gyration"] >= 0).all()


def test_the_dataset_is_seed_by_room_and_useful_is_its_rule(ds, rooms):
    assert dict(ds.sizes) == {"seed": 2, "room": 3, "episode": 3}
    assert ds.min_gap.values.tolist() == [1.3, 1.3, 2.0]
    tot = {v: ds[v].values for v in ("distance", "collisions", "steps")}
    speed, c100 = pooled(tot, 0.1)
    np.testing.assert_allclose(ds.speed.values, speed)
    crit = ds.attrs["coverage_ratio"]
    cfg = json.loads(ds.attrs["config"])["criterion"]
    want = (
        (speed >= cfg["speed"])
        & (c100 <= cfg["collisions_per_100m"])
        & (ds.coverage.values.mean(-1) >= crit * ds.wanderer_coverage.values.mean(-1))
    )
    np.testing.assert_array_equal(ds.useful.values, want)
    # every seed's wanderer drives its own episodes of the room (its own keys), and the
    # controllers are not the wanderer
    assert not np.array_equal(ds.distance.values, ds.wanderer_distance.values)


def test_the_summary_counts_per_gap(ds):
    rows = rooms_summary(ds)
    assert [r["min_gap"] for r in rows] == [1.3, 2.0] and [r["rooms"] for r in rows] == [2, 1]
    u = ds.useful.values
    assert rows[0]["pairs_useful"] == pytest.approx(u[:, :2].mean())
    assert rows[0]["seeds_useful_in_90pct_of_rooms"] == pytest.approx(
        (u[:, :2].mean(1) >= 0.9).mean()
    )


def test_bad_arguments_are_refused(run_dir, rooms):
    with pytest.raises(ConfigError, match="episodes"):
        evaluate_rooms(run_dir, rooms, episodes=0)
    with pytest.raises(ConfigError, match="no rooms"):
        evaluate_rooms(run_dir, [])


def test_room_plots_show_each_room_and_refuse_an_unknown_seed(run_dir, rooms, tmp_path):
    import matplotlib.image as mpimg

    from experiments.avoidance.rooms import write_room_plots

    out = write_room_plots(run_dir, rooms[:2], tmp_path / "rooms.png", steps=30)
    h, w = mpimg.imread(out).shape[:2]
    assert w > 1.5 * h  # two panels side by side
    with pytest.raises(ConfigError, match="seed"):
        write_room_plots(run_dir, rooms, tmp_path / "x.png", seed=5)
    assert not (tmp_path / "x.png").exists()


def test_rooms_padded_alike_give_the_episodes_of_the_default_padding(ds, run_dir, rooms):
    """The evaluation pads every room to the slots of the largest (fewer than the default 64):
    room 0's episodes equal those of the same room in 64 slots, bit for bit."""
    from experiments.avoidance.setup import resolve

    cfg, agents = run_dir
    assert ds.attrs["slots"] < 64
    s = resolve(cfg, n_devices=1, eval_steps=50)
    world = sim.family.room_world(rooms[0])  # 64 slots
    assert world.walls.shape[0] == 64
    poses = sim.free_poses(world, 3, seed=cfg["evaluation"]["pose_seed"])
    keys = streams.episode_keys(streams.stream(s.run_keys, "rooms"), 0, 3)
    agent_p = per_run_params(s.program, s.params["agent"], s.n_real)
    p = s.params["sim_test"].replace(world=world)
    tot = s.program.run_episodes("mean", agents, agent_p, p, poses, keys, 50, behaviour=True)
    for v in ("distance", "collisions", "steps", "coverage", "gyration", "turning_s"):
        np.testing.assert_array_equal(ds[v].values[:, 0], tot[v])
