"""dcsjax.stats against independent references: SciPy's bootstrap, tests and intervals,
hand-worked examples, textbook sample sizes, Monte-Carlo simulation and brute force."""

from __future__ import annotations

import math
import re
import warnings

import numpy as np
import pytest
from scipy import stats as sps

from dcsjax import stats as S
from dcsjax.validation import ConfigError


def _trim(x, axis=-1):
    return sps.trim_mean(x, 0.25, axis=axis)


STAT_FUNCS = {"mean": np.mean, "median": np.median, "iqm": _trim}
SCIPY_METHOD = {"percentile": "percentile", "bca": "BCa"}

# A skewed sample, so that BCa and percentile intervals differ clearly.
SKEWED = np.random.default_rng(7).lognormal(size=30)


# --------------------------------------------------------------------------------------------
# iqm and the result types
# --------------------------------------------------------------------------------------------


def test_iqm_hand_worked_and_vs_trim_mean():
    # 8 values: floor(0.25 * 8) = 2 cut at each end -> mean(3, 4, 5, 6)
    assert S.iqm([8, 1, 7, 2, 6, 3, 5, 4]) == pytest.approx(4.5)
    x = np.random.default_rng(0).normal(size=(7, 33))
    np.testing.assert_allclose(S.iqm(x, axis=1), sps.trim_mean(x, 0.25, axis=1))
    with pytest.raises(ConfigError, match="NaN"):
        S.iqm([1.0, np.nan, 2.0])


def test_estimate_and_testresult_str():
    e = S.Estimate(0.42, 0.31, 0.55, 0.95, "bca", 64)
    assert str(e) == "0.42 [0.31, 0.55] (95% bca, n=64)"
    e2 = S.Estimate(-1.5, -2.25, -0.75, 0.9, "percentile", (30, 31))
    assert str(e2) == "-1.5 [-2.25, -0.75] (90% percentile, n=30+31)"
    assert e2.as_dict() == {
        "value": -1.5,
        "low": -2.25,
        "high": -0.75,
        "confidence": 0.9,
        "method": "percentile",
        "n": [30, 31],
    }
    with pytest.raises(AttributeError):
        e.value = 1.0  # frozen
    r = S.welch_test([1.0, 2.0, 3.0, 4.0], [2.0, 3.0, 5.0, 6.0, 7.0])
    text = str(r)
    assert text.startswith("Welch t = ") and "df = " in text and "(95% welch, n=4+5)" in text
    assert str(S.mann_whitney([1, 2, 3], [4, 5, 6])).startswith("Mann-Whitney U = 0, p = ")


# --------------------------------------------------------------------------------------------
# bootstrap_ci
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "statistic, method",
    [("mean", "percentile"), ("mean", "bca"), ("iqm", "percentile"), ("iqm", "bca"),
     ("median", "percentile")],
)  # fmt: skip
def test_bootstrap_matches_scipy(statistic, method):
    x = SKEWED
    ours = S.bootstrap_ci(x, statistic, method=method, n_resamples=50_000, seed=1)
    ref = sps.bootstrap(
        (x,), STAT_FUNCS[statistic], method=SCIPY_METHOD[method], n_resamples=50_000, rng=2
    ).confidence_interval
    tol = 0.03 * (ref.high - ref.low)  # Monte-Carlo tolerance: 3 % of the interval width
    assert ours.value == pytest.approx(STAT_FUNCS[statistic](x))
    assert ours.low == pytest.approx(ref.low, abs=tol)
    assert ours.high == pytest.approx(ref.high, abs=tol)
    assert (ours.method, ours.n, ours.confidence) == (method, x.size, 0.95)
    if statistic == "mean":  # the comparison can tell BCa from percentile on this sample
        other = "percentile" if method == "bca" else "BCa"
        alt = sps.bootstrap((x,), np.mean, method=other, n_resamples=50_000, rng=2)
        gap = max(
            abs(alt.confidence_interval.low - ref.low),
            abs(alt.confidence_interval.high - ref.high),
        )
        assert gap > 3 * tol


def test_bootstrap_other_confidence_and_callable():
    x = SKEWED
    ours = S.bootstrap_ci(x, lambda v, axis: np.std(v, axis=axis), 0.8, 40_000, "bca", seed=3)
    ref = sps.bootstrap((x,), np.std, confidence_level=0.8, n_resamples=40_000, rng=4)
    tol = 0.03 * (ref.confidence_interval.high - ref.confidence_interval.low)
    assert ours.low == pytest.approx(ref.confidence_interval.low, abs=tol)
    assert ours.high == pytest.approx(ref.confidence_interval.high, abs=tol)
    # a callable without an axis argument is applied row by row and gives the same result
    slow = S.bootstrap_ci(x, lambda v: np.std(v), 0.8, 2_000, "bca", seed=3)
    fast = S.bootstrap_ci(x, lambda v, axis: np.std(v, axis=axis), 0.8, 2_000, "bca", seed=3)
    assert (slow.low, slow.high) == pytest.approx((fast.low, fast.high), rel=1e-12)


