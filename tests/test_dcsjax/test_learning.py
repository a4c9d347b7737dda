"""Probe problems that must converge: supervised regression and topology preservation."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dcsjax import broadcast, probes, topology

T = 60_000


def _bump_data(seed, n=T):
    x = probes.uniform_square(n, seed=seed)
    return x, probes.bump_function(x)[:, None].astype(np.float32)


def _rmse(learner, state, params, seed=99):
    xt = probes.uniform_square(4000, seed=seed)
    pred = np.asarray(learner.predict(state, jnp.asarray(xt), params))[:, 0]
    return float(np.sqrt(np.mean((pred - probes.bump_function(xt)) ** 2)))


@pytest.mark.slow
def test_supervised_probe_beats_an_rbf_grid():
    """Threshold: RMSE < 0.03 (the function spans [0, 1.3]) with at most 40 units, while a
    normalized-RBF grid with least-squares optimal weights needs more than 2.5x the units
    for the same RMSE."""
    learner, grow, tune = probes.supervised_probe_setup(n_max=40)
    fit = jax.jit(learner.fit)
    s, _ = fit(learner.init(), *_bump_data(0), grow)
    s, _ = fit(s, *_bump_data(1), tune)
    assert fit._cache_size() == 1  # the tuning phase reused the compiled program
    rmse = _rmse(learner, s, tune)
    units = int(s.net.n_units)
    assert units <= 40 and rmse < 0.03, (units, rmse)
    k = next(k for k in range(4, 30) if probes.rbf_grid_rmse(k) <= rmse)
    assert k * k > 2.5 * units, (k * k, units, rmse)


def test_supervised_vmapped_learning_rates():
    """A batch of networks with different learning rates in one vmapped program: each equals
    its own unbatched run, and the error falls for every rate."""
    learner, grow, _ = probes.supervised_probe_setup(n_max=24)
    lrs = jnp.array([0.05, 0.2, 0.6])
    batch = broadcast(grow, 3).replace(learning_rate=lrs)
    xs, ys = _bump_data(3, n=6000)
    init = broadcast(learner.init(), 3)
    fit = jax.jit(jax.vmap(learner.fit, in_axes=(0, None, None, 0)))
    states, errs = fit(init, xs, ys, batch)
    for i, lr in enumerate(np.asarray(lrs)):
        single, e1 = jax.jit(learner.fit)(learner.init(), xs, ys, grow.replace(learning_rate=lr))
        np.testing.assert_allclose(np.asarray(errs[i]), np.asarray(e1), rtol=1e-4, atol=1e-6)
        e = np.asarray(errs[i])
        assert e[-1000:].mean() < 0.5 * e[:500].mean(), (lr, e[:500].mean(), e[-1000:].mean())
    # Different rates really give different networks.
    assert not np.allclose(
        np.asarray(states.net.outputs["y"][0]), np.asarray(states.net.outputs["y"][2])
    )


@pytest.mark.parametrize(
    "name, n_max, components, min_recall",
    [("ring", 30, 1, 0.95), ("two_shapes", 40, 2, 0.95), ("three_squares", 60, 2, 0.9)],
)
def test_topology_preservation(name, n_max, components, min_recall):
    """Thresholds: the learned (mutual) edges match the induced Delaunay graph of the final
    centers on a dense sample with precision >= 0.95 and recall >= 0.95 (0.9 on the filled
    squares, whose rarest Delaunay pairs sit on tiny Voronoi borders and decay between
    refreshes); the live units' graph has as many connected components as the manifold."""
    data = getattr(probes, name)
    vq, params = probes.vq_probe_setup(n_max=n_max)
    s, qe = jax.jit(vq.fit)(vq.init(), data(60_000, seed=0), params)
    rep = topology.compare(s.net, data(100_000, seed=1))
    assert rep.n_units >= 10
    assert rep.precision >= 0.95 and rep.recall >= min_recall, str(rep)
    assert rep.components == components, str(rep)
    qe = np.asarray(qe)
    assert qe[-2000:].mean() < 0.5 * qe[100:2100].mean()  # quantization error falls


def test_ring_graph_is_a_cycle():
    """On a thin ring the induced Delaunay graph is one cycle: every live unit has exactly two
    learned neighbours."""
    vq, params = probes.vq_probe_setup(n_max=30)
    s, _ = jax.jit(vq.fit)(vq.init(), probes.ring(40_000, seed=0), params)
    live = topology.live_units(s.net, probes.ring(100_000, seed=1))
    edges = [e for e in topology.undirected_edges(s.net).tolist() if set(e) <= set(live)]
    deg = np.bincount(np.asarray(edges).ravel(), minlength=30)[live]
    assert np.all(deg == 2), deg
