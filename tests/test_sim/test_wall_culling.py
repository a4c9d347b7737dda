"""Per-robot wall culling (sim.culling) against the full cast, bit for bit, and the x/y layout
of sim.geometry against the stacked arithmetic it replaced.

Bit-identity here rests on XLA compiling the culled and the full cast with the same fused
multiply-add contraction, which XLA's CPU backend decides per fusion and vector shape (see
sim.culling: one probed configuration, K = 16 of 64 slots at 256 robots, differed by an ulp);
the configurations below are ones where it holds on the development machine."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sim
from dcsjax.validation import ConfigError
from sim import culling
from sim import geometry as g

SEEDS = (0, 1, 2, 3, 4, 5)  # random worlds (64 slots, 21-40 segments; need K <= 25)
K = 25
N = 384  # poses per world and kind


def _worlds():
    return [sim.random_world(s) for s in SEEDS]


def _poses(world, seed):
    """Start poses ``[N, 3]`` of three kinds (uniform over the room and beyond, near a wall,
    near a segment end point: the corners) and end poses at most one step's travel away."""
    rng = np.random.default_rng(seed)
    seg = sim.worlds.segments_of(world)
    n = N // 3
    uni = rng.uniform(-0.5, 10.5, (n, 2))
    i = rng.integers(len(seg), size=n)
    t = rng.uniform(0, 1, n)[:, None]
    on = seg[i, 0] + t * (seg[i, 1] - seg[i, 0])
    phi = rng.uniform(-np.pi, np.pi, n)
    near = on + rng.uniform(0.0, 0.8, n)[:, None] * np.c_[np.cos(phi), np.sin(phi)]
    j = rng.integers(len(seg), size=N - 2 * n)
    phi = rng.uniform(-np.pi, np.pi, N - 2 * n)
    corner = seg[j, rng.integers(2, size=N - 2 * n)]
    corner = corner + rng.uniform(0.0, 0.3, N - 2 * n)[:, None] * np.c_[np.cos(phi), np.sin(phi)]
    xy = np.concatenate([uni, near, corner])
    p0 = np.c_[xy, rng.uniform(-np.pi, np.pi, N)]
    # the end of a step: the centre at most dt * v_max = 0.05 m away, any heading
    step = 0.05 * np.sqrt(rng.uniform(0, 1, N))[:, None]
    phi = rng.uniform(-np.pi, np.pi, N)
    p1 = np.c_[xy + step * np.c_[np.cos(phi), np.sin(phi)], rng.uniform(-np.pi, np.pi, N)]
    return jnp.asarray(p0, jnp.float32), jnp.asarray(p1, jnp.float32)


def _culled(fn, k=K):
    """``fn(pose_1, params)`` on the world culled to the ``k`` slots nearest to ``pose_0``."""
    cfg = sim.SimConfig(cull_slots=k)
    return lambda p0, p1, params: fn(p1, culling.step_params(p0, params, cfg))


def _pairs():
    def full(p0, p1, params):
        return (
            sim.sonar_distances(p1, params),
            sim.in_contact(p1, params),
            sim.clearance(p1, params),
        )

    def cull(k):
        def f(p0, p1, params):
            return (
                _culled(sim.sonar_distances, k)(p0, p1, params),
                _culled(sim.in_contact, k)(p0, p1, params),
                _culled(sim.clearance, k)(p0, p1, params),
            )

        return f

    def all3(p0, p1, params):
        return full(p0, p1, params), cull(K)(p0, p1, params), cull(4)(p0, p1, params)

    return jax.jit(jax.vmap(all3, in_axes=(0, 0, None)))


CASTS = _pairs()  # (full, culled to K, culled to 4 slots) of each pose pair


def _assert_same(full, culled, x_max):
    (d, hit, c), (dc, hitc, cc) = full, culled
    d, dc, c, cc = (np.asarray(x) for x in (d, dc, c, cc))
    below = d < x_max
    # below the sonar range the very same floats; beyond it a time-out either way
    np.testing.assert_array_equal(dc[below], d[below])
    assert np.all(dc[~below] >= x_max)
    np.testing.assert_array_equal(np.asarray(hitc), np.asarray(hit))
    near = c <= 1.0  # every segment within 1 m of the footprint is a candidate
    np.testing.assert_array_equal(cc[near], c[near])
    assert np.all(cc[~near] >= c[~near])


