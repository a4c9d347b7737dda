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
    # each seed's share of the level's rooms, in seed order
    for r, cols in zip(rows, (slice(0, 2), slice(2, 3))):
        assert r["rooms_useful_per_seed"] == [pytest.approx(v) for v in u[:, cols].mean(1)]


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


def test_a_stored_evaluation_loads_back_and_merges_by_room(ds, tmp_path):
    from experiments.avoidance.rooms import load_rooms, save_rooms

    assert load_rooms(tmp_path) is None
    first = ds.isel(room=[0, 1])
    save_rooms(first, tmp_path)
    back = load_rooms(tmp_path)
    for v in ds.data_vars:
        np.testing.assert_array_equal(back[v].values, first[v].values)
    assert back.min_gap.values.tolist() == [1.3, 1.3] and back.attrs["episodes"] == 3
    # a later evaluation of rooms 1 and 2: room 0 kept, room 1 replaced, room 2 added
    second = ds.isel(room=[1, 2]).copy(deep=True)
    second["distance"] = second["distance"] + 1.0
    save_rooms(second, tmp_path)
    merged = load_rooms(tmp_path)
    assert merged.room.values.tolist() == [ds.room.values[i] for i in (0, 1, 2)]
    np.testing.assert_array_equal(merged.distance.values[:, 0], ds.distance.values[:, 0])
    np.testing.assert_array_equal(merged.distance.values[:, 1], ds.distance.values[:, 1] + 1.0)
    # other settings are refused, and the stored file stays as it was
    other = ds.isel(room=[2]).copy()
    other.attrs = {**other.attrs, "episodes": 5}
    before = (tmp_path / "heldout.npz").read_bytes()
    with pytest.raises(ConfigError, match="episodes = 3"):
        save_rooms(other, tmp_path)
    assert (tmp_path / "heldout.npz").read_bytes() == before


def test_the_report_table_of_heldout_rooms_against_a_hand_count(ds):
    from experiments.report import heldout_markdown
    from experiments.report.tables import heldout

    d = ds.copy(deep=True)
    # seed 0 useful in both 1.3 m rooms, seed 1 in one of them; nobody at 2.0 m
    d["useful"] = (("seed", "room"), np.array([[True, True, False], [True, False, False]]))
    rows = heldout({"run": "r", "sonar": "realistic", "progress": 20}, d)
    r13, r20 = rows
    assert (r13["min_gap"], r13["rooms"], r13["seeds"]) == (1.3, 2, 2)
    assert r13["seeds_useful_in_share"]["k"] == 1 and r13["seeds_useful_in_share"]["n"] == 2
    assert r13["pairs_useful"] == 0.75 and r13["rooms_useful_per_seed"] == [0.625, 0.75, 0.875]
    assert r20["seeds_useful_in_share"]["k"] == 0 and r20["pairs_useful"] == 0.0
    assert [x["seeds_useful"] for x in r13["per_room"]] == [1.0, 0.5]
    # why pairs fail, each against its own threshold (the rooms are not the held-out set's,
    # so there is no breakdown by shape)
    cfg = json.loads(d.attrs["config"])["criterion"]
    sub = d.isel(room=[0, 1])
    assert r13["fails"]["collisions"] == pytest.approx(
        float((sub.collisions_per_100m.values > cfg["collisions_per_100m"]).mean())
    )
    assert r13["fails"]["speed"] == pytest.approx(float((sub.speed.values < cfg["speed"]).mean()))
    assert r13["by_shape"] == {}
    assert r13["per_room"][0]["room"] == str(d.room.values[0])
    want = float(np.median(d.collisions_per_100m.values[:, :2]))
    assert r13["collisions_per_100m"][0] == pytest.approx(want)
    text = heldout_markdown(rows)
    assert "| r: realistic, progress 20 | 1.3 m | 2 × 2 | 50 % [" in text


def test_a_run_against_a_reference_on_the_rooms_both_evaluated(ds):
    from dcsjax.stats import newcombe_interval
    from experiments.report import formatting
    from experiments.report.tables import heldout_versus

    a, ref = ds.copy(deep=True), ds.isel(room=[0, 1]).copy(deep=True)  # ref lacks room 2
    a["useful"] = (("seed", "room"), np.array([[True, True, False], [True, False, True]]))
    ref["useful"] = (("seed", "room"), np.array([[False, False], [True, False]]))
    la, lr = (
        {"run": "a", "sonar": "realistic", "progress": 20},
        {**{"run": "ref"}, **{"sonar": "realistic", "progress": 20}},
    )
    (row,) = heldout_versus((la, a), (lr, ref))  # only the 1.3 m rooms are common
    assert row["min_gap"] == 1.3 and row["rooms"] == 2
    # seeds useful in >= 90 % of the two rooms: a 1 of 2, ref 0 of 2
    assert row["seeds_useful_in_share_difference"] == list(newcombe_interval(1, 2, 0, 2))
    assert row["rooms_useful_per_seed_median_difference"][0] == pytest.approx(0.5)
    assert "| a: realistic, progress 20 vs ref: realistic, progress 20 | 1.3 m | 2 |" in (
        formatting.heldout_versus_markdown([row])
    )


def test_the_controllers_before_learning_come_from_the_runs_configuration(tmp_path, tiny_config):
    """``load_agents(RUN, initial=True)`` (``rooms RUN --initial``) needs only the run's
    configuration: eq. 16 starts every seed from one rule, the shipped rules file from its 9
    rules."""
    from experiments.avoidance import rules_path
    from experiments.avoidance.datasets import load_agents

    n_rules = len(json.loads(rules_path("labmate").read_text()))
    for init, sets, units in (
        ("eq16", (), 1),
        ("rules", ("controller.init=rules", f"controller.rules={rules_path('labmate')}"), n_rules),
    ):
        run = tmp_path / init
        run.mkdir()
        (run / "config.json").write_text(json.dumps({"config": tiny_config(*sets)}))
        cfg, agents = load_agents(run, initial=True)
        assert cfg["controller"]["init"] == init
        assert np.asarray(agents.net.n_units).tolist() == [units, units]
        assert np.asarray(agents.step).tolist() == [0, 0]


def test_an_error_of_the_rooms_command_is_one_line_on_stderr(tmp_path, capsys):
    """``--initial`` (the controllers before learning) with ``--save`` (which stores trained
    ones) is refused before any work, on stderr, naming both."""
    from experiments.avoidance.rooms import main

    assert main([str(tmp_path), "--initial", "--save"]) == 2
    out = capsys.readouterr()
    assert out.out == "" and out.err.startswith("error: --initial") and out.err.count("\n") == 1
    # validation rooms (tuning's) would be stored, and reported, as held-out ones
    assert main([str(tmp_path), "--validation", "train-v1", "--save"]) == 2
    out = capsys.readouterr()
    assert out.err.startswith("error: --save stores held-out rooms") and out.err.count("\n") == 1
    # a summary written over the run's stored rooms dataset would break it (and the report)
    for name in ("heldout.json", "heldout.npz"):
        (tmp_path / "heldout.json").write_text("{}")
        assert main([str(tmp_path), "--json", str(tmp_path / name)]) == 2
        out = capsys.readouterr()
        assert out.err.startswith(f"error: --json {tmp_path / name} is the run's stored rooms")
        assert (tmp_path / "heldout.json").read_text() == "{}"  # untouched
