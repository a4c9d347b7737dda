"""The orientation behaviour: always collision-free, facing free space, via a feasible path."""

import math

import jax
import jax.numpy as jnp
import numpy as np

import sim

# compiled once for all worlds (params are arguments, not closed over)
_orient = jax.jit(jax.vmap(sim.orient_pose, in_axes=(0, 0, None, None, None)), static_argnums=4)
_clear = jax.jit(jax.vmap(sim.clearance, in_axes=(0, None)))
_sonar = jax.jit(jax.vmap(sim.sonar_distances, in_axes=(0, None)))


def random_free_poses(params, n, seed, min_clear=0.0):
    """Random collision-free poses (rejection sampling in the room)."""
    rng = np.random.default_rng(seed)
    cand = jnp.asarray(
        np.c_[rng.uniform(0.2, 9.8, (6 * n, 2)), rng.uniform(-np.pi, np.pi, 6 * n)], jnp.float32
    )
    c = np.asarray(_clear(cand, params))
    return cand[c > min_clear][:n]


CFG = sim.SimConfig()


def path_poses(start, new, backup, cfg=CFG):
    """Re-derive the executed motion — a straight back-up along the heading, or else an arc of
    one of ``cfg.orient_arcs`` (found by its end point), then a turn on the spot — as finely
    sampled poses."""
    start, new = np.asarray(start, np.float64), np.asarray(new, np.float64)
    back = float(backup)
    u = np.array([math.cos(start[2]), math.sin(start[2])])
    if np.allclose(start[:2] - back * u, new[:2], atol=1e-4):
        poses = [np.r_[start[:2] - f * back * u, start[2]] for f in np.linspace(0, 1, 64)]
        th_end = start[2]
    else:

        def arc(b0, k, f):  # straight b0 along the heading, then the arc's fraction f
            s0 = jnp.asarray(np.r_[start[:2] - b0 * u, start[2]], jnp.float32)
            return np.asarray(sim.arc_step(s0, -(back - b0), -(back - b0) * k, f), np.float64)

        match = [
            (b0, k)
            for b0 in cfg.orient_arc_starts
            for k in cfg.orient_arcs
            if back - b0 > 1e-6 and np.allclose(arc(b0, k, 1.0)[:2], new[:2], atol=1e-4)
        ]
        assert match, (start, new, back)  # neither straight nor one of the arcs
        b0, k = match[0]
        poses = [np.r_[start[:2] - f * b0 * u, start[2]] for f in np.linspace(0, 1, 16)]
        poses += [arc(b0, k, f) for f in np.linspace(0, 1, 48)]
        th_end = poses[-1][2]
    turn = (new[2] - th_end + np.pi) % (2 * np.pi) - np.pi
    poses += [np.r_[new[:2], th_end + f * turn] for f in np.linspace(0, 1, 24)]
    return np.array(poses)


def check_paths(params, starts, news, backups):
    """No contact anywhere along any executed path; returns final clearances and sonars."""
    paths = np.stack(
        [path_poses(a, b, c) for a, b, c in zip(np.asarray(starts), np.asarray(news), backups)]
    )
    flat = jnp.asarray(paths.reshape(-1, 3), jnp.float32)
    cl = np.asarray(_clear(flat, params))
    cl = cl.reshape(paths.shape[:2])
    assert np.all(cl > -1e-4), cl.min()  # the arcs are checked at samples: contact within 0.1 mm
    d = np.asarray(_sonar(jnp.asarray(news, jnp.float32), params))
    return cl[:, -1], d[:, :4]


def test_orientation_after_collisions_on_many_random_starts():
    cfg = sim.SimConfig()
    for world, seed in ((sim.training_world(), 0), (sim.test_world(), 1), (sim.random_world(7), 2)):
        p = sim.make_params(world)
        poses = random_free_poses(p, 150, seed)
        keys = jax.random.split(jax.random.key(seed), len(poses))
        new, ok, backup, turn = _orient(keys, poses, jnp.array(True), p, cfg)
        ok = np.asarray(ok)
        # with the arc back-ups every random free start is freed (straight back-ups alone
        # left ~1 % trapped)
        assert ok.mean() >= 0.995, ok.mean()
        end_clear, d = check_paths(p, poses, new, np.asarray(backup))
        margin = float(p.orient_margin)
        # collision-free everywhere; the full margin except where only a tight pivot exists
        assert np.all(end_clear[ok] > 0.0)
        assert np.mean(end_clear[ok] >= margin - 1e-4) > 0.95
        assert np.all(d[ok] >= float(p.trigger_dist) + margin - 1e-4)
        # no feasible motion: it stays where it was (collision-free)
        np.testing.assert_allclose(np.asarray(new)[~ok], np.asarray(poses)[~ok], atol=1e-6)
        # "facing free space": most reorientations see >= free_dist on all front sonars
        assert np.mean(np.all(d[ok] >= float(p.free_dist), axis=1)) > 0.8


def test_robot_flush_against_a_wall_is_not_trapped():
    """Regression: a training run left a robot at (0.38, 9.43) facing west, 0.57 m below the
    top wall and with its bumper at the left wall. No back-up along its heading gives a pivot
    with the full margin (the side wall stays 0.57 m away < circumscribed radius + margin), so
    the behaviour kept it in place and every following trial was one step long."""
    cfg = sim.SimConfig()
    p = sim.make_params(sim.training_world())
    start = jnp.array([[0.38, 9.43, math.pi]], jnp.float32)
    assert float(_clear(start, p)[0]) < 0.01  # touching the wall
    new, ok, backup, turn = _orient(
        jax.random.split(jax.random.key(0), 1), start, jnp.array(True), p, cfg
    )
    assert bool(ok[0]) and float(backup[0]) > 0.0
    end_clear, d = check_paths(p, start, new, np.asarray(backup))
    assert end_clear[0] > 0.0
    assert np.all(d[0] >= float(p.trigger_dist) + float(p.orient_margin) - 1e-4)


