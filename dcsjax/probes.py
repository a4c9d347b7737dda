"""Probe problems with known answers, shared by the tests, the demo and the notebooks.

* :func:`bump_function` — a smooth 2-D function on [0, 1]² whose detail is concentrated in one
  place (a narrow bump on a gentle saddle): a uniform RBF grid must be fine everywhere to fit
  it, a growing DCS puts its units where the error is.
* :func:`rbf_grid_rmse` — the independent baseline: a k×k grid of normalized Gaussians (width =
  grid spacing) with least-squares optimal output weights.
* :func:`ring`, :func:`two_shapes`, :func:`three_squares` — samples from manifolds with known
  topology for the topology-preservation checks.
"""

from __future__ import annotations

import numpy as np

BUMP_CENTER = (0.7, 0.3)
BUMP_WIDTH2 = 0.003  # exp(-r^2 / 0.003): a bump of radius ~0.05


def bump_function(x: np.ndarray) -> np.ndarray:
    """``f(x) = 0.3·x₁x₂ + exp(−‖x − (0.7, 0.3)‖²/0.003)`` on [0, 1]²."""
    x = np.asarray(x)
    r2 = (x[..., 0] - BUMP_CENTER[0]) ** 2 + (x[..., 1] - BUMP_CENTER[1]) ** 2
    return 0.3 * x[..., 0] * x[..., 1] + np.exp(-r2 / BUMP_WIDTH2)


def uniform_square(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).random((n, 2)).astype(np.float32)


def rbf_grid_rmse(
    k: int, fn=bump_function, n_fit: int = 8000, n_test: int = 4000, seed: int = 1
) -> float:
    """Test RMSE of a k×k normalized-RBF grid on [0, 1]² with least-squares output weights."""
    g = np.stack(np.meshgrid(np.linspace(0, 1, k), np.linspace(0, 1, k)), -1).reshape(-1, 2)
    w2 = (1.0 / (k - 1)) ** 2

    def design(x):
        h = np.exp(-((x[:, None, :] - g[None]) ** 2).sum(-1) / w2)
        return h / h.sum(1, keepdims=True)

    rng = np.random.default_rng(seed)
    xf, xt = rng.random((n_fit, 2)), rng.random((n_test, 2))
    theta = np.linalg.lstsq(design(xf), fn(xf), rcond=None)[0]
    return float(np.sqrt(np.mean((design(xt) @ theta - fn(xt)) ** 2)))


def ring(n: int, seed: int = 0, center=(0.5, 0.5), r0: float = 0.35, r1: float = 0.4):
    """Uniform samples from an annulus (one component with one hole)."""
    rng = np.random.default_rng(seed)
    phi = rng.random(n) * 2 * np.pi
    r = np.sqrt(rng.uniform(r0**2, r1**2, n))
    return np.stack([center[0] + r * np.cos(phi), center[1] + r * np.sin(phi)], 1).astype(
        np.float32
    )


def _square(rng, n, lo, size):
    return lo + size * rng.random((n, 2))


def two_shapes(n: int, seed: int = 0) -> np.ndarray:
    """A ring and a separate filled square, far apart: two components."""
    rng = np.random.default_rng(seed)
    a = ring(n // 2, seed=seed, center=(0.3, 0.5), r0=0.15, r1=0.2)
    b = _square(rng, n - n // 2, np.array([0.75, 0.35]), 0.2)
    x = np.concatenate([a, b]).astype(np.float32)
    return x[rng.permutation(len(x))]


def three_squares(n: int, seed: int = 0) -> np.ndarray:
    """The DCS papers' manifold: three squares, two joined by a thin line, one apart."""
    rng = np.random.default_rng(seed)
    k = n // 7
    parts = [
        _square(rng, 2 * k, np.array([0.05, 0.55]), 0.3),
        _square(rng, 2 * k, np.array([0.65, 0.55]), 0.3),
        _square(rng, 2 * k, np.array([0.35, 0.05]), 0.3),
    ]
    t = rng.random(n - 6 * k)
    parts.append(np.stack([0.35 + 0.3 * t, 0.7 + 0.01 * rng.standard_normal(len(t))], 1))
    x = np.concatenate(parts).astype(np.float32)
    return x[rng.permutation(len(x))]


def supervised_probe_setup(n_max: int = 40, learning_rate=0.5):
    """The learner and hyper-parameters used by the tests and the demo for the bump probe:
    an online phase that grows the network, then a fine-tuning phase with smaller steps,
    frozen centers and no growth (the same compiled program: only values change)."""
    from dcsjax.network import DCSConfig, DCSParams
    from dcsjax.supervised import Supervised, SupervisedParams

    learner = Supervised(DCSConfig(n_max=n_max, dim=2, outputs={"y": 1}))
    common = dict(alpha=0.95, theta=0.05, resource_decay=0.9995, d=0.07)
    grow = SupervisedParams.create(
        learning_rate=learning_rate,
        insert_interval=100.0,
        dcs=DCSParams.create(
            eps_b=0.005, eps_n=0.0005, err_threshold=0.01, act_threshold=0.0003, **common
        ),
    )
    tune = SupervisedParams.create(
        learning_rate=0.05,
        insert_interval=100.0,
        dcs=DCSParams.create(eps_b=0.0, eps_n=0.0, err_threshold=1e9, act_threshold=0.0, **common),
    )
    return learner, grow, tune


def vq_probe_setup(n_max: int = 40):
    """Vector quantizer and hyper-parameters for the topology probes."""
    from dcsjax.network import DCSConfig, DCSParams
    from dcsjax.unsupervised import VectorQuantizer, VQParams

    vq = VectorQuantizer(DCSConfig(n_max=n_max, dim=2, outputs={}))
    params = VQParams.create(
        insert_interval=100.0,
        dcs=DCSParams.create(
            d=0.1,
            err_threshold=0.05,
            act_threshold=0.01,
            eps_b=0.02,
            eps_n=0.001,
            alpha=0.9,
            theta=0.05,
            resource_decay=0.995,
        ),
    )
    return vq, params
