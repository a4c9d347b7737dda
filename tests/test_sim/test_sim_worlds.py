"""World and parameter validation, built-in world properties, JSON and the generator."""

import json
import math

import numpy as np
import pytest

import sim
from dcsjax.validation import ConfigError
from sim.worlds import (
    MIN_GAP,
    builtin_obstacles,
    np_segment_segment_distance,
    outline_segments,
    segments_of,
    world_from_dict,
)

ROOM = [[0, 0], [6, 0], [6, 6], [0, 6]]


def spec(**kw):
    d = {"name": "t", "polygons": [ROOM], "start": [3.0, 3.0, 0.0]}
    d.update(kw)
    return d


def _gaps(parts):
    out = []
    for i in range(len(parts)):
        for j in range(i + 1, len(parts)):
            a, b = parts[i], parts[j]
            out.append(
                np_segment_segment_distance(
                    a[:, None, 0], a[:, None, 1], b[None, :, 0], b[None, :, 1]
                ).min()
            )
    return np.array(out)


def test_builtin_worlds_have_wide_passages_and_differ():
    room = outline_segments(np.array([[0, 0], [10, 0], [10, 10], [0, 10]]))
    tr = _gaps([room] + builtin_obstacles("training"))
    te = _gaps([room] + builtin_obstacles("test"))
    assert tr.min() >= MIN_GAP - 1e-9
    # the test world's partition walls touch the outer wall by design; every other gap is wide
    assert np.sort(te)[2] >= MIN_GAP - 1e-9 and np.sum(te == 0.0) == 2
    # the door in the partition is 2.4 m wide
    assert 0.75 + 2 * 0.2 < 2.4
    a, b = segments_of(sim.training_world()), segments_of(sim.test_world())
    assert a.shape != b.shape or not np.allclose(a, b)


def test_random_world_is_seeded_and_wide():
    w1, w2, w3 = sim.random_world(3), sim.random_world(3), sim.random_world(4)
    np.testing.assert_array_equal(np.asarray(w1.walls), np.asarray(w2.walls))
    assert not np.array_equal(np.asarray(w1.walls), np.asarray(w3.walls))
    segs = segments_of(w1)
    room, obst = segs[:4], segs[4:]
    assert (
        np_segment_segment_distance(
            room[:, None, 0], room[:, None, 1], obst[None, :, 0], obst[None, :, 1]
        ).min()
        >= MIN_GAP - 1e-9
    )


def test_json_roundtrip(tmp_path):
    w = sim.test_world()
    path = tmp_path / "w.json"
    path.write_text(json.dumps(sim.world_to_dict(w)))
    w2 = sim.load_world(path)
    np.testing.assert_allclose(np.asarray(w2.walls), np.asarray(w.walls), atol=1e-6)
    np.testing.assert_array_equal(np.asarray(w2.valid), np.asarray(w.valid))
    w3 = world_from_dict(spec(walls=[[1, 1, 2, 1]]))
    assert int(np.asarray(w3.valid).sum()) == 5


@pytest.mark.parametrize(
    "bad,match",
    [
        (spec(wals=[]), "unknown key 'wals'.*did you mean 'walls'"),
        (spec(walls=[[0, 0, float("nan"), 1]]), "non-finite"),
        (spec(walls=[[0, 0, float("inf"), 1]]), "non-finite"),
        (spec(walls=[[i * 0.01, 0.5, i * 0.01 + 0.005, 0.5] for i in range(70)]), "too many"),
        (spec(start=[0.5, 3.0, 0.0]), "not collision-free"),
        (spec(start=[3.0, float("nan"), 0.0]), "start"),
        (spec(polygons=[[[0, 0], [6, 0], [6, 6]]], walls=[]) | {"start": [4.5, 1.5, 0]}, None),
        (spec(polygons=[], walls=[[0, 0, 6, 0], [6, 0, 6, 6], [6, 6, 0, 6]]), "not closed"),
        (spec(walls=[[1, 1, 1, 1]]), "zero length"),
        (spec(polygons=[ROOM, [[1, 1], [2, 2]]]), "polygon 1"),
        ({"polygons": [ROOM]}, "missing key 'start'"),
    ],
)
def test_world_validation_errors(bad, match):
    if match is None:  # a valid triangle room: accepted
        w = world_from_dict(bad)
        assert int(np.asarray(w.valid).sum()) == 3
        return
    with pytest.raises(ConfigError, match=match):
        world_from_dict(bad)


