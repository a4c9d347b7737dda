"""Sonar and footprint geometry against analytic cases and a dense NumPy ray fan."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sim
from sim import geometry as g
from sim.worlds import box, make_world, outline_segments, random_world, segments_of


def big_room_with(*parts, start=(0.0, 0.0, 0.0)):
    segs = np.concatenate([outline_segments(box(0, 0, 60, 60))] + [np.asarray(p) for p in parts])
    return make_world(segs, start, min_start_clearance=0.0)


def one_sonar_params(world, mount, sonar="realistic", **kw):
    cfg = sim.SimConfig(n_sonars=1)
    p = sim.make_params(world, sonar=sonar, config=cfg, mounts=[mount], trigger_mask=[True], **kw)
    return p


def dist(p, pose):
    return float(sim.sonar_distances(jnp.asarray(pose, jnp.float32), p)[0])


def test_facing_wall_at_known_distance_and_angle():
    wall = np.array([[[3.0, -20.0], [3.0, 20.0]]])
    w = big_room_with(wall)
    for yaw_deg in (0.0, 5.0, 9.0, 25.0, 40.0):
        yaw = math.radians(yaw_deg)
        real = one_sonar_params(w, [0.0, 0.0, yaw])
        ideal = one_sonar_params(w, [0.0, 0.0, yaw], sonar="ideal")
        # cone [yaw-10, yaw+10]: perpendicular if 0 is inside, else the nearer edge ray
        near = max(abs(yaw_deg) - 10.0, 0.0)
        assert dist(real, (0, 0, 0)) == pytest.approx(3.0 / math.cos(math.radians(near)), abs=1e-5)
        assert dist(ideal, (0, 0, 0)) == pytest.approx(3.0 / math.cos(yaw), abs=1e-5)


def test_default_robot_front_sonars_facing_wall():
    # robot at x=1 facing a wall at x=2.5: front edge at 1.375, sensors on the front edge
    w = big_room_with(np.array([[[2.5, -20.0], [2.5, 20.0]]]))
    p = sim.make_params(w)
    d = np.asarray(sim.sonar_distances(jnp.array([1.0, 0.0, 0.0]), p))
    gap = 2.5 - 1.375
    assert d[1] == pytest.approx(gap, abs=1e-5) and d[2] == pytest.approx(gap, abs=1e-5)
    assert d[0] == pytest.approx(gap / math.cos(math.radians(20)), abs=1e-5)
    assert d[3] == pytest.approx(gap / math.cos(math.radians(20)), abs=1e-5)
    # a rear sensor (mounted at x = 1 - 0.375, pointing at -150 deg) sees the far room wall
    # x = -30 via its cone edge nearest to -x (-160 deg, 20 deg off the wall normal)
    assert d[5] == pytest.approx((30 + 0.625) / math.cos(math.radians(20)), abs=1e-3)


def test_corner():
    # walls x = 2 and y = 2 meet at (2, 2); sensor at origin looks at the corner (45 deg)
    walls = np.array([[[2.0, -5.0], [2.0, 2.0]], [[-5.0, 2.0], [2.0, 2.0]]])
    w = big_room_with(walls)
    p = one_sonar_params(w, [0.0, 0.0, math.radians(45)])
    # nearest in-cone points lie on the cone edges (35 and 55 deg), both at 2 / cos 35
    assert dist(p, (0, 0, 0)) == pytest.approx(2.0 / math.cos(math.radians(35)), abs=1e-5)
    pi = one_sonar_params(w, [0.0, 0.0, math.radians(45)], sonar="ideal")
    assert dist(pi, (0, 0, 0)) == pytest.approx(2.0 * math.sqrt(2), abs=1e-5)
    wide = one_sonar_params(w, [0.0, 0.0, math.radians(45)], cone_width=math.radians(100))
    assert dist(wide, (0, 0, 0)) == pytest.approx(2.0, abs=1e-5)  # perpendiculars inside


@pytest.mark.parametrize("angle_deg,inside", [(8.0, True), (-9.0, True), (12.0, False)])
def test_thin_post_inside_vs_outside_cone(angle_deg, inside):
    r = 1.5
    a = math.radians(angle_deg)
    post = outline_segments(box(r * math.cos(a), r * math.sin(a), 0.04, 0.04))
    w = big_room_with(post)
    real = one_sonar_params(w, [0.0, 0.0, 0.0])
    d = dist(real, (0, 0, 0))
    if inside:
        assert 1.5 - 0.03 < d < 1.5  # the post's near face, a few cm in front of its centre
    else:
        assert d > 20.0  # only the far room walls
    # an idealized beam misses the post in every case
    assert dist(one_sonar_params(w, [0.0, 0.0, 0.0], sonar="ideal"), (0, 0, 0)) == (
        pytest.approx(30.0, abs=1e-4)
    )


def test_readings_clip_timeout_and_noise():
    w = big_room_with(np.array([[[1.0, -1.0], [1.0, 1.0]], [[-0.1, -0.3], [-0.1, 0.3]]]))
    cfg = sim.SimConfig(n_sonars=3)
    p = sim.make_params(
        w,
        config=cfg,
        mounts=[[0, 0, 0], [0, 0, math.pi], [0, 0, math.pi / 2]],
        trigger_mask=[True, False, False],
    )
    true = sim.sonar_distances(jnp.zeros(3), p)
    np.testing.assert_allclose(np.asarray(true)[:2], [1.0, 0.1], atol=1e-6)
    keys = jax.random.split(jax.random.key(0), 4000)
    r = np.asarray(jax.vmap(lambda k: sim.sonar_readings(k, true, p))(keys))
    # 1 m wall: 5 % relative Gaussian noise
    assert abs(r[:, 0].mean() - 1.0) < 0.004 and abs(r[:, 0].std() - 0.05) < 0.004
    assert np.all(r[:, 1] == np.float32(0.2))  # closer than x_min -> x_min
    assert np.all(r[:, 2] == np.float32(2.0))  # nothing within 2 m -> time-out
    ideal = sim.make_params(
        w, sonar="ideal", config=cfg, mounts=np.asarray(p.mounts), trigger_mask=[True, False, False]
    )
    ri = np.asarray(sim.sonar_readings(keys[0], sim.sonar_distances(jnp.zeros(3), ideal), ideal))
    np.testing.assert_allclose(ri, [1.0, 0.2, 2.0], atol=1e-6)


def fan_min(p, ang, half, segs, n_rays=2001):
    """Dense NumPy ray fan: minimum hit distance over n_rays rays spanning the cone."""
    ang = ang + np.linspace(-half, half, n_rays)
    u = np.stack([np.cos(ang), np.sin(ang)], -1)[:, None]
    a, b = segs[None, :, 0], segs[None, :, 1]
    ab, ap = b - a, a - p
    den = u[..., 0] * ab[..., 1] - u[..., 1] * ab[..., 0]
    s = (ap[..., 0] * ab[..., 1] - ap[..., 1] * ab[..., 0]) / den
    t = (ap[..., 0] * u[..., 1] - ap[..., 1] * u[..., 0]) / den
    hit = (s >= 0) & (t >= 0) & (t <= 1)
    return np.min(np.where(hit, s, np.inf))


def test_wedge_minimum_matches_dense_ray_fan_on_random_worlds():
    rng = np.random.default_rng(0)
    wedge = jax.jit(jax.vmap(g.wedge_segment_distance, in_axes=(0, 0, None, None, None)))
    wedge_fast = jax.jit(
        jax.vmap(
            lambda *x: g.wedge_segment_distance(*x, include_ray=False),
            in_axes=(0, 0, None, None, None),
        )
    )
    errs = []
    for seed in range(6):
        w = random_world(seed, n_obstacles=6)
        segs = segments_of(w).astype(np.float64)
        pts = rng.uniform(0.3, 9.7, (40, 2))
        angs = rng.uniform(-np.pi, np.pi, 40)
        half = math.radians(10.0)
        f32 = lambda v: jnp.asarray(v, jnp.float32)  # noqa: E731
        args = (f32(pts), f32(angs), half, f32(segs[:, 0]), f32(segs[:, 1]))
        ours = np.asarray(wedge(*args)).min(axis=1)
        fast = np.asarray(wedge_fast(*args)).min(axis=1)
        np.testing.assert_allclose(fast, ours, rtol=1e-5)  # without the extra ray cast
        for i in range(len(pts)):
            ref = fan_min(pts[i], angs[i], half, segs)
            # the exact minimum can only be below a sampled one, and by little
            assert ours[i] <= ref + 2e-4, (seed, i, ours[i], ref)
            errs.append(ref - ours[i])
    errs = np.array(errs)
    assert np.max(errs) < 5e-3, np.max(errs)


def test_footprint_contact_hand_cases():
    hl = hw = jnp.float32(0.375)
    z = jnp.float32(0.0)

    def clear(pose, a, b, r=z, hx=hl, hy=hw):
        return float(
            g.footprint_clearance(
                jnp.asarray(pose, jnp.float32),
                hx,
                hy,
                r,
                jnp.asarray(a, jnp.float32),
                jnp.asarray(b, jnp.float32),
            )
        )

    assert clear((0, 0, 0), (0.38, -1), (0.38, 1)) == pytest.approx(0.005, abs=1e-6)
    assert clear((0, 0, 0), (0.37, -1), (0.37, 1)) <= 0.0
    # rotated by 45 deg the corner reaches 0.375 * sqrt(2) = 0.5303
    assert clear((0, 0, math.pi / 4), (0.52, -1), (0.52, 1)) <= 0.0
    assert clear((0, 0, math.pi / 4), (0.54, -1), (0.54, 1)) == pytest.approx(
        0.54 - 0.5303, abs=1e-4
    )
    # a short segment entirely inside the footprint is a contact
    assert clear((0, 0, 0), (-0.1, 0.0), (0.1, 0.05)) <= 0.0
    # a corner near a diagonal segment: distance from (0.375, 0.375) to line x + y = 1
    assert clear((0, 0, 0), (1.0, 0.0), (0.0, 1.0)) == pytest.approx(
        (1 - 0.75) / math.sqrt(2), abs=1e-6
    )
    # translated robot
    assert clear((5.0, 2.0, 0), (5.5, 1), (5.5, 3)) == pytest.approx(0.125, abs=1e-6)
    # circular footprint of radius 0.375 (zero half sizes)
    assert clear((0, 0, 1.0), (0.37, -1), (0.37, 1), r=jnp.float32(0.375), hx=z, hy=z) <= 0.0
    assert clear((0, 0, 1.0), (0.3, 0.3), (0.5, 0.5), r=jnp.float32(0.375), hx=z, hy=z) == (
        pytest.approx(math.hypot(0.3, 0.3) - 0.375, abs=1e-6)
    )


def test_pose_box_intersects_equals_the_frame_transform_test():
    """The separate-coordinates SAT test at a pose is the same arithmetic as transforming the
    segments into the robot frame and testing there: equal on every random case, and right on
    hand cases."""
    rng = np.random.default_rng(11)
    a = jnp.asarray(rng.uniform(-2, 2, (4000, 2)), jnp.float32)
    b = a + jnp.asarray(rng.uniform(-1, 1, (4000, 2)), jnp.float32)
    poses = jnp.asarray(
        np.c_[rng.uniform(-1, 1, (4000, 2)), rng.uniform(-np.pi, np.pi, 4000)], jnp.float32
    )
    hx, hy = jnp.float32(0.375), jnp.float32(0.25)
    one = jax.vmap(lambda p, u, v: g.pose_box_intersects(p, hx, hy, u, v))
    ref = jax.vmap(
        lambda p, u, v: g.box_segment_intersects(hx, hy, g.to_frame(p, u), g.to_frame(p, v))
    )
    got, want = np.asarray(jax.jit(one)(poses, a, b)), np.asarray(jax.jit(ref)(poses, a, b))
    np.testing.assert_array_equal(got, want)
    assert 0.05 < got.mean() < 0.95  # both outcomes are exercised
    # a wall 0.045 m beyond the front edge: free facing +x, hit once turned so that a corner
    # reaches it (the corner's reach is at most hypot(hx, hy) = 0.4507 m)
    wall = (jnp.asarray([[0.42, -1.0]], jnp.float32), jnp.asarray([[0.42, 1.0]], jnp.float32))
    assert not bool(g.pose_box_intersects(jnp.zeros(3), hx, hy, *wall)[0])
    turned = jnp.asarray([0.0, 0.0, 0.6], jnp.float32)  # corner x = .375 cos .6 + .25 sin .6
    assert bool(g.pose_box_intersects(turned, hx, hy, *wall)[0])
