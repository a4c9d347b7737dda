"""Two-sample tests and effect sizes: :func:`welch_test`, :func:`mann_whitney` and
:func:`probability_of_improvement` (with a bootstrap CI)."""

from __future__ import annotations

import math

import numpy as np
from scipy import stats as _st

from dcsjax.stats.base import (
    NAN_POLICIES,
    Estimate,
    TestResult,
    check_confidence,
    need,
    sample_1d,
)
from dcsjax.stats.resampling import (
    CHUNK_ELEMENTS,
    bootstrap_interval,
    check_resampling,
    make_rng,
    resample,
)
from dcsjax.validation import ConfigError, check_choice

__all__ = ["mann_whitney", "probability_of_improvement", "welch_test"]


def welch_test(a, b, confidence: float = 0.95, nan_policy: str = "raise") -> TestResult:
    """Welch's two-sample t test (unequal variances), two-sided, for one scalar per seed.

    ``t = (mean_a - mean_b) / se`` with ``se^2 = s_a^2/n_a + s_b^2/n_b``; Welch--Satterthwaite
    ``df = se^4 / ((s_a^2/n_a)^2/(n_a-1) + (s_b^2/n_b)^2/(n_b-1))``; ``p = 2 P(T_df > |t|)``;
    the CI of the mean difference is ``diff +- t_{df, 1-alpha/2} se``. With both samples
    constant, t is +-inf (p = 0) or NaN (equal means).
    """
    confidence = check_confidence(confidence)
    check_choice("nan_policy", nan_policy, NAN_POLICIES)
    xa = sample_1d("a", a, nan_policy)
    xb = sample_1d("b", b, nan_policy)
    na, nb = xa.size, xb.size
    va, vb = xa.var(ddof=1) / na, xb.var(ddof=1) / nb
    diff = float(xa.mean() - xb.mean())
    se = math.sqrt(va + vb)
    with np.errstate(all="ignore"):
        t = np.float64(diff) / np.float64(se)
        df = (va + vb) ** 2 / (np.float64(va) ** 2 / (na - 1) + np.float64(vb) ** 2 / (nb - 1))
    p = float(2 * _st.t.sf(abs(t), df)) if np.isfinite(df) else (0.0 if np.isinf(t) else np.nan)
    half = float(_st.t.ppf(0.5 + confidence / 2, df) * se) if se > 0 else 0.0
    ci = Estimate(diff, diff - half, diff + half, confidence, "welch", (int(na), int(nb)))
    return TestResult(
        "welch", float(t), p, diff, "mean(a) - mean(b)", (int(na), int(nb)), float(df), ci
    )


def _u_distribution(m: int, n: int) -> np.ndarray:
    """Exact null distribution of U (no ties): ``P(U = u)`` for ``u = 0..m n``, from the
    recursion on the largest value: ``p_{m,n}(u) = m/(m+n) p_{m-1,n}(u-n) + n/(m+n)
    p_{m,n-1}(u)``."""
    if m > n:
        m, n = n, m  # U's distribution is the same for (m, n) and (n, m)
    prev = [np.ones(1) for _ in range(n + 1)]  # i = 0 a-values: U = 0
    for i in range(1, m + 1):
        cur = [np.ones(1)]  # j = 0 b-values: U = 0
        for j in range(1, n + 1):
            p = np.zeros(i * j + 1)
            p[j : j + prev[j].size] += i / (i + j) * prev[j]
            p[: cur[j - 1].size] += j / (i + j) * cur[j - 1]
            cur.append(p)
        prev = cur
    return prev[n]