@pytest.mark.parametrize("sonar", ["realistic", "ideal"])
@pytest.mark.parametrize("radius", [0.0, 0.1])
def test_culled_casts_equal_the_full_cast_on_random_worlds(sonar, radius):
    # radius > 0: the rounded footprint (clearance-based contact); keep the no-tunnelling
    # check satisfied with the default sub-steps
    hits = 0
    for s, w in zip(SEEDS, _worlds()):
        p = sim.make_params(w, sonar=sonar, radius=radius, config=sim.SimConfig(cull_slots=K))
        p0, p1 = _poses(w, 100 + s)
        full, culled, _ = CASTS(p0, p1, p)
        _assert_same(full, culled, float(p.x_max))
        hits += int(np.sum(np.asarray(full[1])))
        assert np.sum(np.asarray(full[0]) < float(p.x_max)) > N  # the sonars see walls
    assert hits > 20  # poses in contact are covered


def test_every_segment_a_sonar_sees_or_touches_is_a_candidate():
    """The candidate set itself (independent of how the compiler rounds): every segment that
    some sonar sees closer than x_max, or that the footprint touches, after a step from the
    pose where the candidates were chosen."""

    def per_segment(p0, p1, params):
        w, m = params.world, params.mounts
        s = g.from_frame(p1, m[:, :2])
        a, b = w.walls[None, :, 0], w.walls[None, :, 1]
        d = g.wedge_segment_distance(
            s[:, None, :], (p1[2] + m[:, 2])[:, None], 0.5 * params.cone_width, a, b, False
        )
        hit = g.pose_box_intersects(p1, params.half_length, params.half_width, a[0], b[0])
        idx = culling.candidates(p0, w, K)
        return jnp.where(w.valid, jnp.min(d, axis=0), jnp.inf), w.valid & hit, idx

    f = jax.jit(jax.vmap(per_segment, in_axes=(0, 0, None)))
    for s, w in zip(SEEDS, _worlds()):
        p = sim.make_params(w, config=sim.SimConfig(cull_slots=K))
        p0, p1 = _poses(w, 200 + s)
        d, hit, idx = (np.asarray(x) for x in f(p0, p1, p))
        member = np.zeros(d.shape, bool)
        np.put_along_axis(member, idx, True, axis=1)
        seen = (d < float(p.x_max)) | hit
        assert seen.sum() > N and hit.sum() > 10
        assert np.all(member[seen]), "a segment within reach is not a candidate"


def test_too_few_candidates_are_detected():
    """The comparison can fail: with 4 candidates (make_params would refuse) some sonar
    distance below x_max differs."""
    w = sim.random_world(SEEDS[1])
    p = sim.make_params(w)
    p0, p1 = _poses(w, 7)
    (d, _, _), _, (dc, _, _) = CASTS(p0, p1, p)
    d, dc = np.asarray(d), np.asarray(dc)
    below = d < float(p.x_max)
    assert np.any(dc[below] != d[below])


def test_shipped_worlds_need_11_and_17_slots_and_cull_exactly():
    for world, k in (
        (sim.fit_world(sim.training_world()), 11),
        (sim.fit_world(sim.test_world()), 17),
    ):
        p = sim.make_params(
            world, config=sim.SimConfig(max_segments=world.max_segments, cull_slots=k)
        )
        assert culling.required_slots(p)[0] == k  # the bound quoted in sim.culling
    # the test world (its 40 slots culled to 17); the training world runs in the records check

    def both(p0, p1, params):
        return sim.sonar_distances(p1, params), _culled(sim.sonar_distances, 17)(p0, p1, params)

    p0, p1 = _poses(world, 3)
    d, dc = (np.asarray(x) for x in jax.jit(jax.vmap(both, in_axes=(0, 0, None)))(p0, p1, p))
    below = d < 2.0
    np.testing.assert_array_equal(dc[below], d[below])
    assert np.all(dc[~below] >= 2.0)