def test_load_world_bad_json(tmp_path):
    p = tmp_path / "bad.json"
    p.write_text("{not json")
    with pytest.raises(ConfigError, match="not valid JSON"):
        sim.load_world(p)
    p.write_text(json.dumps(spec(start=[0.3, 0.3, 0.0])))
    with pytest.raises(ConfigError, match="not collision-free"):
        sim.load_world(p)


def test_stack_worlds_needs_equal_sizes():
    with pytest.raises(ConfigError, match="max_segments"):
        sim.stack_worlds([sim.training_world(64), sim.training_world(32)])
    s = sim.stack_worlds([sim.training_world(), sim.test_world()])
    assert s.walls.shape == (2, 64, 2, 2) and s.start.shape == (2, 3)
    np.testing.assert_allclose(np.asarray(s.start[1]), [7.5, 5.0, math.pi], atol=1e-6)


@pytest.mark.parametrize(
    "kw,match",
    [
        ({"cone_width": -0.1}, r"SimParams.cone_width = -0.1\d* is out of range"),
        ({"noise": 2.0}, r"SimParams.noise .* must be \[0.0, 1.0\]"),
        ({"x_min": 3.0}, "x_min"),
        ({"v_max": float("nan")}, "SimParams.v_max .* not finite"),
        ({"mounts": np.zeros((3, 3))}, "SimParams.mounts has shape"),
        ({"dt": 0.0}, "SimParams.dt"),
        ({"cone_widht": 0.1}, "unknown key 'cone_widht'.*did you mean 'cone_width'"),
    ],
)
def test_param_validation_names_field_and_range(kw, match):
    with pytest.raises(ConfigError, match=match):
        sim.make_params(**kw)


def test_config_validation():
    with pytest.raises(ConfigError, match="SimConfig.n_sonars"):
        sim.SimConfig(n_sonars=0)
    with pytest.raises(ConfigError, match="SimConfig.orient_backups"):
        sim.SimConfig(orient_backups=())
    with pytest.raises(ConfigError, match="max_segments"):
        sim.make_params(sim.training_world(32))  # config expects 64 slots
    with pytest.raises(ConfigError, match="too many"):
        sim.training_world(max_segments=10)
    assert hash(sim.SimConfig()) == hash(sim.SimConfig())


def test_fit_world_sizes_and_identical_simulation():
    """A fitted world keeps its segments in order in the fewest slots (a multiple of 8, within
    the cap) and the simulator gives bit-identical steps in it: padding never changes a result."""
    import jax
    import jax.numpy as jnp

    w64 = sim.training_world(64)
    w = sim.fit_world(w64)
    n = int(np.sum(np.asarray(w64.valid)))
    assert w.max_segments == -(-n // 8) * 8 and w.max_segments < 64
    np.testing.assert_array_equal(segments_of(w), segments_of(w64))
    np.testing.assert_array_equal(np.asarray(w.start), np.asarray(w64.start))
    assert sim.fit_world(w64, multiple=1).max_segments == n
    assert sim.fit_world(w64, multiple=16, max_segments=n).max_segments == n  # the cap wins
    with pytest.raises(ConfigError, match="not a stack"):
        sim.fit_world(sim.stack_worlds([w64, w64]))
    with pytest.raises(ConfigError, match="multiple"):
        sim.fit_world(w64, multiple=0)

    def run(world):
        cfg = sim.SimConfig(max_segments=world.max_segments)
        env, p = sim.LabmateEnv(cfg), sim.make_params(world, config=cfg)
        keys = jax.random.split(jax.random.key(0), 64)
        _, states = jax.vmap(env.reset, in_axes=(0, None))(keys, p)
        acts = jnp.asarray(np.random.default_rng(0).uniform([0, -1], [0.5, 1], (64, 2)))

        def body(states, t):  # random drives, with collisions and the orientation pass
            k = jax.vmap(lambda kk: jax.random.fold_in(kk, t))(keys)
            obs, states, _, done, info = env.batch_step(k, states, acts, p)
            return states, (obs, states.pose, done, info["collision"])

        _, out = jax.jit(lambda s: jax.lax.scan(body, s, jnp.arange(30)))(states)
        return jax.tree.map(np.asarray, out)

    a, b = run(w64), run(w)
    assert a[2].any()  # trials did end
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_array_equal(x, y)
