"""The final evaluation: K episodes per seed from K start poses, mean and sampled actions, in
both worlds, with the wanderer as a reference; pooled metrics with bootstrap intervals."""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sim
from dcsjax.validation import ConfigError
from experiments import avoidance as A
from experiments.avoidance import evaluation as E
from experiments.avoidance.config import static_of
from experiments.avoidance.program import get_program
from sim.worlds import np_point_segment_distance


def _segments(world):
    return np.asarray(world.walls)[np.asarray(world.valid)]


@pytest.mark.parametrize("which", ["training", "test"])
def test_free_poses_are_free_distinct_and_reproducible(which):
    world = sim.training_world() if which == "training" else sim.test_world()
    p = sim.free_poses(world, 30, seed=3)
    assert p.shape == (30, 3)
    np.testing.assert_array_equal(p[0], np.asarray(world.start))
    seg = _segments(world)
    d = np_point_segment_distance(
        p[:, None, :2].astype(np.float64), seg[None, :, 0], seg[None, :, 1]
    )
    assert d.min() >= 0.75 - 1e-6  # the start's own condition: free at every heading
    assert len({tuple(np.round(q[:2], 3)) for q in p}) == 30
    np.testing.assert_array_equal(p, sim.free_poses(world, 30, seed=3))
    assert not np.array_equal(p, sim.free_poses(world, 30, seed=4))


def test_free_poses_never_lie_inside_a_closed_obstacle():
    """A 10 x 10 m room with a closed 4 x 4 m box in one corner: the box's inside is free of
    walls but not reachable from the start, so no pose is there."""
    room = sim.worlds.room(10.0, 10.0)
    box = sim.worlds.outline_segments(sim.worlds.box(7.0, 7.0, 4.0, 4.0))
    w = sim.make_world(np.concatenate([*room, box]), [2.0, 2.0, 0.0], max_segments=16)
    p = sim.free_poses(w, 200, seed=0)
    inside = (np.abs(p[:, 0] - 7.0) < 2.0) & (np.abs(p[:, 1] - 7.0) < 2.0)
    assert not inside.any()
    with pytest.raises(ConfigError, match="fewer than"):
        sim.free_poses(w, 100_000)


def test_pooled_metrics_and_intervals_against_a_hand_computation():
    rng = np.random.default_rng(0)
    dist = rng.uniform(0.0, 20.0, (3, 8))
    coll = rng.integers(0, 4, (3, 8)).astype(float)
    steps = np.full((3, 8), 100.0)
    totals = {c: {"distance": dist, "collisions": coll, "steps": steps} for c in E.CONDITIONS}
    crit = {"speed": 0.1, "collisions_per_100m": 5.0}
    m = E.metrics(totals, 0.1, crit)
    speed = dist.sum(1) / (8 * 100 * 0.1)
    c100 = 100 * coll.sum(1) / np.maximum(dist.sum(1), 1.0)
    np.testing.assert_allclose(m["speed"][:, 0], speed, rtol=1e-6)
    np.testing.assert_allclose(m["collisions_per_100m"][:, 0], c100, rtol=1e-6)
    np.testing.assert_array_equal(m["meets"][:, 0], (speed >= 0.1) & (c100 <= 5.0))
    assert np.all(m["speed_ci"][:, 0, 0] <= speed + 1e-6)
    assert np.all(speed <= m["speed_ci"][:, 0, 1] + 1e-6)
    lo, hi = m["collisions_per_100m_ci"][:, 0].T
    assert np.all(lo <= c100 + 1e-4) and np.all(c100 <= hi + 1e-4) and np.all(lo < hi)
    again = E.metrics(totals, 0.1, crit)  # seeded: the same intervals
    np.testing.assert_array_equal(again["speed_ci"], m["speed_ci"])


@pytest.fixture(scope="module")
def small(tiny_setup):
    """The tiny run of ``conftest.py`` at 4 seeds, 4 final episodes and 60 evaluation steps."""
    s = tiny_setup("evaluation.episodes=4", seeds=4, eval_steps=60)
    prog, params, keys = s.program, s.params, s.run_keys
    return s.config, prog, params, keys, prog.init(keys, params)["agent"]


def test_a_controller_that_stands_still_drives_nowhere_and_fails(small):
    cfg, prog, params, keys, agents = small
    mu = agents.net.outputs["mu"].at[:, 0, 0].set(0.0)
    still = agents.replace(net=agents.net.replace(outputs={**agents.net.outputs, "mu": mu}))
    tot = E.run_final_evaluation(prog, still, params, keys, cfg)
    for c in ("test_mean", "train_mean"):
        assert np.all(tot[c]["distance"] == 0.0) and np.all(tot[c]["collisions"] == 0)
        assert np.all(tot[c]["steps"] == 60)
    m = E.metrics(tot, params["sim_test"].dt, params["criterion"])
    j = list(E.CONDITIONS).index("test_mean")
    assert not m["meets"][:, j].any() and np.all(m["speed"][:, j] == 0.0)
    # the wanderer moves and, in the training world, rarely collides
    w = list(E.CONDITIONS).index("wanderer_train")
    assert np.all(m["speed"][:, w] > 0.3)


def test_a_runs_evaluation_does_not_depend_on_its_batch_mates(small):
    """Keys derive from each run's own key: runs 0-1 evaluated alone equal runs 0-1 of the
    batch of four (up to float32 rounding of the batch shape)."""
    cfg, prog, params, keys, agents = small
    full = E.run_final_evaluation(prog, agents, params, keys, cfg)
    two = get_program(dataclasses.replace(static_of(cfg), n_seeds=2))
    half = jax.tree.map(lambda x: x[:2], agents)
    part = E.run_final_evaluation(two, half, params, keys[:2], cfg)
    for c in E.CONDITIONS:
        for k in ("distance", "collisions", "steps"):
            np.testing.assert_allclose(part[c][k], full[c][k][:2], rtol=1e-4, atol=1e-3)


def test_the_dataset_and_summary_report_the_final_evaluation(tmp_path):
    ds = A.train(
        seeds=3,
        trials=4,
        chunk_steps=60,
        eval_steps=40,
        log=False,
        **{"controller__n_max": 12, "evaluation__episodes": 3},
    )
    assert ds.final_speed.dims == ("seed", "condition")
    assert list(ds.condition.values) == list(E.CONDITIONS)
    assert ds.final_episode_distance.shape == (3, len(E.CONDITIONS), 3)
    sp = ds.final_speed.sel(condition="test_mean").values
    c = ds.final_collisions_per_100m.sel(condition="test_mean").values
    np.testing.assert_array_equal(ds.learned_at_end.values, (sp >= 0.1) & (c <= 5.0))
    summary = json.loads(ds.attrs["summary"])
    assert summary["fraction_learned_at_end"] == pytest.approx(ds.learned_at_end.values.mean())
    assert set(summary["final_evaluation"]["conditions"]) == set(E.CONDITIONS)
    assert jnp.isfinite(jnp.asarray(ds.final_speed_ci.values)).all()