def mann_whitney(a, b, method: str = "auto", nan_policy: str = "raise") -> TestResult:
    """Mann--Whitney U test (two-sided) with the common-language effect size.

    ``U = R_a - n_a (n_a + 1) / 2`` (``R_a``: sum of the mid-ranks of ``a`` in the pooled
    sample) ``= #{a_i > b_j} + 0.5 #{a_i = b_j}``; the effect size is ``U / (n_a n_b) =
    P(a > b) + 0.5 P(a = b)``. ``method="exact"`` uses the exact null distribution (no ties),
    ``"asymptotic"`` the normal approximation with tie and continuity corrections
    (``z = (|U - n_a n_b / 2| - 0.5) / sigma``, ``sigma^2 = n_a n_b / 12 ((N + 1) -
    sum(t^3 - t) / (N (N - 1)))``); ``"auto"`` [decision, as SciPy] is exact when a sample
    has at most 8 values and there are no ties.
    """
    check_choice("method", method, ("auto", "exact", "asymptotic"))
    check_choice("nan_policy", nan_policy, NAN_POLICIES)
    xa = sample_1d("a", a, nan_policy, at_least=1)
    xb = sample_1d("b", b, nan_policy, at_least=1)
    na, nb = xa.size, xb.size
    pooled = np.concatenate([xa, xb])
    ranks = _st.rankdata(pooled)
    u = float(ranks[:na].sum() - na * (na + 1) / 2)
    _, tie_counts = np.unique(pooled, return_counts=True)
    ties = bool(np.any(tie_counts > 1))
    if method == "auto":
        method = "exact" if min(na, nb) <= 8 and not ties else "asymptotic"
    if method == "exact":
        if ties:
            raise ConfigError("mann_whitney: method='exact' needs data without ties")
        dist = _u_distribution(na, nb)
        k = int(round(u))
        p = min(1.0, 2 * min(dist[: k + 1].sum(), dist[k:].sum()))
    else:
        big_n = na + nb
        tie_term = float(np.sum(tie_counts.astype(np.float64) ** 3 - tie_counts))
        var = na * nb / 12 * ((big_n + 1) - tie_term / (big_n * (big_n - 1)))
        if var <= 0:
            p = 1.0  # every value tied: no evidence either way
        else:
            z = (abs(u - na * nb / 2) - 0.5) / math.sqrt(var)
            p = min(1.0, float(2 * _st.norm.sf(z)))
    effect = u / (na * nb)
    return TestResult(
        "mann-whitney", u, float(p), effect, "P(a > b) + 0.5 P(a = b)", (int(na), int(nb))
    )


def probability_of_improvement(
    a,
    b,
    confidence: float = 0.95,
    n_resamples: int = 10_000,
    seed: int | np.random.Generator = 0,
    method: str = "percentile",
    nan_policy: str = "raise",
) -> Estimate:
    """``P(a > b) + 0.5 P(a = b)`` for one value per seed of ``a`` and of ``b`` (higher is
    better for ``a``), with a bootstrap CI (``a`` and ``b`` resampled independently).

    A resample is a pair of count vectors ``w_a``, ``w_b``; its value is
    ``w_a^T M w_b / (n_a n_b)`` with ``M_ij = [a_i > b_j] + 0.5 [a_i = b_j]``, one matrix
    product per chunk.
    """
    confidence = check_resampling(confidence, n_resamples, method, nan_policy)
    rng = make_rng(seed)
    xa = sample_1d("a", a, nan_policy, at_least=1)
    xb = sample_1d("b", b, nan_policy, at_least=1)
    if method == "bca":
        need("a", xa.size)
        need("b", xb.size)
    na, nb = xa.size, xb.size
    m = (xa[:, None] > xb[None, :]) + 0.5 * (xa[:, None] == xb[None, :])
    theta = float(m.mean())

    def counts(idx: np.ndarray, n: int) -> np.ndarray:
        rows = np.arange(idx.shape[0])[:, None] * n
        return np.bincount((rows + idx).ravel(), minlength=idx.size).reshape(idx.shape)

    def draw(r, size):
        wa = counts(r.integers(0, na, size=(size, na)), na).astype(np.float64)
        wb = counts(r.integers(0, nb, size=(size, nb)), nb).astype(np.float64)
        return np.sum((wa @ m) * wb, axis=-1) / (na * nb)

    def jack():
        total = m.sum()
        return [
            (total - m.sum(axis=1)) / ((na - 1) * nb),
            (total - m.sum(axis=0)) / (na * (nb - 1)),
        ]

    boot = resample(draw, rng, n_resamples, CHUNK_ELEMENTS // (2 * (na + nb)))
    low, high, used = bootstrap_interval(theta, boot, jack, confidence, method)
    return Estimate(theta, float(low), float(high), confidence, used, (int(na), int(nb)))