def test_orientation_after_real_collisions_is_not_retriggered():
    """Drive into walls with a reckless policy; after each collision the next step with the
    robot standing still must not re-trigger (the trigger and the behaviour agree)."""
    env = sim.LabmateEnv()
    p = env.default_params(sim.test_world())
    n = 64
    keys = jax.random.split(jax.random.key(0), n)
    _, st = jax.vmap(env.reset, in_axes=(0, None))(keys, p)
    vstep = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))
    acts = jnp.stack([jnp.full(n, 0.5), jnp.linspace(-0.4, 0.4, n)], axis=1)
    n_coll = 0
    for t in range(60):
        ks = jax.random.split(jax.random.key(10 + t), n)
        _, st, _, done, info = vstep(ks, st, acts, p)
        coll = np.asarray(info["collision"])
        n_coll += coll.sum()
        if coll.any():
            ok = np.asarray(info["orient_ok"])[coll]
            assert ok.mean() > 0.9
            ks2 = jax.random.split(jax.random.key(999 + t), n)
            _, _, _, _, i2 = vstep(ks2, st, jnp.zeros((n, 2)), p)
            assert not np.any(np.asarray(i2["collision"])[coll & np.asarray(info["orient_ok"])])
            # after orientation the robot stands, with fresh readings, in a new trial
            assert np.all(np.asarray(st.t)[coll] == 0)
            assert np.all(np.asarray(st.vel)[coll] == 0)
    assert n_coll >= 16


def test_timeout_rotation_is_uniform_and_collision_free():
    cfg = sim.SimConfig()
    p = sim.make_params()
    poses = random_free_poses(p, 200, 5, min_clear=0.3)
    keys = jax.random.split(jax.random.key(5), len(poses))
    new, ok, backup, turn = _orient(keys, poses, jnp.array(False), p, cfg)
    check_paths(p, poses, new, np.asarray(backup))
    tt = np.asarray(turn)[np.asarray(ok)]
    assert len(tt) > 150
    # roughly uniform on (-pi, pi): mean ~ 0, |turn| covers the whole range
    assert abs(tt.mean()) < 0.4 and np.abs(tt).max() > 2.8 and np.abs(tt).min() < 0.3


def test_recorded_trapped_pose_is_freed_by_an_arc():
    """Regression: a paper-mode run (32 seeds x 3,000 trials, seed 20, 1,518 consecutive
    one-step trials) left the robot in the training world's top-right corner, facing the top
    wall with the right wall 0.10 m from its side: no straight back-up gives a pivot (the side
    wall stays 0.48 m from the centre, less than the circumscribed radius 0.53 m), so it was
    trapped. An arc back-up moves it sideways and frees it."""
    p = sim.make_params(sim.fit_world(sim.training_world()), config=sim.SimConfig(max_segments=24))
    start = jnp.array([[9.523244857788086, 9.624865531921387, 1.5707142353057861]], jnp.float32)
    keys = jax.random.split(jax.random.key(0), 1)
    straight = sim.SimConfig(max_segments=24, orient_arcs=())
    _, ok0, _, _ = _orient(keys, start, jnp.array(True), p, straight)
    assert not bool(ok0[0])  # the old behaviour: trapped
    cfg = sim.SimConfig(max_segments=24)
    new, ok, backup, _ = _orient(keys, start, jnp.array(True), p, cfg)
    assert bool(ok[0])
    end_clear, d = check_paths(p, start, new, np.asarray(backup))
    assert end_clear[0] >= float(p.orient_margin) - 1e-4
    assert np.all(d[0] >= float(p.trigger_dist) + float(p.orient_margin) - 1e-4)


def test_every_contact_pose_of_a_wall_run_is_freed():
    """Poses a run reaches: from random free poses, drive straight ahead until the bumper
    stops the robot against a wall (or a corner); the orientation behaviour frees every one."""
    env = sim.LabmateEnv()
    for world, seed in ((sim.training_world(), 3), (sim.test_world(), 4)):
        p = sim.make_params(world)
        poses = random_free_poses(p, 160, seed, min_clear=0.05)
        vel = jnp.zeros((len(poses), 2))

        def bump(pose, v, p=p):
            def body(c, _):
                q, vv = c
                q, vv, _, _ = sim.drive(q, vv, jnp.array([0.5, 0.0]), p, env.config.n_substeps)
                return (q, vv), None

            return jax.lax.scan(body, (pose, v), None, length=400)[0][0]

        contact = jax.jit(jax.vmap(bump))(poses, vel)
        assert np.all(np.asarray(_clear(contact, p)) < 0.02)  # against a wall
        keys = jax.random.split(jax.random.key(seed), len(poses))
        new, ok, backup, _ = _orient(keys, contact, jnp.array(True), p, sim.SimConfig())
        assert np.all(np.asarray(ok)), np.asarray(contact)[~np.asarray(ok)]
        end_clear, d = check_paths(p, contact, new, np.asarray(backup))
        assert np.all(end_clear > 0.0)
        assert np.all(d >= float(p.trigger_dist) + float(p.orient_margin) - 1e-4)