def test_too_small_cull_slots_raises_a_clear_error():
    w = sim.random_world(SEEDS[1])
    need, r = culling.required_slots(sim.make_params(w))
    assert 0 < need < w.max_segments
    with pytest.raises(
        ConfigError, match=rf"SimConfig.cull_slots = {need - 1} is too small.*>= {need}"
    ):
        sim.make_params(w, config=sim.SimConfig(cull_slots=need - 1))
    sim.make_params(w, config=sim.SimConfig(cull_slots=need))
    sim.make_params(w, config=sim.SimConfig(cull_slots=w.max_segments))  # off for this world
    with pytest.raises(ConfigError, match="SimConfig.cull_slots"):
        sim.SimConfig(cull_slots=-1)
    # a longer sonar range needs more candidates
    assert culling.required_slots(sim.make_params(w, x_max=3.0))[0] > need
    # the experiment's key names itself and the world
    from experiments.avoidance.config import resolve_config

    with pytest.raises(ConfigError, match=r"run.cull_slots \(test world\).*>= 17"):
        resolve_config(None, ["run.cull_slots=12"])


def test_static_bound_holds_at_sampled_points():
    rng = np.random.default_rng(0)
    for w in _worlds()[:3]:
        p = sim.make_params(w)
        need, r = culling.required_slots(p)
        seg = sim.worlds.segments_of(w).astype(np.float64)
        pts = rng.uniform(-r, 10 + r, (20_000, 2))
        d = sim.worlds.np_point_segment_distance(pts[:, None], seg[None, :, 0], seg[None, :, 1])
        counts = np.sum(d <= r, axis=1)
        assert counts.max() <= need <= len(seg)
        assert need <= counts.max() + 4  # and not loose by much (cells of 0.1 m)


def _rollout(env, params, n=32, n_steps=60):
    """``n_steps`` steps of ``vmap(env.step_core)`` (drive, sense, trial end: what culling
    touches; the orientation behaviour never culls) for ``n`` robots from free poses, random
    commands (some beyond the limits); a robot whose trial ended drives on. The parameters
    are traced arguments, as in the experiment."""
    poses = jnp.asarray(sim.free_poses(params.world, n, seed=1))

    def run(params):
        keys = jax.random.split(jax.random.key(0), n)

        def start(key, pose):
            w = params.world.replace(start=pose)
            return env.reset(key, params.replace(world=w, heading_jitter=0.0 * params.dt))[1]

        core = jax.vmap(env.step_core, in_axes=(0, 0, 0, None))

        def body(st, t):
            k = jax.random.split(jax.random.fold_in(jax.random.key(1), t), n)
            u = jax.random.uniform(jax.random.fold_in(k[0], 1), (n, 2))
            act = jnp.stack([0.6 * u[:, 0], 2.4 * u[:, 1] - 1.2], axis=1)
            term, reward, info, _ = core(k, st, act, params)
            nxt = term.replace(t=jnp.zeros_like(term.t), pending=jnp.zeros_like(term.pending))
            return nxt, (term, reward, info)

        return jax.lax.scan(body, jax.vmap(start)(keys, poses), jnp.arange(n_steps))[1]

    return jax.jit(run)(params)