def test_bootstrap_uses_exactly_n_resamples():
    seen = []

    def recording_mean(v, axis=-1):
        seen.append(np.mean(v, axis=axis))
        return seen[-1]

    e = S.bootstrap_ci(np.arange(300.0), recording_mean, n_resamples=30_001, confidence=0.9)
    assert seen[0] == 149.5 and len(seen) > 2  # the estimate, then chunks of resamples
    boot = np.concatenate(seen[1:])
    assert boot.size == 30_001
    assert (e.low, e.high) == tuple(np.quantile(boot, [0.05, 0.95]))


def test_bootstrap_reproducible():
    x = SKEWED
    for method in ("percentile", "bca"):
        a = S.bootstrap_ci(x, "median", n_resamples=3000, method=method, seed=7)
        b = S.bootstrap_ci(x, "median", n_resamples=3000, method=method, seed=7)
        c = S.bootstrap_ci(x, "median", n_resamples=3000, method=method, seed=8)
        g = S.bootstrap_ci(
            x, "median", n_resamples=3000, method=method, seed=np.random.default_rng(7)
        )
        assert a == b == g
        assert (a.low, a.high) != (c.low, c.high)


def test_bootstrap_nd_matches_columns_and_nan_policy():
    x = np.random.default_rng(5).normal(size=(30, 3))
    est = S.bootstrap_ci(x, "mean", n_resamples=2000, method="bca", seed=9, axis=0)
    for j in range(3):
        col = S.bootstrap_ci(x[:, j], "mean", n_resamples=2000, method="bca", seed=9)
        assert (est.value[j], est.low[j], est.high[j]) == pytest.approx(
            (col.value, col.low, col.high), rel=1e-12
        )
    assert S.bootstrap_ci(x.T, n_resamples=2000, seed=9, axis=1).low == pytest.approx(
        S.bootstrap_ci(x, n_resamples=2000, seed=9).low
    )
    y = x[:, 0].copy()
    y[[3, 11]] = np.nan
    with pytest.raises(ConfigError, match=r"x contains 2 NaN.*nan_policy='omit'"):
        S.bootstrap_ci(y)
    om = S.bootstrap_ci(y, nan_policy="omit", n_resamples=2000, seed=1)
    ref = S.bootstrap_ci(y[np.isfinite(y)], n_resamples=2000, seed=1)
    assert om == ref and om.n == 28
    x[0, 1] = np.nan
    nd = S.bootstrap_ci(x, nan_policy="omit", n_resamples=500, seed=1)
    assert nd.n.tolist() == [30, 29, 30]
    assert str(nd).endswith("(95% percentile, n=[30 29 30])")


def test_bootstrap_coverage_normal():
    # 95 % intervals for the mean of N(3, 2^2) samples of 25 cover 3 in ~95 % of repetitions
    rng = np.random.default_rng(123)
    data = rng.normal(3.0, 2.0, size=(200, 25))
    for method in ("percentile", "bca"):
        hits = [
            e.low <= 3.0 <= e.high
            for e in (S.bootstrap_ci(d, n_resamples=1000, method=method, seed=i)
                      for i, d in enumerate(data))
        ]  # fmt: skip
        assert 0.90 <= np.mean(hits) <= 0.98, (method, np.mean(hits))


def test_bootstrap_speed_shape_256():
    # 10,000 resamples of 256 values run as a few vectorized chunks (timed in the report)
    x = np.random.default_rng(0).normal(size=256)
    e = S.bootstrap_ci(x, "iqm", method="bca", seed=0)
    assert e.low < e.value < e.high and e.n == 256


def test_bca_falls_back_with_warning_when_undefined():
    # number of distinct values: every resample has fewer than the sample (almost surely), so
    # the estimate lies outside all resamples and BCa's z0 is infinite
    def distinct(v, axis=-1):
        return (np.diff(np.sort(v, axis=axis), axis=axis) > 0).sum(axis=axis) + 1

    x = np.arange(12.0)
    with pytest.warns(RuntimeWarning, match="BCa interval undefined"):
        e = S.bootstrap_ci(x, distinct, method="bca", n_resamples=500)
    assert e.method == "percentile" and e.value == 12 and e.high < 12


def test_constant_data_gives_degenerate_interval():
    for method in ("percentile", "bca"):
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            e = S.bootstrap_ci(np.full(10, 2.5), method=method, n_resamples=200)
        assert (e.value, e.low, e.high) == (2.5, 2.5, 2.5)


