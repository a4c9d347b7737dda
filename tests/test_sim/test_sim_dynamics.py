"""Drive model, bumper, no tunnelling, jit/vmap/batch equality and the NumPy reference."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sim
from dcsjax.validation import ConfigError
from sim.reference_numpy import NumpyLabmate
from sim.worlds import box, make_world, outline_segments


def open_world(*parts, start=(0.0, 0.0, 0.0)):
    segs = np.concatenate([outline_segments(box(0, 0, 80, 80))] + [np.asarray(p) for p in parts])
    return make_world(segs, start, min_start_clearance=0.0)


def state_at(env, params, pose, vel=(0.0, 0.0)):
    _, s = env.reset(jax.random.key(0), params)
    return s.replace(pose=jnp.asarray(pose, jnp.float32), vel=jnp.asarray(vel, jnp.float32))


def test_arc_integration_matches_closed_form_circle():
    env = sim.LabmateEnv(sim.SimConfig(max_trial_steps=10_000))
    p = env.default_params(open_world())
    v, w = 0.4, 0.7
    s = state_at(env, p, (0.0, 0.0, 0.3), vel=(v, w))
    step = jax.jit(env.step)
    n = 60
    for i in range(n):
        _, s, _, done, _ = step(jax.random.key(i), s, jnp.array([v, w]), p)
        assert not bool(done)
    t = n * 0.1
    th0 = 0.3
    x = v / w * (math.sin(th0 + w * t) - math.sin(th0))
    y = -v / w * (math.cos(th0 + w * t) - math.cos(th0))
    np.testing.assert_allclose(np.asarray(s.pose), [x, y, th0 + w * t], atol=2e-5)
    assert float(s.trial_distance) == pytest.approx(v * t, rel=1e-5)
    # omega -> 0 limit: a straight line
    pose = sim.arc_step(jnp.array([1.0, 2.0, 0.5]), 0.5, 0.0, 2.0)
    np.testing.assert_allclose(
        np.asarray(pose), [1 + math.cos(0.5), 2 + math.sin(0.5), 0.5], atol=1e-6
    )


def test_velocity_and_acceleration_limits():
    env = sim.LabmateEnv()
    p = env.default_params(open_world())
    s = state_at(env, p, (0.0, 0.0, 0.0))
    step = jax.jit(env.step)
    # from rest, command beyond the limits: v ramps by acc_v*dt = 0.1 m/s per step, omega by 0.3
    _, s1, _, _, info = step(jax.random.key(0), s, jnp.array([3.0, -5.0]), p)
    np.testing.assert_allclose(np.asarray(s1.vel), [0.1, -0.3], atol=1e-6)
    # sub-steps of h = 0.025 s at 0.025, 0.05, 0.075, 0.1 m/s
    assert float(info["distance"]) == pytest.approx(0.025 * (0.025 + 0.05 + 0.075 + 0.1), rel=1e-5)
    for i in range(30):
        _, s1, _, _, _ = step(jax.random.key(i), s1, jnp.array([3.0, -5.0]), p)
    np.testing.assert_allclose(np.asarray(s1.vel), [0.5, -1.0], atol=1e-6)  # v_max, omega_max
    _, s2, _, _, _ = step(jax.random.key(0), s1, jnp.array([-1.0, 0.0]), p)
    assert float(s2.vel[0]) == pytest.approx(0.4, abs=1e-6)  # v_min = 0, decelerating


@pytest.mark.parametrize(
    "heading,circle", [(0.0, False), (0.35, False), (-0.6, False), (0.3, True)]
)
def test_no_tunnelling_through_thin_wall_at_max_speed(heading, circle):
    # a zero-thickness wall at x = 2; sonar trigger off so only the bumper can stop the robot
    wall = np.array([[[2.0, -3.0], [2.0, 3.0]]])
    env = sim.LabmateEnv(sim.SimConfig(orient_in_step=False, max_trial_steps=10_000))
    shape = dict(half_length=0.0, half_width=0.0, radius=0.375) if circle else {}
    p = env.default_params(open_world(wall), v_max=3.0, acc_v=100.0, trigger_dist=0.0, **shape)
    s = state_at(env, p, (0.0, 0.0, heading), vel=(3.0, 0.0))
    step = jax.jit(env.step)
    for i in range(20):
        _, s, _, done, info = step(jax.random.key(i), s, jnp.array([3.0, 0.0]), p)
        if circle:
            assert float(s.pose[0]) + 0.375 < 2.0
        else:
            front = np.asarray(
                sim.geometry.from_frame(s.pose, jnp.array([[0.375, 0.375], [0.375, -0.375]]))
            )
            assert np.all(front[:, 0] < 2.0), (i, front)
        if bool(done):
            break
    assert bool(info["bumper"]) and bool(info["collision"])
    c = float(sim.clearance(s.pose, p))
    assert 0.0 < c <= 3.0 * 0.025 + 1e-6  # stopped at the last free sub-step pose
    np.testing.assert_allclose(np.asarray(s.vel), [0.0, 0.0])
    # too few sub-steps for that speed is refused
    with pytest.raises(ConfigError, match="n_substeps"):
        sim.make_params(open_world(wall), config=sim.SimConfig(n_substeps=1), v_max=5.0)


def test_bumper_contact_while_turning_near_wall():
    # robot parallel to a wall 0.1 m from its side; turning in place swings a corner into it
    wall = np.array([[[-3.0, 0.475], [3.0, 0.475]]])
    env = sim.LabmateEnv(sim.SimConfig(orient_in_step=False))
    p = env.default_params(open_world(wall), trigger_dist=0.0)
    s = state_at(env, p, (0.0, 0.0, 0.0), vel=(0.0, 1.0))
    step = jax.jit(env.step)
    hit = False
    for i in range(20):
        _, s, _, done, info = step(jax.random.key(i), s, jnp.array([0.0, 1.0]), p)
        assert float(sim.clearance(s.pose, p)) > 0.0
        if bool(done):
            hit = bool(info["bumper"])
            break
    assert hit
    # corner radius 0.530 touches the wall (0.475 away) after turning by ~ asin(.475/.530) - 45
    assert math.degrees(float(s.pose[2])) == pytest.approx(18.7, abs=3.0)


def test_sonar_trigger_ends_trial_before_contact():
    wall = np.array([[[3.0, -3.0], [3.0, 3.0]]])
    env = sim.LabmateEnv(sim.SimConfig(orient_in_step=False))
    p = env.default_params(open_world(wall))
    s = state_at(env, p, (0.0, 0.0, 0.0), vel=(0.5, 0.0))
    step = jax.jit(env.step)
    for i in range(200):
        _, s, _, done, info = step(jax.random.key(i), s, jnp.array([0.5, 0.0]), p)
        if bool(done):
            break
    assert bool(info["sonar_trigger"]) and not bool(info["bumper"])
    gap = 3.0 - float(s.pose[0]) - 0.375
    assert 0.2 - 0.05 - 1e-6 <= gap < 0.2  # within one step (0.05 m) of the trigger distance
    assert int(s.pending) == 1


def test_timeout_after_max_trial_steps_rotates_in_place():
    env = sim.LabmateEnv(sim.SimConfig(max_trial_steps=5))
    p = env.default_params(open_world())
    obs, s = env.reset(jax.random.key(1), p)
    step = jax.jit(env.step)
    for i in range(5):
        obs, s, _, done, info = step(jax.random.key(10 + i), s, jnp.array([0.0, 0.0]), p)
        assert bool(done) == (i == 4)
    assert bool(info["timeout"]) and not bool(info["collision"])
    assert int(info["trial_steps"]) == 5 and int(s.t) == 0
    np.testing.assert_allclose(np.asarray(s.pose[:2]), [0.0, 0.0], atol=1e-6)  # not moved
    assert abs(float(info["orient_turn"])) > 0.0


def test_jit_and_vmap_equal_single_calls():
    env = sim.LabmateEnv()
    p = env.default_params()
    m = 4
    keys = jax.random.split(jax.random.key(3), m)
    obs_b, st_b = jax.vmap(env.reset, in_axes=(0, None))(keys, p)
    acts = jnp.stack([jnp.linspace(0.3, 0.5, m), jnp.linspace(-0.8, 0.8, m)], axis=1)
    step_b = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))
    step1 = jax.jit(env.step)
    singles = []
    for i in range(m):
        o, s = env.reset(keys[i], p)
        singles.append((o, s))
    n_done = 0
    for t in range(30):
        ks = jax.random.split(jax.random.key(100 + t), m)
        obs_b, st_b, _, done_b, info_b = step_b(ks, st_b, acts, p)
        n_done += int(np.sum(np.asarray(done_b)))
        for i in range(m):
            # the first step un-jitted (op by op), the rest jit-compiled single calls
            fn = env.step if t == 0 and i == 0 else step1
            o, s, _, d, info = fn(ks[i], singles[i][1], acts[i], p)
            singles[i] = (o, s)
            np.testing.assert_allclose(np.asarray(o), np.asarray(obs_b[i]), atol=1e-4)
            np.testing.assert_allclose(np.asarray(s.pose), np.asarray(st_b.pose[i]), atol=1e-4)
            assert bool(d) == bool(done_b[i])
    assert n_done >= 1  # the comparison covered the orientation behaviour


def test_batch_step_equals_vmap_step_with_per_robot_worlds():
    cfg = sim.SimConfig(max_trial_steps=15, orient_pass_size=3)
    env = sim.LabmateEnv(cfg)
    worlds = sim.stack_worlds(
        [sim.training_world(), sim.test_world(), sim.random_world(4), sim.random_world(5)] * 4
    )
    n = 16
    p = env.default_params().replace(world=worlds)
    axes = sim.SimParams(
        **{f: None for f in sim.SimParams.__dataclass_fields__ if f != "world"}, world=0
    )
    keys = jax.random.split(jax.random.key(0), n)
    _, st = jax.vmap(env.reset, in_axes=(0, axes))(keys, p)
    st_a = st_b = st
    vstep = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, axes)))
    bstep = jax.jit(lambda k, s, a, pp: env.batch_step(k, s, a, pp, params_axis=axes))
    dones = []
    for t in range(40):
        ks = jax.random.split(jax.random.key(1000 + t), n)
        acts = jax.random.uniform(jax.random.key(t), (n, 2), minval=-1.0, maxval=1.0) * jnp.array(
            [0.5, 1.0]
        ) + jnp.array([0.5, 0.0])
        oa, st_a, _, da, ia = vstep(ks, st_a, acts, p)
        ob, st_b, _, db, ib = bstep(ks, st_b, acts, p)
        np.testing.assert_allclose(np.asarray(oa), np.asarray(ob), atol=1e-5)
        np.testing.assert_allclose(np.asarray(st_a.pose), np.asarray(st_b.pose), atol=1e-5)
        np.testing.assert_array_equal(np.asarray(ia["orient_ok"]), np.asarray(ib["orient_ok"]))
        dones.append(int(np.sum(np.asarray(da))))
    # the test exercised no-done steps, one compacted pass (<= 3) and several passes (> 3)
    assert 0 in dones and any(1 <= d <= 3 for d in dones) and any(d > 3 for d in dones)


def test_numpy_reference_agrees_with_jax():
    cfg = sim.SimConfig(max_trial_steps=100_000)
    env = sim.LabmateEnv(cfg)
    p = env.default_params(sonar="ideal", heading_jitter=0.0)
    ref = NumpyLabmate(p, cfg)
    _, s = env.reset(jax.random.key(0), p)
    step = jax.jit(env.step)
    n_coll = 0
    for t in range(150):
        a = np.array([0.5, 0.6 * math.sin(0.05 * t)])
        o, s, _, d, info = step(jax.random.key(t), s, jnp.asarray(a), p)
        ro, rc, rt, rd = ref.step(a)
        assert bool(info["collision"]) == rc
        n_coll += rc
        np.testing.assert_allclose(np.asarray(s.pose[:2]), ref.pose[:2], atol=2e-3)
        np.testing.assert_allclose(np.asarray(o), ro, atol=5e-3)
    assert n_coll >= 1  # the comparison covered a collision and the orientation behaviour


def test_batch_step_equals_vmap_step_with_shared_params():
    env = sim.LabmateEnv(sim.SimConfig(max_trial_steps=8, orient_pass_size=2))
    p = env.default_params()
    n = 8
    _, st = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(jax.random.key(1), n), p)
    st_a = st_b = st
    vstep = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))
    bstep = jax.jit(env.batch_step)
    acts = jnp.stack([jnp.full(n, 0.5), jnp.linspace(-1.0, 1.0, n)], axis=1)
    total = 0
    for t in range(20):
        ks = jax.random.split(jax.random.key(50 + t), n)
        oa, st_a, _, da, _ = vstep(ks, st_a, acts, p)
        ob, st_b, _, db, _ = bstep(ks, st_b, acts, p)
        np.testing.assert_allclose(np.asarray(oa), np.asarray(ob), atol=1e-5)
        np.testing.assert_allclose(np.asarray(st_a.pose), np.asarray(st_b.pose), atol=1e-5)
        np.testing.assert_array_equal(np.asarray(st_a.t), np.asarray(st_b.t))
        total += int(np.sum(np.asarray(da)))
    assert total >= n  # every robot timed out at least once (max_trial_steps = 8)


def test_advance_is_batch_step_spread_over_two_iterations():
    """The experiment's one transition (``LabmateEnv.advance``): a robot whose trial ended at
    the previous iteration orients now, the others drive. Over the iteration that ends a
    trial and the next, it reaches the state ``batch_step`` reaches in one call, when the
    orientation uses the key ``step_core`` splits off; and a driving iteration is
    ``step_core`` itself."""
    env = sim.LabmateEnv(sim.SimConfig(max_trial_steps=6, orient_pass_size=2))
    p = env.default_params()
    n = 6
    _, st = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(jax.random.key(3), n), p)
    st_a = st_b = st
    adv = jax.jit(env.advance)
    bstep = jax.jit(env.batch_step)
    core = jax.jit(jax.vmap(env.step_core, in_axes=(0, 0, 0, None)))
    # fast forward and turning: collisions and time-outs both happen
    acts = jnp.stack([jnp.full(n, 0.6), jnp.linspace(-0.8, 0.8, n)], axis=1)
    ended = oriented = 0
    for t in range(15):
        ks = jax.random.split(jax.random.key(100 + t), n)
        ob, st_b2, _, done, _ = bstep(ks, st_b, acts, p)
        # advance, iteration 1: drive (nobody is pending at a trial's start)
        assert not np.asarray(st_a.pending).any()
        drove, info = adv(ks, ks, st_a, acts, p)
        term = core(ks, st_a, acts, p)[0]
        for a, b in zip(jax.tree.leaves(drove), jax.tree.leaves(term), strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
        assert not np.asarray(info["pending"]).any()
        np.testing.assert_array_equal(np.asarray(info["done"]), np.asarray(done))
        # iteration 2, for the robots whose trial ended: orient with step_core's own key
        k_or = jax.vmap(lambda k: jax.random.split(k)[1])(ks)
        nxt, info2 = adv(ks, k_or, drove, acts, p)
        np.testing.assert_array_equal(np.asarray(info2["pending"]), np.asarray(done))
        d = np.asarray(done)
        for a, b in zip(jax.tree.leaves(nxt), jax.tree.leaves(st_b2), strict=True):
            np.testing.assert_allclose(np.asarray(a)[d], np.asarray(b)[d], atol=1e-6)
        ended += int(d.sum())
        oriented += int(np.asarray(info2["pending"]).sum())
        # carry on from batch_step's states in both (the robots that did not end drive on)
        st_a = st_b = st_b2
    assert ended >= n and oriented == ended