def test_env_rollout_identical_with_culling_on_and_off():
    w = sim.random_world(SEEDS[0])
    cfg = sim.SimConfig(cull_slots=K)
    p = sim.make_params(w, config=cfg)
    off = _rollout(sim.LabmateEnv(sim.SimConfig()), p)
    on = _rollout(sim.LabmateEnv(cfg), p)
    info_off, info_on = off[2], on[2]
    true = np.asarray(info_off.pop("true_distances"))
    true_c = np.asarray(info_on.pop("true_distances"))
    below = true < float(p.x_max)
    np.testing.assert_array_equal(true_c[below], true[below])
    assert np.all(true_c[~below] >= float(p.x_max))
    for a, b in zip(jax.tree.leaves(off), jax.tree.leaves(on), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert int(np.sum(np.asarray(info_off["bumper"]))) > 50  # the bumper and the sonar
    assert int(np.sum(np.asarray(info_off["sonar_trigger"]))) > 50  # trigger both fired


# ----------------------------------------------------------------- the x/y layout of geometry


def _old_stacked():
    """The stacked ([..., 2]) arithmetic of sim.geometry before the x/y layout (verbatim)."""
    cross2, dot2, clip = g.cross2, g.dot2, g._clip_interval
    norm = lambda w: jnp.sqrt(jnp.maximum(dot2(w, w), 0.0))  # noqa: E731

    def ray(p, u, a, b):
        ab, ap = b - a, a - p
        den = cross2(u, ab)
        ok = jnp.abs(den) > 1e-12
        safe = jnp.where(ok, den, 1.0)
        s, t = cross2(ap, ab) / safe, cross2(ap, u) / safe
        return jnp.where(ok & (s >= 0.0) & (t >= 0.0) & (t <= 1.0), s, jnp.inf)

    def wedge(p, direction, half, a, b, include_ray=True):
        d, dl, dr = jax.lax.optimization_barrier(
            (g.unit(direction), g.unit(direction + half), g.unit(direction - half))
        )
        ab, w0 = b - a, a - p
        lo, hi = jnp.zeros(ab.shape[:-1]), jnp.ones(ab.shape[:-1])
        lo, hi = clip(lo, hi, -cross2(dl, w0), -cross2(dl, ab))
        lo, hi = clip(lo, hi, cross2(dr, w0), cross2(dr, ab))
        if include_ray:
            lo, hi = clip(lo, hi, dot2(d, w0), dot2(d, ab))
        t = jnp.clip(-dot2(w0, ab) / jnp.maximum(dot2(ab, ab), 1e-12), lo, hi)
        dist = jnp.where(lo <= hi, norm(w0 + t[..., None] * ab), jnp.inf)
        return jnp.minimum(dist, ray(p, d, a, b)) if include_ray else dist

    def point(p, a, b):
        ab, ap = b - a, p - a
        t = jnp.clip(dot2(ap, ab) / jnp.maximum(dot2(ab, ab), 1e-12), 0.0, 1.0)
        return norm(ap - t[..., None] * ab)

    return ray, wedge, point


def test_xy_layout_matches_the_stacked_arithmetic():
    """The same formulas; XLA may contract a product and a sum into one fused multiply-add
    in one fusion and not in another, so the stacked and x/y forms agree to an ulp or two
    (the training records of the experiment stayed bit-identical, docs/performance.md); each stacked
    wrapper equals its x/y core exactly."""
    rng = np.random.default_rng(3)
    a = jnp.asarray(rng.uniform(-3, 3, (40, 2)), jnp.float32)
    b = jnp.asarray(rng.uniform(-3, 3, (40, 2)), jnp.float32)
    a = a.at[0].set(b[0]).at[1, 0].set(b[1, 0])  # degenerate and axis-parallel segments
    p = jnp.asarray(rng.uniform(-3, 3, (256, 2)), jnp.float32)
    th = jnp.asarray(rng.uniform(-4, 4, (256,)), jnp.float32)
    ray, wedge, point = _old_stacked()
    dirs = jnp.arange(8.0)[:, None]
    cases = [
        (
            lambda m, p, t: m[0](p, g.unit(t), a, b),
            lambda p, t: g.ray_segment_distance(p, g.unit(t), a, b),
        ),
        (lambda m, p, t: m[2](p, a, b), lambda p, t: g.point_segment_distance(p, a, b)),
    ]
    for half, inc in ((math.radians(10), False),):
        cases.append(
            (
                lambda m, p, t, h=half, i=inc: m[1](
                    p[None, None], t + dirs, h, a[None], b[None], i
                ),
                lambda p, t, h=half, i=inc: g.wedge_segment_distance(
                    p[None, None], t + dirs, h, a[None], b[None], i
                ),
            )
        )
    olds = jax.jit(jax.vmap(lambda p, t: [f((ray, wedge, point), p, t) for f, _ in cases]))
    news = jax.jit(jax.vmap(lambda p, t: [f(p, t) for _, f in cases]))
    for o, n in zip(olds(p, th), news(p, th), strict=True):
        o, n = np.asarray(o), np.asarray(n)
        np.testing.assert_array_equal(np.isinf(o), np.isinf(n))
        np.testing.assert_array_max_ulp(o[np.isfinite(o)], n[np.isfinite(n)], maxulp=2)
    # wrappers against cores, and the footprint on separate arrays against the stacked call
    q = jnp.asarray([1.0, -0.5, 0.7])
    c1 = g.footprint_clearance(q, 0.375, 0.3, 0.05, a, b, offset=-0.2)
    c2 = g.footprint_clearance_xy(q, 0.375, 0.3, 0.05, a[:, 0], a[:, 1], b[:, 0], b[:, 1], -0.2)
    np.testing.assert_array_equal(np.asarray(c1), np.asarray(c2))


def test_bench_train_ab_option():
    from experiments.bench.train import parse_args

    args = parse_args(["--seeds", "64", "--ab", "--cull-slots", "17"])
    assert args.ab and args.b_sets == ["run.cull_slots=17"]
    with pytest.raises(SystemExit):
        parse_args(["--ab"])  # nothing to compare against