# --------------------------------------------------------------------------------------------
# difference_ci and probability_of_improvement
# --------------------------------------------------------------------------------------------


def _diff_mean(a, b, axis=-1):
    return np.mean(a, axis=axis) - np.mean(b, axis=axis)


@pytest.mark.parametrize("paired", [False, True])
@pytest.mark.parametrize("method", ["percentile", "bca"])
def test_difference_matches_scipy(paired, method):
    rng = np.random.default_rng(31)
    if paired:
        a = rng.gamma(2.0, size=30)
        b = rng.gamma(1.5, size=30) + 0.3 * a
    else:  # symmetric a, skewed b: BCa's acceleration comes mostly from b
        a, b = rng.normal(size=30), rng.lognormal(sigma=1.5, size=15)
    ours = S.difference_ci(a, b, paired=paired, method=method, n_resamples=40_000, seed=5)
    ref = sps.bootstrap(
        (a, b), _diff_mean, paired=paired, method=SCIPY_METHOD[method], n_resamples=40_000, rng=6
    ).confidence_interval
    tol = 0.03 * (ref.high - ref.low)
    assert ours.value == pytest.approx(a.mean() - b.mean())
    assert ours.low == pytest.approx(ref.low, abs=tol)
    assert ours.high == pytest.approx(ref.high, abs=tol)
    assert ours.n == (30 if paired else (30, 15))


def test_difference_paired_is_narrower_and_reproducible():
    rng = np.random.default_rng(4)
    base = rng.normal(size=40)
    a, b = base + 0.2 + 0.1 * rng.normal(size=40), base + 0.1 * rng.normal(size=40)
    p = S.difference_ci(a, b, paired=True, n_resamples=2000)
    u = S.difference_ci(a, b, paired=False, n_resamples=2000)
    assert p.high - p.low < 0.3 * (u.high - u.low)
    assert p == S.difference_ci(a, b, paired=True, n_resamples=2000)
    assert p != S.difference_ci(a, b, paired=True, n_resamples=2000, seed=1)
    med = S.difference_ci(a, b, statistic="median", n_resamples=500)
    assert med.value == pytest.approx(np.median(a) - np.median(b))
    b_nan = b.copy()
    b_nan[5] = np.nan
    om = S.difference_ci(a, b_nan, paired=True, nan_policy="omit", n_resamples=500)
    assert om.n == 39 and om.value == pytest.approx(np.delete(a - b, 5).mean())


