"""The DCS network operations against independent truth (NumPy loops, hand cases)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dcsjax import network as net
from dcsjax.supervised import Supervised, SupervisedParams

CFG = net.DCSConfig(n_max=12, dim=3, outputs={"y": 2, "v": ()})


def random_net(seed=0, k=8, cfg=CFG, density=0.4):
    rng = np.random.default_rng(seed)
    lat = (rng.random((k, k)) < density) * rng.uniform(0.1, 1.0, (k, k))
    return net.from_prototypes(
        cfg,
        rng.random((k, cfg.dim)),
        {"y": rng.normal(size=(k, 2)), "v": rng.normal(size=(k,))},
        lateral=lat,
        resource=rng.random(k),
    )


def np_forward(state, x, d):
    """Eqs. (2), (3), (8), (1) written out with Python loops in float64."""
    c = np.asarray(state.centers, np.float64)
    active = np.asarray(state.active)
    lat = np.asarray(state.lateral)
    units = [i for i in range(len(active)) if active[i]]
    dist = {i: sum((x[k] - c[i, k]) ** 2 for k in range(len(x))) for i in units}
    order = sorted(units, key=lambda i: dist[i])
    bmu, sec = order[0], order[1]
    nh = [bmu] + [j for j in units if j != bmu and lat[bmu, j] != 0]
    rbf = {i: np.exp(-dist[i] / d**2) for i in nh}
    total = sum(rbf.values())
    act = np.zeros(len(active))
    for i in nh:
        act[i] = rbf[i] / total
    out = {
        k: sum(act[i] * np.asarray(v, np.float64)[i] for i in nh) for k, v in state.outputs.items()
    }
    return bmu, sec, sorted(nh), act, out


P = net.DCSParams.create(d=0.5)


@pytest.mark.parametrize("seed", range(5))
def test_forward_matches_numpy_loops(seed):
    state = random_net(seed)
    x = np.random.default_rng(100 + seed).random(3)
    bmu, sec, nh, act, out = np_forward(state, x, 0.5)
    fwd = jax.jit(net.forward)(state, x, P)
    assert int(fwd.bmu) == bmu and int(fwd.second) == sec
    assert sorted(np.flatnonzero(np.asarray(fwd.nh)).tolist()) == nh
    np.testing.assert_allclose(np.asarray(fwd.act), act, rtol=1e-5, atol=1e-7)
    y = net.readout(state, fwd.act)
    np.testing.assert_allclose(np.asarray(y["y"]), out["y"], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(float(y["v"]), out["v"], rtol=1e-5, atol=1e-6)


def test_far_stimulus_stays_finite_and_normalized():
    # 40 units away: exp(-1600/0.25) underflows to 0 in any float; the shifted form does not.
    state = random_net(1)
    x = np.full(3, 40.0)
    fwd = net.forward(state, x, P)
    a = np.asarray(fwd.act)
    assert np.all(np.isfinite(a)) and abs(a.sum() - 1) < 1e-6
    # Far away, the nearest unit dominates by a factor exp(-(d_j^2 - d_bmu^2)/d^2).
    c = np.asarray(state.centers, np.float64)
    d2 = ((x - c[:8]) ** 2).sum(1)
    nh = np.flatnonzero(np.asarray(fwd.nh))
    expect = np.exp(-(d2[nh] - d2.min()) / 0.25)
    np.testing.assert_allclose(a[nh], expect / expect.sum(), rtol=1e-3, atol=1e-6)


def test_empty_network_gives_zero_activation():
    fwd = net.forward(net.init(CFG), np.zeros(3), P)
    assert not bool(fwd.any_active) and float(jnp.sum(fwd.act)) == 0.0


def test_hebbian_hand_case():
    cfg = net.DCSConfig(n_max=5, dim=1, outputs={"y": 1})
    lat = np.array(
        [
            [0, 0.5, 0.06, 0.0, 0.3],
            [0.5, 0, 0, 0, 0],
            [0.2, 0, 0, 0.7, 0],
            [0, 0, 0.7, 0, 0],
            [0.3, 0, 0, 0, 0],
        ]
    )
    state = net.from_prototypes(
        cfg, [[0.0], [1.0], [0.1], [3.0], [-0.5]], {"y": np.zeros((5, 1))}, lat
    )
    p = net.DCSParams.create(alpha=0.8, theta=0.1)
    fwd = net.forward(state, [0.04], p)  # bmu 0, second 2
    assert (int(fwd.bmu), int(fwd.second)) == (0, 2)
    new = np.asarray(net.hebbian(state, fwd, p).lateral)
    expect = lat.copy()
    expect[0] = [0, 0.4, 1.0, 0, 0.24]  # decayed by alpha; (0,2) set to 1
    expect[2, 0] = 1.0  # symmetric set
    np.testing.assert_allclose(new, expect, atol=1e-7)
    # Deletion: 0.3 * 0.8^n < theta = 0.1 first at n = 5; 0.5 * 0.8^n first at n = 8.
    s = state
    rows = []
    for _ in range(8):
        s = net.hebbian(s, net.forward(s, [0.04], p), p)
        rows.append(np.asarray(s.lateral)[0])
    assert rows[3][4] == pytest.approx(0.3 * 0.8**4) and rows[4][4] == 0.0
    assert rows[6][1] == pytest.approx(0.5 * 0.8**7) and rows[7][1] == 0.0
    assert all(r[2] == 1.0 for r in rows)  # the refreshed connection stays
    # Only the bmu's row decays: unit 4 still points at unit 0 (no dead neurons by others).
    assert np.asarray(s.lateral)[4, 0] == pytest.approx(0.3)


def test_hebbian_noop_with_one_unit():
    cfg = net.DCSConfig(n_max=3, dim=1, outputs={"y": 1})
    s = net.from_prototypes(cfg, [[0.0]], {"y": [[1.0]]})
    new = net.hebbian(s, net.forward(s, [0.3], P), P)
    assert np.all(np.asarray(new.lateral) == 0)


def test_kohonen_plain_modulated_and_frozen():
    cfg = net.DCSConfig(n_max=4, dim=2, outputs={"y": 1})
    lat = np.array([[0, 1, 0], [1, 0, 0], [0, 0, 0]], float)
    c = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 5.0]])
    s = net.from_prototypes(cfg, c, {"y": np.zeros((3, 1))}, lat, resource=[3.0, 1.0, 7.0])
    p = net.DCSParams.create(eps_b=0.5, eps_n=0.1)
    x = np.array([0.2, 0.4])
    fwd = net.forward(s, x, p)
    plain = np.asarray(net.kohonen(s, x, fwd, p, "plain").centers)
    np.testing.assert_allclose(plain[0], c[0] + 0.5 * (x - c[0]), atol=1e-6)
    np.testing.assert_allclose(plain[1], c[1] + 0.1 * (x - c[1]), atol=1e-6)
    np.testing.assert_allclose(plain[2], c[2])  # not in Nh(bmu)
    m = 1 - 1.0 / 3.0  # tau_bmu = 3, mean neighbour resource = 1
    assert float(net.modulation(s, fwd)) == pytest.approx(m)
    mod = np.asarray(net.kohonen(s, x, fwd, p, "modulated").centers)
    np.testing.assert_allclose(mod[0], c[0] + m * 0.5 * (x - c[0]), atol=1e-6)
    frozen = net.DCSParams.create(eps_b=0.0, eps_n=0.0)
    np.testing.assert_allclose(np.asarray(net.kohonen(s, x, fwd, frozen).centers)[:3], c)


def test_resource_decays_then_accumulates():
    s = random_net(2)
    p = net.DCSParams.create(resource_decay=0.9)
    new = net.accumulate_resource(s, 3, 2.5, p)
    expect = np.asarray(s.resource) * 0.9
    expect[3] += 2.5
    np.testing.assert_allclose(np.asarray(new.resource), expect, rtol=1e-6)


def _assert_same(a, b):
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_insertion_at_capacity_is_a_noop_with_flag():
    cfg = net.DCSConfig(n_max=4, dim=3, outputs={"y": 2, "v": ()})
    full = random_net(3, k=4, cfg=cfg)
    p = net.DCSParams.create(err_threshold=1e-3, act_threshold=0.99)
    y = {"y": jnp.ones(2), "v": jnp.ones(())}
    s1, i1 = net.insert_prototype(full, jnp.full(3, 9.0), y, p)
    s2, i2 = net.insert_error_driven(full, p)
    fwd = net.forward(full, jnp.full(3, 9.0), p)
    s3, i3 = net.insert_distance_driven(full, jnp.full(3, 9.0), fwd, p)
    for s, i in [(s1, i1), (s2, i2), (s3, i3)]:
        assert not bool(i.inserted)
        _assert_same(s, full)
    # One slot free: the same calls insert into exactly that slot.
    part = random_net(3, k=3, cfg=cfg)
    s4, i4 = net.insert_prototype(part, jnp.full(3, 9.0), y, p)
    assert bool(i4.inserted) and int(i4.slot) == 3 and int(s4.n_units) == 4


@pytest.mark.parametrize("seed", range(4))
def test_one_shot_prototype_is_exact_with_overlap(seed):
    rng = np.random.default_rng(seed)
    state = random_net(seed, density=0.7)
    p = net.DCSParams.create(d=1.0)  # wide: strong overlap, theta_r != y
    x = rng.random(3) * 0.5
    y = {"y": jnp.asarray(rng.normal(size=2) * 3), "v": jnp.asarray(rng.normal())}
    before = net.predict(state, x, p)
    new, ins = jax.jit(net.insert_prototype)(state, x, y, p)
    assert bool(ins.inserted)
    out = net.predict(new, x, p)
    np.testing.assert_allclose(np.asarray(out["y"]), np.asarray(y["y"]), atol=2e-5)
    np.testing.assert_allclose(float(out["v"]), float(y["v"]), atol=2e-5)
    # Overlap is real: the naive theta_r = y would not be exact.
    assert not np.allclose(np.asarray(new.outputs["y"][ins.slot]), np.asarray(y["y"]), atol=1e-3)
    assert not np.allclose(np.asarray(before["y"]), np.asarray(y["y"]), atol=1e-3)


def test_distance_driven_keeps_output_continuous():
    state = random_net(4)
    p = net.DCSParams.create(d=0.3, act_threshold=0.2)
    far = jnp.array([0.5, 0.5, 1.6])  # rbf_bmu well below 0.2
    fwd = net.forward(state, far, p)
    assert float(fwd.rbf_bmu) < 0.2
    new, ins = net.insert_distance_driven(state, far, fwd, p)
    assert bool(ins.inserted)
    np.testing.assert_allclose(np.asarray(new.centers[ins.slot]), np.asarray(far))
    for k in ("y", "v"):
        np.testing.assert_allclose(
            np.asarray(net.predict(new, far, p)[k]),
            np.asarray(net.readout(state, fwd.act)[k]),
            atol=1e-5,
        )
    near = state.centers[0] + 0.01
    _, ins2 = net.insert_distance_driven(state, near, net.forward(state, near, p), p)
    assert not bool(ins2.inserted)


def test_error_driven_insertion_hand_case():
    cfg = net.DCSConfig(n_max=5, dim=2, outputs={"y": 1})
    c = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    lat = np.array([[0, 1, 1], [1, 0, 0], [1, 0, 0]], float)
    s = net.from_prototypes(cfg, c, {"y": [[0.0], [2.0], [5.0]]}, lat, resource=[4.0, 1.0, 0.5])
    p = net.DCSParams.create(err_threshold=3.0)
    new, ins = net.insert_error_driven(s, p)
    assert bool(ins.inserted) and int(ins.slot) == 3
    g = 1.0 / 5.0  # l = 0 (tau 4), n = 1 (largest neighbour resource, 1)
    np.testing.assert_allclose(np.asarray(new.centers[3]), [g, 0.0], atol=1e-6)
    assert float(new.outputs["y"][3, 0]) == pytest.approx(2.0 * g)
    dl, dn = 0.5 * (1 - g) * 4.0, 0.5 * g * 1.0
    np.testing.assert_allclose(
        np.asarray(new.resource)[:4], [4.0 - dl, 1.0 - dn, 0.5, dl + dn], rtol=1e-6
    )
    L = np.asarray(new.lateral)
    assert L[0, 1] == 0 and L[1, 0] == 0  # l-n cut
    assert L[3, 0] == L[0, 3] == L[3, 1] == L[1, 3] == 1  # r-l, r-n
    assert L[0, 2] == 1  # untouched
    # Below threshold: nothing happens.
    _, ins2 = net.insert_error_driven(s, net.DCSParams.create(err_threshold=5.0))
    assert not bool(ins2.inserted)


def np_supervised_step(state, x, t, lr, p):
    """One supervised step (update, resource, Hebbian, plain Kohonen) as NumPy loops."""
    bmu, sec, nh, act, out = np_forward(state, x, float(p.d))
    c = np.asarray(state.centers, np.float64).copy()
    th = np.asarray(state.outputs["y"], np.float64).copy()
    lat = np.asarray(state.lateral, np.float64).copy()
    res = np.asarray(state.resource, np.float64).copy()
    err = out["y"] - t
    for j in nh:
        th[j] -= lr * act[j] * err
    res *= float(p.resource_decay)
    res[bmu] += float(np.sum(err**2))
    for j in range(len(lat)):
        if j != sec:
            lat[bmu, j] *= float(p.alpha)
            if lat[bmu, j] < float(p.theta):
                lat[bmu, j] = 0.0
    lat[bmu, sec] = lat[sec, bmu] = 1.0
    for j in nh:
        eps = float(p.eps_b) if j == bmu else float(p.eps_n)
        c[j] += eps * (x - c[j])
    return c, th, lat, res


def test_supervised_step_matches_numpy_reference():
    cfg = net.DCSConfig(n_max=10, dim=3, outputs={"y": 2})
    rng = np.random.default_rng(7)
    k = 7
    lat = (rng.random((k, k)) < 0.5) * rng.uniform(0.1, 1.0, (k, k))
    s = net.from_prototypes(
        cfg, rng.random((k, 3)), {"y": rng.normal(size=(k, 2))}, lat, rng.random(k)
    )
    dp = net.DCSParams.create(
        d=0.6,
        alpha=0.7,
        theta=0.3,
        eps_b=0.1,
        eps_n=0.02,
        resource_decay=0.95,
        err_threshold=1e6,
        act_threshold=0.0,
    )
    sp = SupervisedParams.create(learning_rate=0.3, dcs=dp)
    learner = Supervised(cfg)
    x, t = rng.random(3), rng.normal(size=2)
    st, _ = jax.jit(learner.step)(learner.init(s), x, t, sp)
    c, th, L, res = np_supervised_step(s, x, t, 0.3, dp)
    np.testing.assert_allclose(np.asarray(st.net.centers)[:k], c[:k], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.asarray(st.net.outputs["y"])[:k], th[:k], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.asarray(st.net.lateral)[:k, :k], L[:k, :k], atol=1e-6)
    np.testing.assert_allclose(np.asarray(st.net.resource)[:k], res[:k], rtol=1e-5)


def test_jit_and_vmap_equal_unbatched():
    states = [random_net(s) for s in range(3)]
    params = [net.DCSParams.create(d=d, alpha=a) for d, a in [(0.3, 0.9), (0.5, 0.7), (0.8, 0.5)]]
    xs = np.random.default_rng(0).random((3, 3)).astype(np.float32)

    def step(state, x, p):
        fwd = net.forward(state, x, p)
        s = net.hebbian(state, fwd, p)
        s = net.kohonen(s, x, fwd, p)
        s, _ = net.insert_error_driven(s, p.replace(err_threshold=jnp.float32(0.5)))
        return s, net.readout(state, fwd.act)

    batched = jax.vmap(step)(
        jax.tree.map(lambda *v: jnp.stack(v), *states),
        jnp.asarray(xs),
        jax.tree.map(lambda *v: jnp.stack(v), *params),
    )
    jitted = jax.jit(step)
    for i in range(3):
        single = step(states[i], xs[i], params[i])
        for a, b, c in zip(
            jax.tree.leaves(single),
            jax.tree.leaves(jax.tree.map(lambda v, i=i: v[i], batched)),
            jax.tree.leaves(jitted(states[i], xs[i], params[i])),
        ):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-6, atol=1e-6)
            np.testing.assert_allclose(np.asarray(a), np.asarray(c), rtol=1e-6, atol=1e-6)


def test_no_recompilation_when_hyperparameters_change():
    traces = []
    learner = Supervised(net.DCSConfig(n_max=16, dim=2, outputs={"y": 1}))

    @jax.jit
    def fit(state, xs, ys, params):
        traces.append(1)  # runs only while tracing
        return learner.fit(state, xs, ys, params)

    xs = np.random.default_rng(0).random((50, 2)).astype(np.float32)
    ys = xs.sum(1, keepdims=True)
    for lr, d, thr in [(0.1, 0.2, 1.0), (0.5, 0.1, 0.01), (0.05, 0.3, 3.0)]:
        p = SupervisedParams.create(
            learning_rate=lr, insert_interval=7.0, dcs=net.DCSParams.create(d=d, err_threshold=thr)
        )
        jax.block_until_ready(fit(learner.init(), xs, ys, p))
    assert len(traces) == 1
    assert fit._cache_size() == 1


def np_best_two(sq, active):
    """First index of the smallest and of the second-smallest active distance (loops)."""
    units = [i for i in range(len(sq)) if active[i]]
    if not units:
        return 0, 0
    b = min(units, key=lambda i: (sq[i], i))
    rest = [i for i in units if i != b]
    s = min(rest, key=lambda i: (sq[i], i)) if rest else 0
    return b, s


@pytest.mark.parametrize("seed", range(6))
def test_best_two_first_index_on_ties_and_masks(seed):
    """bmu / second (eq. 3) from the plain-reduction argmin: ties go to the first index,
    inactive slots never win, and one or no active unit gives the documented defaults."""
    rng = np.random.default_rng(seed)
    n = 16
    for trial in range(40):
        sq = rng.integers(0, 4, n).astype(np.float32)  # many ties
        active = rng.random(n) < [0.0, 0.07, 0.5, 0.9][trial % 4]
        state = net.init(net.DCSConfig(n_max=n, dim=2)).replace(active=jnp.asarray(active))
        bmu, sec, has2, any1 = jax.jit(net.best_two)(state, jnp.asarray(sq))
        want_b, want_s = np_best_two(sq, active)
        assert (int(bmu), int(sec)) == (want_b, want_s), (sq, active)
        assert bool(any1) == (active.sum() >= 1) and bool(has2) == (active.sum() >= 2)
        # and exactly what jnp.argmin gives
        masked = np.where(active, sq, np.inf)
        assert int(bmu) == int(np.argmin(masked))


def test_sq_distances_match_float64_for_small_and_large_dims():
    """The written-out sum over a small input dimension and ``jnp.sum`` over a large one both
    give the squared distances to float32 rounding (XLA may contract the terms into fused
    multiply-adds, so exact float32 equality with a NumPy sum is not promised)."""
    rng = np.random.default_rng(3)
    for dim in (1, 3, 8, 16, 17, 40):
        cfg = net.DCSConfig(n_max=7, dim=dim)
        c = rng.normal(size=(7, dim)).astype(np.float32)
        x = rng.normal(size=dim).astype(np.float32)
        state = net.init(cfg).replace(centers=jnp.asarray(c))
        got = np.asarray(jax.jit(net.sq_distances)(state, jnp.asarray(x)))
        want = ((c.astype(np.float64) - x) ** 2).sum(1)
        np.testing.assert_allclose(got, want, rtol=1e-6 * dim)