def _brute_poi(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    wins = sum((x > y) + 0.5 * (x == y) for x in a for y in b)
    return wins / (a.size * b.size)


def test_probability_of_improvement():
    rng = np.random.default_rng(8)
    a = rng.normal(size=25)
    same = S.probability_of_improvement(a, a.copy(), n_resamples=2000)
    assert same.value == 0.5 and same.low < 0.5 < same.high
    sep = S.probability_of_improvement(a + 100, a, n_resamples=2000)
    assert (sep.value, sep.low, sep.high) == (1.0, 1.0, 1.0)
    assert S.probability_of_improvement(a, a + 100, n_resamples=500).value == 0.0
    b = np.round(rng.normal(0.5, 1.0, size=18), 1)
    a1 = np.round(a, 1)  # ties count one half
    e = S.probability_of_improvement(a1, b, n_resamples=4000, seed=2)
    assert e.value == pytest.approx(_brute_poi(a1, b))
    assert e.n == (25, 18) and e.low < e.value < e.high
    assert e == S.probability_of_improvement(a1, b, n_resamples=4000, seed=2)
    # the matrix-product resampling equals the statistic recomputed on the same resamples
    ref = sps.bootstrap(
        (a1, b),
        lambda x, y, axis: np.mean(
            (x[..., :, None] > y[..., None, :]) + 0.5 * (x[..., :, None] == y[..., None, :]),
            axis=(-2, -1),
        ),
        method="percentile",
        n_resamples=4000,
        rng=3,
    ).confidence_interval
    tol = 0.05 * (ref.high - ref.low)
    assert (e.low, e.high) == pytest.approx((ref.low, ref.high), abs=tol)


def test_probability_of_improvement_bca_matches_scipy():
    rng = np.random.default_rng(12)
    a, b = rng.normal(0.9, 1.0, size=20), rng.exponential(size=16)

    def poi(x, y, axis=-1):
        return np.mean(x[..., :, None] > y[..., None, :], axis=(-2, -1))

    ours = S.probability_of_improvement(a, b, n_resamples=40_000, method="bca", seed=2)
    ref = sps.bootstrap((a, b), poi, n_resamples=40_000, rng=3).confidence_interval
    tol = 0.03 * (ref.high - ref.low)
    assert ours.method == "bca" and ours.value == pytest.approx(poi(a, b))
    assert (ours.low, ours.high) == pytest.approx((ref.low, ref.high), abs=tol)


# --------------------------------------------------------------------------------------------
# Welch and Mann-Whitney
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("confidence", [0.9, 0.95, 0.99])
def test_welch_matches_scipy(confidence):
    rng = np.random.default_rng(17)
    a, b = rng.normal(0.0, 1.0, size=12), rng.normal(0.8, 3.0, size=30)
    ours = S.welch_test(a, b, confidence=confidence)
    ref = sps.ttest_ind(a, b, equal_var=False)
    ci = ref.confidence_interval(confidence_level=confidence)
    assert ours.statistic == pytest.approx(ref.statistic, rel=1e-10)
    assert ours.df == pytest.approx(ref.df, rel=1e-10)
    assert ours.pvalue == pytest.approx(ref.pvalue, rel=1e-8)
    assert ours.effect == pytest.approx(a.mean() - b.mean())
    assert (ours.ci.low, ours.ci.high) == pytest.approx((ci.low, ci.high), rel=1e-8)
    assert ours.n == (12, 30) and ours.ci.confidence == confidence


@pytest.mark.parametrize(
    "na, nb, rounding, method",
    [(6, 7, None, "auto"), (5, 30, None, "auto"), (8, 8, None, "exact"), (20, 25, None, "auto"),
     (20, 25, 0, "auto"), (7, 9, 0, "asymptotic"), (40, 33, 1, "asymptotic")],
)  # fmt: skip
def test_mann_whitney_matches_scipy(na, nb, rounding, method):
    rng = np.random.default_rng(na * 100 + nb)
    a, b = rng.normal(size=na), rng.normal(0.4, 1.0, size=nb)
    if rounding is not None:  # ties
        a, b = np.round(a, rounding), np.round(b, rounding)
    ours = S.mann_whitney(a, b, method=method)
    ref = sps.mannwhitneyu(a, b, method=method)
    assert ours.statistic == pytest.approx(ref.statistic)
    assert ours.pvalue == pytest.approx(ref.pvalue, rel=1e-9)
    assert ours.effect == pytest.approx(_brute_poi(a, b))
    assert ours.n == (na, nb) and math.isnan(ours.df) and ours.ci is None


def test_mann_whitney_exact_with_ties_is_an_error():
    with pytest.raises(ConfigError, match="ties"):
        S.mann_whitney([1, 2, 2], [3, 4], method="exact")


# --------------------------------------------------------------------------------------------
# Rates
# --------------------------------------------------------------------------------------------

KN = [(0, 1), (0, 10), (1, 10), (5, 10), (10, 10), (3, 64), (40, 64), (64, 64), (17, 500)]


@pytest.mark.parametrize("confidence", [0.9, 0.95, 0.99])
def test_rate_intervals_match_binomtest(confidence):
    for k, n in KN:
        bt = sps.binomtest(k, n)
        cp = bt.proportion_ci(confidence_level=confidence, method="exact")
        wi = bt.proportion_ci(confidence_level=confidence, method="wilson")
        assert S.clopper_pearson_interval(k, n, confidence) == pytest.approx(
            (cp.low, cp.high), abs=1e-10
        )
        assert S.wilson_interval(k, n, confidence) == pytest.approx((wi.low, wi.high), abs=1e-10)


def test_rate():
    learned = np.array([1, 1, 0, 1, 0, 1, 1, 1], bool)
    e = S.rate(learned)
    assert (e.value, e.n, e.method) == (0.75, 8, "wilson")
    assert (e.low, e.high) == pytest.approx(S.wilson_interval(6, 8))
    cp = S.rate(6, 8, method="clopper-pearson", confidence=0.9)
    assert (cp.low, cp.high) == pytest.approx(S.clopper_pearson_interval(6, 8, 0.9))
    assert S.rate(np.int64(6), 8.0).value == 0.75  # integral floats are accepted as counts
    f = learned.astype(float)
    f[2] = np.nan
    with pytest.raises(ConfigError, match="NaN"):
        S.rate(f)
    assert S.rate(f, nan_policy="omit").n == 7
    with pytest.raises(ConfigError, match="0/1"):
        S.rate([0, 1, 2])
    with pytest.raises(ConfigError, match=r"k = 9 is out of range.*\[0, n=8\]"):
        S.rate(9, 8)
    with pytest.raises(ConfigError, match="successes = 2.5 has the wrong type"):
        S.wilson_interval(2.5, 8)


# --------------------------------------------------------------------------------------------
# Multiple comparisons
# --------------------------------------------------------------------------------------------


def test_holm_hand_worked():
    # sorted: 0.005*4 = 0.02, 0.01*3 = 0.03, 0.03*2 = 0.06, 0.04*1 = 0.04 -> running max 0.06
    rej, adj = S.holm([0.01, 0.04, 0.03, 0.005], alpha=0.05)
    np.testing.assert_allclose(adj, [0.03, 0.06, 0.06, 0.02])
    assert rej.tolist() == [True, False, False, True]
    rej, adj = S.holm([0.5, 0.9], alpha=0.05)
    np.testing.assert_allclose(adj, [1.0, 1.0])


def _holm_by_definition(p, alpha):
    order = np.argsort(p)
    m, rej = len(p), np.zeros(len(p), bool)
    for i, j in enumerate(order):
        if p[j] > alpha / (m - i):
            break
        rej[j] = True
    return rej


def _bh_by_definition(p, alpha):
    order = np.argsort(p)
    m = len(p)
    ok = [i for i in range(m) if p[order[i]] <= (i + 1) * alpha / m]
    rej = np.zeros(m, bool)
    if ok:
        rej[order[: max(ok) + 1]] = True
    return rej


def test_holm_and_bh_against_definitions_and_scipy():
    rng = np.random.default_rng(99)
    for _ in range(20):
        p = np.concatenate([rng.uniform(size=15), rng.uniform(0, 0.01, size=5)])
        for alpha in (0.01, 0.05, 0.2):
            assert S.holm(p, alpha)[0].tolist() == _holm_by_definition(p, alpha).tolist()
            assert (
                S.benjamini_hochberg(p, alpha)[0].tolist() == _bh_by_definition(p, alpha).tolist()
            )
        np.testing.assert_allclose(S.benjamini_hochberg(p)[1], sps.false_discovery_control(p))
    grid = rng.uniform(0, 0.1, size=(4, 6))
    for f in (S.holm, S.benjamini_hochberg):
        rej, adj = f(grid)
        flat_rej, flat_adj = f(grid.ravel())
        assert rej.shape == adj.shape == (4, 6)
        np.testing.assert_array_equal(adj, flat_adj.reshape(4, 6))
        np.testing.assert_array_equal(rej, flat_rej.reshape(4, 6))
    np.testing.assert_allclose(
        S.benjamini_hochberg(grid)[1], sps.false_discovery_control(grid.ravel()).reshape(4, 6)
    )


# --------------------------------------------------------------------------------------------
# Power and sample size
# --------------------------------------------------------------------------------------------


def test_seeds_needed_textbook_values():
    assert S.seeds_needed(0.5) == 64  # Cohen's d = 0.5, alpha 0.05, power 0.8
    assert S.seeds_needed(0.8) == 26
    assert S.seeds_needed(effect=1.0, sd=2.0) == 64  # a mean difference with a common sd
    assert S.seeds_needed(-0.8) == 26
    assert S.seeds_needed(0.5, power=0.9) == 86
    n = S.seeds_needed(0.5)
    assert S.power(n, 0.5) >= 0.8 > S.power(n - 1, 0.5)
    powers = [S.power(k, 0.5) for k in (2, 5, 10, 20, 40, 80, 160)]
    assert all(np.diff(powers) > 0) and powers[0] < 0.1 and powers[-1] > 0.99


@pytest.mark.parametrize("n, d", [(2, 3.0), (3, 2.0), (5, 1.2), (12, 0.7), (64, 0.5)])
def test_power_t_matches_integral(n, d):
    # T = (Z + delta) / sqrt(V / df), V ~ chi2(df): integrate P(|T| > t_c | V) over V's density
    from scipy.integrate import quad

    df = 2 * n - 2
    delta, tc = d * math.sqrt(n / 2), sps.t.ppf(0.975, df)

    def given_v(v):
        s = math.sqrt(v / df)
        return (sps.norm.sf(tc * s - delta) + sps.norm.cdf(-tc * s - delta)) * sps.chi2.pdf(v, df)

    want = quad(given_v, 0, np.inf, epsabs=1e-12, limit=200)[0]
    assert S.power(n, d) == pytest.approx(want, rel=1e-6)
    if n == 64:
        assert S.power(n, d) == pytest.approx(0.80146, abs=1e-5)  # the textbook 64-per-group


def test_power_t_matches_simulation():
    rng = np.random.default_rng(0)
    n, d, reps = 15, 0.8, 4000
    a = rng.normal(size=(reps, n))
    b = rng.normal(d, 1.0, size=(reps, n))
    sim = np.mean(sps.ttest_ind(a, b, axis=1).pvalue < 0.05)
    assert S.power(n, d) == pytest.approx(sim, abs=0.025)


def test_seeds_needed_proportions_closed_form():
    p1, p2 = 0.6, 0.8
    za, zb = sps.norm.ppf(0.975), sps.norm.ppf(0.8)
    pbar = 0.7
    num = za * math.sqrt(2 * pbar * (1 - pbar)) + zb * math.sqrt(p1 * (1 - p1) + p2 * (1 - p2))
    expected = math.ceil(num**2 / (p1 - p2) ** 2)
    assert expected == 82
    n = S.seeds_needed(test="proportions", p1=p1, p2=p2)
    assert n == expected == S.seeds_needed(test="proportions", p1=p2, p2=p1)
    assert S.power(n, test="proportions", p1=p1, p2=p2) >= 0.8
    assert S.power(n - 1, test="proportions", p1=p1, p2=p2) < 0.8
    assert S.seeds_needed(test="proportions", p1=0.1, p2=0.9) < S.seeds_needed(
        test="proportions", p1=0.5, p2=0.7
    )


# --------------------------------------------------------------------------------------------
# Learning curves
# --------------------------------------------------------------------------------------------


def test_moving_average_against_loop():
    x = np.random.default_rng(1).normal(size=(3, 20))
    x[1, 4:9] = np.nan
    ma = S.moving_average(x, 5, axis=1)
    for s in range(3):
        for t in range(20):
            win = x[s, max(0, t - 4) : t + 1]
            win = win[np.isfinite(win)]
            want = win.mean() if win.size else np.nan
            np.testing.assert_allclose(ma[s, t], want, equal_nan=True)


def test_learning_curve_band():
    rng = np.random.default_rng(2)
    x = rng.normal(size=(6, 50))
    x[5, 20:] = np.nan  # a diverged seed stops contributing
    out = S.learning_curve_band(x, window=10)
    ma = S.moving_average(x, 10, axis=1)
    np.testing.assert_allclose(out["band"], S.quantile_band(ma, (0.25, 0.5, 0.75), axis=0))
    np.testing.assert_allclose(out["band"][1, :20], np.median(ma[:, :20], axis=0))
    assert out["band"].shape == (3, 50) and out["q"].tolist() == [0.25, 0.5, 0.75]
    assert out["n"][:29].tolist() == [6] * 29 and out["n"][29:].tolist() == [5] * 21
    tr = S.learning_curve_band(x.T, window=10, q=0.5, axis_seed=1, axis_trial=0)
    np.testing.assert_allclose(tr["band"][0], out["band"][1])


# --------------------------------------------------------------------------------------------
# Bad input
# --------------------------------------------------------------------------------------------

X = np.arange(10.0)
BAD = [
    (lambda: S.bootstrap_ci(X, confidence=1.0), r"confidence = 1\.0 is out of range.*\(0\.0, 1\.0"),
    (lambda: S.bootstrap_ci(X, confidence=0), r"confidence = 0\.0 is out of range"),
    (lambda: S.bootstrap_ci(X, n_resamples=0), r"n_resamples = 0 is out of range.*\[1, inf\]"),
    (lambda: S.bootstrap_ci(X, n_resamples=10.5), r"n_resamples = 10\.5 has the wrong type"),
    (lambda: S.bootstrap_ci([]), r"x is empty"),
    (lambda: S.bootstrap_ci(3.0), r"x is a scalar"),
    (lambda: S.bootstrap_ci([1.0]), r"x has 1 value\(s\): need at least 2"),
    (lambda: S.bootstrap_ci(["a", "b"]), r"x has the wrong type"),
    (lambda: S.bootstrap_ci([1.0, np.inf]), r"x contains 1 infinite"),
    (lambda: S.bootstrap_ci(X, "meen"), r"statistic = 'meen' is not allowed.*did you mean 'mean'"),
    (lambda: S.bootstrap_ci(X, 3), r"statistic = 3 has the wrong type"),
    (lambda: S.bootstrap_ci(X, method="bac"), r"method = 'bac'.*did you mean 'bca'"),
    (lambda: S.bootstrap_ci(X, nan_policy="ommit"), r"nan_policy.*did you mean 'omit'"),
    (lambda: S.bootstrap_ci(X, seed=-1), r"seed = -1 is out of range"),
    (lambda: S.bootstrap_ci(X, seed=1.5), r"seed = 1\.5 has the wrong type"),
    (lambda: S.bootstrap_ci(X, axis=1), r"axis = 1 is out of range"),
    (lambda: S.bootstrap_ci(X, lambda v, axis: v), r"statistic returned shape"),
    (lambda: S.bootstrap_ci([1.0, np.nan], nan_policy="omit"), r"after dropping 1 NaN"),
    (lambda: S.difference_ci(X, X[:5], paired=True), r"paired=True needs a and b of equal len"),
    (lambda: S.difference_ci(X, [[1.0, 2.0]]), r"b has shape \(1, 2\): expected a 1-D"),
    (lambda: S.difference_ci(X, [np.nan, 1.0, 2.0]), r"b contains 1 NaN"),
    (lambda: S.difference_ci(X, X, confidence=2), r"confidence = 2\.0 is out of range"),
    (lambda: S.welch_test(X, [1.0]), r"b has 1 value\(s\): need at least 2"),
    (lambda: S.welch_test(X, X, confidence=-0.1), r"confidence = -0\.1 is out of range"),
    (lambda: S.mann_whitney(X, [], method="auto"), r"b is empty"),
    (lambda: S.mann_whitney(X, X, method="exactly"), r"method.*did you mean 'exact'"),
    (lambda: S.probability_of_improvement(X, X, n_resamples=0), r"n_resamples = 0"),
    (lambda: S.clopper_pearson_interval(3, 0), r"n = 0 is out of range: must be an integer >= 1"),
    (lambda: S.clopper_pearson_interval(-1, 5), r"k = -1 is out of range"),
    (lambda: S.rate(3), r"pass n together with a count"),
    (lambda: S.rate([1, 0], method="wilsen"), r"method = 'wilsen'.*did you mean 'wilson'"),
    (lambda: S.rate(2, 4, confidence=1.5), r"confidence = 1\.5 is out of range"),
    (lambda: S.holm([0.01, np.nan]), r"pvalues = .* is not finite: .*\[0\.0, 1\.0\]"),
    (lambda: S.holm([0.01, 1.2]), r"pvalues = .* is out of range: must be \[0\.0, 1\.0\]"),
    (lambda: S.benjamini_hochberg([]), r"pvalues is empty"),
    (lambda: S.benjamini_hochberg([0.1], alpha=0), r"alpha = 0\.0 is out of range"),
    (lambda: S.seeds_needed(0.5, power=1.0), r"power = 1\.0 is out of range: must be \(0\.0, 1"),
    (lambda: S.seeds_needed(0.5, power=0), r"power = 0\.0 is out of range"),
    (lambda: S.seeds_needed(0.5, alpha=1.5), r"alpha = 1\.5 is out of range"),
    (lambda: S.seeds_needed(0.0), r"effect = 0 is out of range: must be a non-zero"),
    (lambda: S.seeds_needed(), r"effect is required"),
    (lambda: S.seeds_needed(1.0, sd=0), r"sd = 0\.0 is out of range: must be > 0"),
    (lambda: S.seeds_needed(0.5, test="welsh"), r"test = 'welsh'.*did you mean 'welch'"),
    (lambda: S.seeds_needed(test="proportions", p1=0.5), r"needs p1 and p2"),
    (lambda: S.seeds_needed(test="proportions", p1=0.5, p2=1.5), r"p2 = 1\.5 is out of range"),
    (lambda: S.seeds_needed(test="proportions", p1=0.5, p2=0.5), r"the rates must differ"),
    (lambda: S.seeds_needed(0.2, test="proportions", p1=0.5, p2=0.7), r"not effect/sd"),
    (lambda: S.power(1, 0.5), r"n = 1 is out of range: must be an integer in \[2, inf\]"),
    (lambda: S.moving_average(X, 0), r"window = 0 is out of range"),
    (lambda: S.learning_curve_band(X), r"expected at least 2-D"),
    (lambda: S.learning_curve_band(np.ones((2, 3)), axis_seed=1), r"must differ"),
    (lambda: S.learning_curve_band(np.ones((2, 3)), q=1.5), r"q = \[1\.5\] is out of range"),
]  # fmt: skip


@pytest.mark.parametrize("call, message", BAD, ids=[m for _, m in BAD])
def test_bad_input(call, message):
    with pytest.raises(ConfigError, match=message):
        call()


def test_error_messages_name_argument_and_range():
    with pytest.raises(ConfigError) as err:
        S.bootstrap_ci(X, confidence=95)
    assert re.fullmatch(
        r"confidence = 95\.0 is out of range: must be \(0\.0, 1\.0\)", str(err.value)
    )


@pytest.mark.parametrize(
    "k1, n1, k2, n2, low, high",
    [  # Newcombe (1998), Statistics in Medicine 17:873-890, Table II, method 10
        (56, 70, 48, 80, 0.0524, 0.3339),
        (9, 10, 3, 10, 0.1705, 0.8090),
        (6, 7, 2, 7, 0.0582, 0.8062),
        (5, 56, 0, 29, -0.0381, 0.1926),
        (0, 10, 0, 20, -0.1611, 0.2775),
        (10, 10, 0, 20, 0.6791, 1.0000),
    ],
)
def test_newcombe_interval_matches_the_published_table(k1, n1, k2, n2, low, high):
    from dcsjax.stats import newcombe_interval

    d, lo, hi = newcombe_interval(k1, n1, k2, n2)
    assert d == pytest.approx(k1 / n1 - k2 / n2)
    assert lo == pytest.approx(low, abs=5e-5) and hi == pytest.approx(high, abs=5e-5)


def test_newcombe_interval_refuses_bad_counts():
    from dcsjax.stats import newcombe_interval

    with pytest.raises(ConfigError, match="k2"):
        newcombe_interval(3, 10, 11, 10)


def test_threshold_profile_against_a_hand_count():
    from dcsjax.stats import threshold_profile, wilson_interval

    speed = [0.1, 0.2, 0.3, 0.4, np.nan]
    prof = threshold_profile(speed, [0.0, 0.25, 0.4, 0.5])
    np.testing.assert_allclose(prof["fraction"], [4 / 5, 2 / 5, 1 / 5, 0.0])
    assert prof["low"][1] == pytest.approx(wilson_interval(2, 5)[0])
    # the other half of a criterion: collisions <= 2 per 100 m for seeds 1 and 3 only
    prof = threshold_profile(speed, [0.0, 0.25], also=[False, True, False, True, True])
    np.testing.assert_allclose(prof["fraction"], [2 / 5, 1 / 5])
    low = threshold_profile([5.0, 1.0, 20.0], [1.0, 5.0, 19.0], at_least=False)
    np.testing.assert_allclose(low["fraction"], [1 / 3, 2 / 3, 2 / 3])
    with pytest.raises(ConfigError, match="also"):
        threshold_profile(speed, [0.1], also=[True])


def test_lasting_start_is_the_final_streak_of_passing_checks():
    """Hand-worked: the first check of the final streak of passing valid checks, when the streak
    holds at least ``at_least`` of them; invalid checks (after a run finished) do not count."""
    from dcsjax.stats import lasting_start

    passes = np.array(
        [
            [0, 1, 1, 1, 1],  # a streak of 4
            [1, 1, 0, 1, 1],  # a streak of 2
            [1, 1, 1, 1, 0],  # the last check fails
            [0, 1, 1, 1, 0],  # the last check is invalid: a streak of 3
            [1, 1, 1, 1, 1],  # all 5
        ],
        bool,
    )
    valid = np.ones_like(passes)
    valid[3, 4] = False
    assert lasting_start(passes, valid, 3).tolist() == [1, -1, -1, 1, 0]
    assert lasting_start(passes, valid, 1).tolist() == [1, 3, -1, 1, 0]
    assert lasting_start(passes, valid, 5).tolist() == [-1, -1, -1, -1, 0]
    assert lasting_start(passes).tolist() == [1, -1, -1, -1, 0]  # every check valid
    with pytest.raises(ConfigError, match="at_least"):
        lasting_start(passes, valid, 0)
    with pytest.raises(ConfigError, match="valid has shape"):
        lasting_start(passes, valid[:, :2])


def test_curves_of_runs_measured_at_their_own_points_hand_worked():
    """on_grid carries each run's last value at or before a grid point (never beyond its last
    point); band_over and fraction_over summarise the runs measured there."""
    x = np.array([[0.0, 10.0, 20.0], [5.0, 15.0, np.nan]])  # run 1 stopped after two points
    y = np.array([[1.0, 2.0, 3.0], [10.0, 20.0, np.nan]])
    grid = np.array([0.0, 4.0, 5.0, 12.0, 16.0, 20.0, 25.0])
    want = np.array(
        [
            [1.0, 1.0, 1.0, 2.0, 2.0, 3.0, np.nan],
            [np.nan, np.nan, 10.0, 10.0, np.nan, np.nan, np.nan],  # 16 is beyond its last x
        ]
    )
    np.testing.assert_array_equal(S.on_grid(x, y, grid), want)
    b = S.band_over(x, y, grid)
    np.testing.assert_array_equal(b["n"], [1, 1, 2, 2, 1, 1, 0])
    np.testing.assert_allclose(b["mid"][:6], [1.0, 1.0, 5.5, 6.0, 2.0, 3.0])
    np.testing.assert_allclose(b["low"][3], 2.0 + 0.25 * 8.0)  # numpy's linear quantile of 2, 10
    assert np.isnan(b["mid"][6])
    passed = np.array([[False, True, True], [True, False, False]])
    f = S.fraction_over(x, passed, grid)
    np.testing.assert_allclose(f["mid"][:6], [0.0, 0.0, 0.5, 1.0, 1.0, 1.0])
    lo, hi = S.wilson_interval(1, 2)
    assert (f["low"][2], f["high"][2]) == pytest.approx((lo, hi))
    assert np.isnan(f["mid"][6]) and f["n"][6] == 0
    with pytest.raises(ConfigError, match="strictly increasing"):
        S.on_grid(x, y, [1.0, 1.0])
    with pytest.raises(ConfigError, match="run 0's x is not increasing"):
        S.on_grid([[2.0, 1.0]], [[0.0, 0.0]], [0.0, 1.0])
