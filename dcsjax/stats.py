"""Statistics over seeds (NumPy/SciPy; seeded and reproducible).

What it offers
--------------
* Interval estimates, returned as :class:`Estimate` (``value``, ``low``, ``high``,
  ``confidence``, ``method``, ``n``; ``str()`` reads ``0.42 [0.31, 0.55] (95% bca, n=64)``):

  - :func:`bootstrap_ci` -- percentile or BCa bootstrap CI of a statistic over seeds
    (``"mean"``, ``"median"``, ``"iqm"`` or a callable), vectorized (chunked index matrices);
  - :func:`difference_ci` -- bootstrap CI of ``statistic(a) - statistic(b)``, paired or not;
  - :func:`probability_of_improvement` -- bootstrap CI of ``P(a > b) + 0.5 P(a = b)``;
  - :func:`rate` -- a rate with a Wilson or Clopper--Pearson interval
    (:func:`wilson_interval`, :func:`clopper_pearson_interval` give the bare bounds).

* Tests, returned as :class:`TestResult`: :func:`welch_test` (Welch's t, with the
  Welch--Satterthwaite CI of the mean difference) and :func:`mann_whitney` (U, p, and the
  common-language effect size).
* Multiple comparisons: :func:`holm` (family-wise error) and :func:`benjamini_hochberg` (false
  discovery rate), for p-values of any shape.
* Planning: :func:`seeds_needed` and :func:`power` for a two-sample t test or two proportions.
* Learning curves: :func:`moving_average`, :func:`quantile_band`, :func:`learning_curve_band`.
* :func:`iqm`, the interquartile mean.

Every resampling function takes ``seed`` (an ``int`` or a ``numpy.random.Generator``); the same
integer seed gives identical output. NaNs are never averaged silently: ``nan_policy="raise"``
(the default) refuses them, ``"omit"`` drops them and the returned ``n`` says how many values
were used. Infinite values are always refused. Bad arguments raise
:class:`dcsjax.validation.ConfigError` naming the argument and the allowed range.

Recommended defaults
--------------------
* Per scalar-per-seed outcome (e.g. final collisions per 100 m, trials to criterion): report a
  95 % percentile bootstrap CI over seeds (``bootstrap_ci(x)``, 10,000 resamples, seeded), and
  compare two configurations with :func:`welch_test` plus :func:`difference_ci`; add
  :func:`mann_whitney` / :func:`probability_of_improvement` when the distribution is skewed.
* Report effect sizes (the mean difference with its CI, the probability of improvement), not
  only p-values; correct families of tests with :func:`holm` (or :func:`benjamini_hochberg`
  for large exploratory grids).
* Report failure rates (fraction learned, fraction diverged) with :func:`rate`, and never hide
  diverged runs: count them, show them, and say when a statistic was computed without them.
* The IQM is meant for aggregating many tasks; on a single task report the median or mean
  together with the distribution of runs (e.g. :func:`quantile_band` or all per-seed values).
"""

from __future__ import annotations

import inspect
import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import stats as _st

from dcsjax.validation import ConfigError, check_choice, check_int, check_real

__all__ = [
    "Estimate",
    "TestResult",
    "benjamini_hochberg",
    "bootstrap_ci",
    "clopper_pearson_interval",
    "difference_ci",
    "holm",
    "iqm",
    "learning_curve_band",
    "mann_whitney",
    "moving_average",
    "power",
    "probability_of_improvement",
    "quantile_band",
    "rate",
    "seeds_needed",
    "welch_test",
    "wilson_interval",
]

# [decision] at most this many float64 elements (32 MiB) per resampling / jackknife chunk.
_CHUNK_ELEMENTS = 1 << 22
_METHODS = ("percentile", "bca")
_NAN_POLICIES = ("raise", "omit")
_RATE_METHODS = ("wilson", "clopper-pearson")
_TESTS = ("welch", "proportions")


# --------------------------------------------------------------------------------------------
# Result types
# --------------------------------------------------------------------------------------------


def _fmt(v: Any) -> str:
    if np.ndim(v) == 0:
        return f"{float(v):.3g}"
    return np.array2string(np.asarray(v, np.float64), precision=3, threshold=8)


def _fmt_n(n: Any) -> str:
    if isinstance(n, tuple):
        return "+".join(str(int(k)) for k in n)
    if np.ndim(n) == 0:
        return str(int(n))
    return np.array2string(np.asarray(n), threshold=8)


def _fmt_conf(confidence: float) -> str:
    return f"{100 * confidence:g}%"


@dataclass(frozen=True)
class Estimate:
    """A point estimate with a confidence interval.

    ``value``/``low``/``high`` are floats (arrays for :func:`bootstrap_ci` on N-D input);
    ``method`` says how the interval was made; ``n`` is the number of values used (after
    ``nan_policy="omit"``), ``(n_a, n_b)`` for two independent groups.
    """

    value: Any
    low: Any
    high: Any
    confidence: float
    method: str
    n: Any

    def __str__(self) -> str:
        conf = f"({_fmt_conf(self.confidence)} {self.method}, n={_fmt_n(self.n)})"
        if np.ndim(self.value) == 0:
            return f"{_fmt(self.value)} [{_fmt(self.low)}, {_fmt(self.high)}] {conf}"
        return f"value={_fmt(self.value)} low={_fmt(self.low)} high={_fmt(self.high)} {conf}"

    def as_dict(self) -> dict:
        """JSON-friendly form (floats / lists)."""

        def conv(v):
            if isinstance(v, tuple):
                return [conv(u) for u in v]
            a = np.asarray(v)
            return a.item() if a.ndim == 0 else a.tolist()

        return {
            "value": conv(self.value),
            "low": conv(self.low),
            "high": conv(self.high),
            "confidence": float(self.confidence),
            "method": self.method,
            "n": conv(self.n),
        }


@dataclass(frozen=True)
class TestResult:
    """Result of a two-sample test.

    ``statistic`` is t (Welch) or U of ``a`` (Mann--Whitney); ``pvalue`` is two-sided;
    ``effect`` is the effect size named by ``effect_name``; ``df`` the Welch--Satterthwaite
    degrees of freedom (NaN for Mann--Whitney); ``ci`` an interval for ``effect`` (or None).
    """

    __test__ = False  # not a pytest test class

    test: str
    statistic: float
    pvalue: float
    effect: float
    effect_name: str
    n: tuple[int, int]
    df: float = math.nan
    ci: Estimate | None = None

    def __str__(self) -> str:
        if self.test == "welch":
            head = f"Welch t = {self.statistic:.3g} (df = {self.df:.3g}), p = {self.pvalue:.3g}"
        else:
            head = f"Mann-Whitney U = {self.statistic:g}, p = {self.pvalue:.3g}"
        if self.ci is not None:
            tail = f"{self.effect_name} = {self.ci}"
        else:
            tail = f"{self.effect_name} = {self.effect:.3g} (n={_fmt_n(self.n)})"
        return f"{head}; {tail}"


# --------------------------------------------------------------------------------------------
# Input checks
# --------------------------------------------------------------------------------------------


def _rng(seed: int | np.random.Generator) -> np.random.Generator:
    if isinstance(seed, np.random.Generator):
        return seed
    if isinstance(seed, bool | np.bool_) or not isinstance(seed, int | np.integer):
        raise ConfigError(
            f"seed = {seed!r} has the wrong type: expected an integer >= 0 or a "
            "numpy.random.Generator"
        )
    return np.random.default_rng(check_int("seed", seed, lo=0))


def _check_confidence(confidence: float) -> float:
    check_real("confidence", confidence, lo=0.0, hi=1.0, lo_open=True, hi_open=True)
    return float(confidence)


def _check_alpha(alpha: float) -> float:
    check_real("alpha", alpha, lo=0.0, hi=1.0, lo_open=True, hi_open=True)
    return float(alpha)


def _check_resampling(confidence, n_resamples, method, nan_policy) -> float:
    confidence = _check_confidence(confidence)
    check_int("n_resamples", n_resamples, lo=1)
    check_choice("method", method, _METHODS)
    check_choice("nan_policy", nan_policy, _NAN_POLICIES)
    return confidence


def _numbers(name: str, x: Any) -> np.ndarray:
    """A non-empty float64 array of at least one dimension (booleans count as 0/1)."""
    wrong = f"{name} has the wrong type: expected an array of numbers"
    try:
        arr = np.asarray(x)
    except (TypeError, ValueError):
        raise ConfigError(wrong) from None
    if arr.dtype.kind not in "biuf":
        raise ConfigError(wrong)
    if arr.ndim == 0:
        raise ConfigError(f"{name} is a scalar: expected an array of values (one per seed)")
    if arr.size == 0:
        raise ConfigError(f"{name} is empty: expected at least one value per seed")
    return arr.astype(np.float64)


def _array(name: str, x: Any) -> np.ndarray:
    """:func:`_numbers` without infinite values."""
    arr = _numbers(name, x)
    # [decision] +-inf is always refused (a diverged run is an event to count and report, not a
    # value to resample), whatever nan_policy says.
    n_inf = int(np.sum(np.isinf(arr)))
    if n_inf:
        raise ConfigError(
            f"{name} contains {n_inf} infinite value(s): replace diverged runs explicitly "
            "(or drop them as NaN with nan_policy='omit') and report how many there were"
        )
    return arr


def _nan_check(name: str, arr: np.ndarray, nan_policy: str) -> np.ndarray:
    """Boolean mask of NaNs; raises under ``nan_policy="raise"``."""
    nan = np.isnan(arr)
    if nan_policy == "raise" and nan.any():
        raise ConfigError(
            f"{name} contains {int(nan.sum())} NaN value(s) of {arr.size}: statistics never "
            "average NaNs silently; pass nan_policy='omit' to drop them (the returned n then "
            "says how many values were used)"
        )
    return nan


def _need(name: str, n: int, at_least: int = 2, dropped: int = 0) -> None:
    if n < at_least:
        extra = f" after dropping {dropped} NaN(s)" if dropped else ""
        raise ConfigError(f"{name} has {n} value(s){extra}: need at least {at_least}")


def _sample_1d(name: str, x: Any, nan_policy: str, at_least: int = 2) -> np.ndarray:
    arr = _array(name, x)
    if arr.ndim != 1:
        raise ConfigError(f"{name} has shape {arr.shape}: expected a 1-D array (one per seed)")
    nan = _nan_check(name, arr, nan_policy)
    arr = arr[~nan]
    _need(name, arr.size, at_least, int(nan.sum()))
    return arr


# --------------------------------------------------------------------------------------------
# Statistics
# --------------------------------------------------------------------------------------------


def _iqm(x: np.ndarray, axis: int | None = -1) -> np.ndarray:
    return _st.trim_mean(x, 0.25, axis=axis)


def iqm(x, axis: int | None = None):
    """Interquartile mean: the mean of the middle 50 % of the values,
    ``scipy.stats.trim_mean(x, 0.25)`` (``floor(0.25 n)`` values cut at each end).

    ``axis=None`` uses all values. NaNs are refused (sorting would put them in the top
    quarter and hide them).
    """
    arr = _array("x", x)
    _nan_check("x", arr, "raise")
    return _iqm(arr, axis=axis)


_STATISTICS: dict[str, Callable] = {"mean": np.mean, "median": np.median, "iqm": _iqm}


def _accepts_axis(f: Callable) -> bool:
    try:
        params = inspect.signature(f).parameters
    except (TypeError, ValueError):
        return False
    return "axis" in params or any(p.kind is p.VAR_KEYWORD for p in params.values())


def _resolve_statistic(statistic: str | Callable) -> Callable:
    """A function ``f(x, axis=-1)``. Callables should accept ``axis`` (like ``np.mean``), which
    keeps resampling vectorized; others are applied row by row (slow but correct)."""
    if isinstance(statistic, str):
        return _STATISTICS[check_choice("statistic", statistic, _STATISTICS)]
    if not callable(statistic):
        raise ConfigError(
            f"statistic = {statistic!r} has the wrong type: expected one of "
            f"{list(_STATISTICS)} or a callable f(x, axis)"
        )
    if _accepts_axis(statistic):
        return statistic

    def rowwise(x, axis=-1):
        return np.apply_along_axis(statistic, axis, x)

    return rowwise


def _call(stat: Callable, x: np.ndarray) -> np.ndarray:
    out = np.asarray(stat(x, axis=-1), np.float64)
    if out.shape != x.shape[:-1]:
        raise ConfigError(
            f"statistic returned shape {out.shape} for input {x.shape}: it must reduce the "
            "last axis to one number"
        )
    return out


# --------------------------------------------------------------------------------------------
# Bootstrap engine
# --------------------------------------------------------------------------------------------


def _resample(draw: Callable, rng: np.random.Generator, n_resamples: int, chunk: int):
    parts, left = [], n_resamples
    while left:
        size = min(left, max(1, chunk))
        parts.append(draw(rng, size))
        left -= size
    return np.concatenate(parts, axis=-1)


def _jackknife(stat: Callable, x: np.ndarray) -> np.ndarray:
    """Leave-one-out values ``stat(x without x_i)`` along the last axis: ``(..., n)``."""
    n = x.shape[-1]
    batch = max(1, int(np.prod(x.shape[:-1])))
    rows = max(1, _CHUNK_ELEMENTS // (batch * max(1, n - 1)))
    j = np.arange(n - 1)[None, :]
    out = []
    for start in range(0, n, rows):
        i = np.arange(start, min(n, start + rows))[:, None]
        out.append(_call(stat, x[..., j + (j >= i)]))
    return np.concatenate(out, axis=-1)


def _acceleration(jacks: list[np.ndarray]) -> np.ndarray:
    """BCa acceleration from jackknife values, one ``(..., n_j)`` array per independent sample:
    ``U_ji = (n_j - 1)(mean_i theta_j(i) - theta_j(i))`` and
    ``a = sum_j sum_i U_ji^3 / n_j^3 / (6 (sum_j sum_i U_ji^2 / n_j^2)^(3/2))``
    (for one sample this is ``sum d^3 / (6 (sum d^2)^(3/2))``, ``d = mean - theta(i)``)."""
    num = den = 0.0
    for th in jacks:
        n = th.shape[-1]
        u = (n - 1) * (th.mean(axis=-1, keepdims=True) - th)
        num = num + np.sum(u**3, axis=-1) / n**3
        den = den + np.sum(u**2, axis=-1) / n**2
    with np.errstate(all="ignore"):
        return np.where(den > 0, num / (6.0 * np.power(den, 1.5)), 0.0)


def _quantile_sorted(srt: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Linear-interpolated quantile ``p[...]`` of each row of the sorted ``srt[..., B]``
    (NumPy's default ``"linear"`` method)."""
    b = srt.shape[-1]
    pos = np.clip(np.asarray(p, np.float64), 0.0, 1.0) * (b - 1)
    lo = np.floor(pos).astype(np.int64)
    hi = np.minimum(lo + 1, b - 1)
    frac = pos - lo
    v_lo = np.take_along_axis(srt, lo[..., None], axis=-1)[..., 0]
    v_hi = np.take_along_axis(srt, hi[..., None], axis=-1)[..., 0]
    return v_lo + frac * (v_hi - v_lo)


def _interval(theta, boot, jackknife: Callable, confidence: float, method: str):
    """Percentile or BCa interval from bootstrap values ``boot[..., B]``."""
    alpha = 1.0 - confidence
    if method == "percentile":
        low, high = np.quantile(boot, [alpha / 2, 1 - alpha / 2], axis=-1)
        return low, high, "percentile"
    theta = np.asarray(theta, np.float64)[..., None]
    # [decision] resamples equal to the estimate count one half in z0 (plain Efron counts only
    # "<", which biases z0 for discrete statistics such as the median, whose resamples often
    # equal the estimate, and makes BCa undefined when every resample equals it).
    frac = np.mean(boot < theta, axis=-1) + 0.5 * np.mean(boot == theta, axis=-1)
    z0 = _st.norm.ppf(frac)
    acc = _acceleration(jackknife())
    ok = np.isfinite(z0)
    ps = []
    with np.errstate(all="ignore"):
        for z in _st.norm.ppf([alpha / 2, 1 - alpha / 2]):
            den = 1.0 - acc * (z0 + z)
            ok &= den > 0
            ps.append(_st.norm.cdf(z0 + (z0 + z) / den))
    srt = np.sort(boot, axis=-1)
    low = _quantile_sorted(srt, np.where(ok, ps[0], alpha / 2))
    high = _quantile_sorted(srt, np.where(ok, ps[1], 1 - alpha / 2))
    if not np.all(ok):
        bad = int(np.size(ok) - np.sum(ok))
        warnings.warn(
            f"BCa interval undefined for {bad} estimate(s) (estimate outside all resamples or "
            "extreme acceleration); used the percentile interval there",
            RuntimeWarning,
            stacklevel=3,
        )
        if not np.any(ok):
            return low, high, "percentile"
    return low, high, "bca"


def _scalar(v):
    a = np.asarray(v, np.float64)
    return float(a) if a.ndim == 0 else a


def _bootstrap_last(x: np.ndarray, stat: Callable, confidence, n_resamples, method, rng):
    """Bootstrap over the last axis of NaN-free ``x[..., n]`` (one index matrix for all)."""
    n = x.shape[-1]
    batch = max(1, int(np.prod(x.shape[:-1])))
    theta = _call(stat, x)

    def draw(r, size):
        return _call(stat, x[..., r.integers(0, n, size=(size, n))])

    boot = _resample(draw, rng, n_resamples, _CHUNK_ELEMENTS // (batch * n))
    low, high, used = _interval(theta, boot, lambda: [_jackknife(stat, x)], confidence, method)
    return theta, low, high, used


def bootstrap_ci(
    x,
    statistic: str | Callable = "mean",
    confidence: float = 0.95,
    n_resamples: int = 10_000,
    method: str = "percentile",
    seed: int | np.random.Generator = 0,
    axis: int = 0,
    nan_policy: str = "raise",
) -> Estimate:
    """Bootstrap confidence interval of ``statistic`` over seeds (along ``axis``).

    ``statistic``: ``"mean"``, ``"median"``, ``"iqm"`` (:func:`iqm`) or a callable
    ``f(x, axis)`` reducing one axis. ``method``: ``"percentile"`` (quantiles
    ``alpha/2, 1 - alpha/2`` of the resampled statistic) or ``"bca"`` (bias-corrected and
    accelerated: ``z0 = Phi^-1(#{theta* < theta} + #{theta* = theta}/2) / B``, acceleration from
    the jackknife, levels ``Phi(z0 + (z0 + z_q) / (1 - a (z0 + z_q)))``). Resampling draws
    ``(chunk, n)`` index matrices, so 10,000 resamples of 256 values take a fraction of a
    second. On N-D input every other axis is a separate estimate (the same resampled seeds are
    used for all of them) and ``value``/``low``/``high`` are arrays.

    [decision] Defaults: 95 % percentile interval, 10,000 resamples, ``seed=0``, seeds along
    ``axis=0`` (the ``[seed, ...]`` layout of the results datasets); at least 2 values per
    estimate.
    """
    stat = _resolve_statistic(statistic)
    confidence = _check_resampling(confidence, n_resamples, method, nan_policy)
    rng = _rng(seed)
    arr = _array("x", x)
    axis = check_int("axis", axis, lo=-arr.ndim, hi=arr.ndim - 1)
    arr = np.moveaxis(arr, axis, -1)
    nan = _nan_check("x", arr, nan_policy)
    if not nan.any():
        _need("x", arr.shape[-1])
        theta, low, high, used = _bootstrap_last(arr, stat, confidence, n_resamples, method, rng)
        n = int(arr.shape[-1])
        return Estimate(_scalar(theta), _scalar(low), _scalar(high), confidence, used, n)
    # nan_policy == "omit": each estimate uses its own non-NaN values.
    shape = arr.shape[:-1]
    value, low, high = (np.empty(shape) for _ in range(3))
    counts = np.empty(shape, np.int64)
    methods = set()
    for ix in np.ndindex(shape):
        row = arr[ix][~nan[ix]]
        _need("x", row.size, dropped=int(nan[ix].sum()))
        res = _bootstrap_last(row, stat, confidence, n_resamples, method, rng)
        value[ix], low[ix], high[ix], used = res
        counts[ix] = row.size
        methods.add(used)
    used = "bca" if "bca" in methods else "percentile"
    n = int(counts) if counts.ndim == 0 else counts
    return Estimate(_scalar(value), _scalar(low), _scalar(high), confidence, used, n)


def difference_ci(
    a,
    b,
    paired: bool = False,
    statistic: str | Callable = "mean",
    confidence: float = 0.95,
    n_resamples: int = 10_000,
    method: str = "percentile",
    seed: int | np.random.Generator = 0,
    nan_policy: str = "raise",
) -> Estimate:
    """Bootstrap CI of ``statistic(a) - statistic(b)`` for 1-D samples over seeds.

    Unpaired: ``a`` and ``b`` are resampled independently (``n = (n_a, n_b)``). Paired
    (``a[i]``, ``b[i]`` from the same seed / environment): pairs are resampled together, equal
    lengths are required, and with ``nan_policy="omit"`` a pair is dropped when either value is
    NaN. (For a paired *median of differences* use ``bootstrap_ci(a - b, "median")``.)
    """
    stat = _resolve_statistic(statistic)
    confidence = _check_resampling(confidence, n_resamples, method, nan_policy)
    if not isinstance(paired, bool | np.bool_):
        raise ConfigError(f"paired = {paired!r} has the wrong type: expected True or False")
    rng = _rng(seed)
    if paired:
        xa, xb = _array("a", a), _array("b", b)
        if xa.ndim != 1 or xb.ndim != 1 or xa.shape != xb.shape:
            raise ConfigError(
                f"paired=True needs a and b of equal length (1-D): got shapes {xa.shape} and "
                f"{xb.shape}"
            )
        nan = _nan_check("a", xa, nan_policy) | _nan_check("b", xb, nan_policy)
        xa, xb = xa[~nan], xb[~nan]
        n = xa.size
        _need("pairs (a, b)", n, dropped=int(nan.sum()))
        theta = _call(stat, xa) - _call(stat, xb)

        def draw(r, size):
            idx = r.integers(0, n, size=(size, n))
            return _call(stat, xa[idx]) - _call(stat, xb[idx])

        def jack():
            return [_jackknife(stat, xa) - _jackknife(stat, xb)]

        boot = _resample(draw, rng, n_resamples, _CHUNK_ELEMENTS // (2 * n))
        n_out: Any = int(n)
    else:
        xa = _sample_1d("a", a, nan_policy)
        xb = _sample_1d("b", b, nan_policy)
        na, nb = xa.size, xb.size
        sa, sb = _call(stat, xa), _call(stat, xb)
        theta = sa - sb

        def draw(r, size):
            ia = r.integers(0, na, size=(size, na))
            ib = r.integers(0, nb, size=(size, nb))
            return _call(stat, xa[ia]) - _call(stat, xb[ib])

        def jack():
            return [_jackknife(stat, xa) - sb, sa - _jackknife(stat, xb)]

        boot = _resample(draw, rng, n_resamples, _CHUNK_ELEMENTS // (na + nb))
        n_out = (int(na), int(nb))
    low, high, used = _interval(theta, boot, jack, confidence, method)
    return Estimate(float(theta), float(low), float(high), confidence, used, n_out)


# --------------------------------------------------------------------------------------------
# Tests and effect sizes
# --------------------------------------------------------------------------------------------


def welch_test(a, b, confidence: float = 0.95, nan_policy: str = "raise") -> TestResult:
    """Welch's two-sample t test (unequal variances), two-sided, for one scalar per seed.

    ``t = (mean_a - mean_b) / se`` with ``se^2 = s_a^2/n_a + s_b^2/n_b``; Welch--Satterthwaite
    ``df = se^4 / ((s_a^2/n_a)^2/(n_a-1) + (s_b^2/n_b)^2/(n_b-1))``; ``p = 2 P(T_df > |t|)``;
    the CI of the mean difference is ``diff +- t_{df, 1-alpha/2} se``. With both samples
    constant, t is +-inf (p = 0) or NaN (equal means).
    """
    confidence = _check_confidence(confidence)
    check_choice("nan_policy", nan_policy, _NAN_POLICIES)
    xa = _sample_1d("a", a, nan_policy)
    xb = _sample_1d("b", b, nan_policy)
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
    check_choice("nan_policy", nan_policy, _NAN_POLICIES)
    xa = _sample_1d("a", a, nan_policy, at_least=1)
    xb = _sample_1d("b", b, nan_policy, at_least=1)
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
    confidence = _check_resampling(confidence, n_resamples, method, nan_policy)
    rng = _rng(seed)
    xa = _sample_1d("a", a, nan_policy, at_least=1)
    xb = _sample_1d("b", b, nan_policy, at_least=1)
    if method == "bca":
        _need("a", xa.size)
        _need("b", xb.size)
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

    boot = _resample(draw, rng, n_resamples, _CHUNK_ELEMENTS // (2 * (na + nb)))
    low, high, used = _interval(theta, boot, jack, confidence, method)
    return Estimate(theta, float(low), float(high), confidence, used, (int(na), int(nb)))


# --------------------------------------------------------------------------------------------
# Rates
# --------------------------------------------------------------------------------------------


def _counts(k, n, k_name: str = "k") -> tuple[int, int]:
    def as_int(name, v):
        if isinstance(v, float | np.floating) and float(v).is_integer():
            v = int(v)  # e.g. a sum of a float 0/1 array
        return check_int(name, v)

    n = as_int("n", n)
    if n < 1:
        raise ConfigError(f"n = {n} is out of range: must be an integer >= 1")
    k = as_int(k_name, k)
    if not 0 <= k <= n:
        raise ConfigError(f"{k_name} = {k} is out of range: must be an integer in [0, n={n}]")
    return k, n


def wilson_interval(successes, n, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval for a binomial rate ``successes / n``."""
    check_real("confidence", confidence, lo=0.0, hi=1.0, lo_open=True, hi_open=True)
    k, n = _counts(successes, n, "successes")
    z = _st.norm.ppf(0.5 + confidence / 2)
    p = k / n
    den = 1 + z**2 / n
    center = (p + z**2 / (2 * n)) / den
    half = z * np.sqrt(p * (1 - p) / n + z**2 / (4 * n**2)) / den
    return max(0.0, center - half), min(1.0, center + half)


def clopper_pearson_interval(k, n, confidence: float = 0.95) -> tuple[float, float]:
    """Clopper--Pearson ("exact") interval for a binomial rate ``k / n``:
    ``[Beta^-1(alpha/2; k, n-k+1), Beta^-1(1-alpha/2; k+1, n-k)]``, with 0 for ``k = 0`` and
    1 for ``k = n``. Conservative (coverage >= confidence)."""
    confidence = _check_confidence(confidence)
    k, n = _counts(k, n)
    alpha = 1.0 - confidence
    low = 0.0 if k == 0 else float(_st.beta.ppf(alpha / 2, k, n - k + 1))
    high = 1.0 if k == n else float(_st.beta.ppf(1 - alpha / 2, k + 1, n - k))
    return low, high


def rate(
    k_or_bool_array,
    n=None,
    method: str = "wilson",
    confidence: float = 0.95,
    nan_policy: str = "raise",
) -> Estimate:
    """A rate (fraction learned, fraction diverged) with a Wilson (default) or
    Clopper--Pearson interval.

    Either a count ``k`` with ``n``, or (``n=None``) an array of outcomes per seed: booleans
    or 0/1 numbers (NaN per ``nan_policy``).
    """
    check_choice("method", method, _RATE_METHODS)
    confidence = _check_confidence(confidence)
    check_choice("nan_policy", nan_policy, _NAN_POLICIES)
    if n is None:
        arr = np.asarray(k_or_bool_array)
        if arr.ndim == 0:
            raise ConfigError(
                "rate: pass n together with a count k, or an array of outcomes (one per seed)"
            )
        arr = _array("outcomes", arr)
        arr = arr[~_nan_check("outcomes", arr, nan_policy)]
        _need("outcomes", arr.size, at_least=1)
        if not np.all((arr == 0) | (arr == 1)):
            raise ConfigError("outcomes must be booleans or 0/1 values (one per seed)")
        k, n = int(arr.sum()), int(arr.size)
    else:
        k, n = _counts(k_or_bool_array, n)
    f = wilson_interval if method == "wilson" else clopper_pearson_interval
    low, high = f(k, n, confidence)
    return Estimate(k / n, float(low), float(high), confidence, method, n)


# --------------------------------------------------------------------------------------------
# Multiple comparisons
# --------------------------------------------------------------------------------------------


def _pvalues(pvalues) -> tuple[np.ndarray, tuple]:
    wrong = "pvalues has the wrong type: expected an array of numbers in [0, 1]"
    try:
        arr = np.asarray(pvalues)
    except (TypeError, ValueError):
        raise ConfigError(wrong) from None
    if arr.dtype.kind not in "iuf":
        raise ConfigError(wrong)
    if arr.size == 0:
        raise ConfigError("pvalues is empty: expected at least one p-value in [0, 1]")
    check_real("pvalues", arr, lo=0.0, hi=1.0)
    return arr.astype(np.float64).ravel(), arr.shape


def holm(pvalues, alpha: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """Holm's step-down correction (controls the family-wise error rate).

    With sorted ``p_(1) <= ... <= p_(m)``: ``adj_(i) = max_{j <= i} min(1, (m - j + 1) p_(j))``;
    reject where ``adj <= alpha``. Any shape; returns ``(rejected, adjusted)`` of that shape.
    """
    alpha = _check_alpha(alpha)
    p, shape = _pvalues(pvalues)
    m = p.size
    order = np.argsort(p, kind="stable")
    adj = np.empty(m)
    adj[order] = np.maximum.accumulate(np.minimum(1.0, (m - np.arange(m)) * p[order]))
    return (adj <= alpha).reshape(shape), adj.reshape(shape)


def benjamini_hochberg(pvalues, alpha: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """Benjamini--Hochberg step-up correction (controls the false discovery rate for
    independent or positively dependent tests).

    ``adj_(i) = min_{j >= i} min(1, m p_(j) / j)``; reject where ``adj <= alpha``. Any shape;
    returns ``(rejected, adjusted)`` of that shape.
    """
    alpha = _check_alpha(alpha)
    p, shape = _pvalues(pvalues)
    m = p.size
    order = np.argsort(p, kind="stable")
    scaled = m * p[order] / np.arange(1, m + 1)
    adj = np.empty(m)
    adj[order] = np.minimum(1.0, np.minimum.accumulate(scaled[::-1])[::-1])
    return (adj <= alpha).reshape(shape), adj.reshape(shape)


# --------------------------------------------------------------------------------------------
# Power and sample size
# --------------------------------------------------------------------------------------------


def _power_t(n: int, d: float, alpha: float) -> float:
    df = 2 * n - 2
    delta = abs(d) * math.sqrt(n / 2)
    tc = _st.t.ppf(1 - alpha / 2, df)
    return float(_st.nct.sf(tc, df, delta) + _st.nct.cdf(-tc, df, delta))


def _power_prop(n: int, p1: float, p2: float, alpha: float) -> float:
    z = _st.norm.ppf(1 - alpha / 2)
    pbar = (p1 + p2) / 2
    s0 = math.sqrt(2 * pbar * (1 - pbar))
    s1 = math.sqrt(p1 * (1 - p1) + p2 * (1 - p2))
    if s1 == 0:
        return 1.0  # p1 = 0, p2 = 1 (or the reverse): every sample separates them
    return float(_st.norm.cdf((abs(p1 - p2) * math.sqrt(n) - z * s0) / s1))


def _planning_args(effect, sd, alpha, test, p1, p2):
    alpha = _check_alpha(alpha)
    check_choice("test", test, _TESTS)
    if test == "welch":
        if effect is None:
            raise ConfigError("effect is required for test='welch' (a mean difference, or d)")
        check_real("effect", effect)
        if effect == 0:
            raise ConfigError("effect = 0 is out of range: must be a non-zero mean difference")
        if sd is not None:
            check_real("sd", sd, lo=0.0, lo_open=True)
        return alpha, (float(effect) / (1.0 if sd is None else float(sd)),)
    if effect is not None or sd is not None:
        raise ConfigError("test='proportions' takes p1 and p2, not effect/sd")
    if p1 is None or p2 is None:
        raise ConfigError("test='proportions' needs p1 and p2 (rates in [0, 1])")
    check_real("p1", p1, lo=0.0, hi=1.0)
    check_real("p2", p2, lo=0.0, hi=1.0)
    if p1 == p2:
        raise ConfigError(f"p1 = p2 = {p1}: the rates must differ")
    return alpha, (float(p1), float(p2))


def power(
    n: int,
    effect: float | None = None,
    sd: float | None = None,
    alpha: float = 0.05,
    test: str = "welch",
    p1: float | None = None,
    p2: float | None = None,
) -> float:
    """Power of a two-sided two-sample test with ``n`` seeds per group.

    ``test="welch"``: ``d = effect / sd`` (or ``effect`` is Cohen's d when ``sd=None``);
    noncentral t with ``df = 2n - 2`` and ``delta = |d| sqrt(n / 2)``:
    ``power = P(T'_{df,delta} > t_c) + P(T'_{df,delta} < -t_c)``, ``t_c = t_{df, 1-alpha/2}``.
    [decision] For planning with a common sd and equal groups this is the standard two-sample t
    power; Welch's df equals ``2n - 2`` when the sample variances are equal.

    ``test="proportions"``: normal approximation with the pooled variance under H0,
    ``power = Phi((|p1 - p2| sqrt(n) - z_{1-alpha/2} sqrt(2 pbar (1 - pbar))) /
    sqrt(p1 (1 - p1) + p2 (1 - p2)))``, ``pbar = (p1 + p2) / 2`` (the far tail is neglected, so
    this inverts :func:`seeds_needed` exactly).
    """
    alpha, args = _planning_args(effect, sd, alpha, test, p1, p2)
    n = check_int("n", n, lo=2)
    return _power_t(n, args[0], alpha) if test == "welch" else _power_prop(n, *args, alpha)


def seeds_needed(
    effect: float | None = None,
    sd: float | None = None,
    alpha: float = 0.05,
    power: float = 0.8,
    test: str = "welch",
    p1: float | None = None,
    p2: float | None = None,
) -> int:
    """Seeds per group for a two-sided two-sample test to reach ``power`` at level ``alpha``.

    ``test="welch"``: the smallest ``n >= 2`` whose noncentral-t power (see :func:`power`)
    reaches the target, searched upward from the normal approximation
    ``2 ((z_{1-alpha/2} + z_{power}) / d)^2``. E.g. d = 0.5 -> 64, d = 0.8 -> 26.

    ``test="proportions"`` (e.g. fraction learned 0.6 vs 0.8): the closed form
    ``n = ceil((z_{1-alpha/2} sqrt(2 pbar (1 - pbar)) + z_{power} sqrt(p1 (1 - p1) +
    p2 (1 - p2)))^2 / (p1 - p2)^2)``, ``pbar = (p1 + p2) / 2`` (at least 2).
    """
    alpha, args = _planning_args(effect, sd, alpha, test, p1, p2)
    check_real("power", power, lo=0.0, hi=1.0, lo_open=True, hi_open=True)
    target = float(power)
    za, zb = _st.norm.ppf(1 - alpha / 2), _st.norm.ppf(target)
    if test == "proportions":
        q1, q2 = args
        pbar = (q1 + q2) / 2
        num = za * math.sqrt(2 * pbar * (1 - pbar)) + zb * math.sqrt(q1 * (1 - q1) + q2 * (1 - q2))
        # tiny tolerance so that an exact integer is not pushed up by rounding error
        return max(2, math.ceil(num**2 / (q1 - q2) ** 2 - 1e-9))
    d = args[0]
    n = max(2, math.ceil(2 * ((za + zb) / d) ** 2))
    while _power_t(n, d, alpha) < target:
        n += 1
    while n > 2 and _power_t(n - 1, d, alpha) >= target:
        n -= 1
    return n


# --------------------------------------------------------------------------------------------
# Learning curves
# --------------------------------------------------------------------------------------------


def moving_average(x: np.ndarray, window: int, axis: int = -1) -> np.ndarray:
    """Trailing moving average over ``window`` entries along ``axis``, ignoring NaNs (the first
    entries average what is there). Used for the paper's 100-trial averages (Fig. 6)."""
    window = check_int("window", window, lo=1)
    x = np.moveaxis(np.asarray(x, np.float64), axis, -1)
    valid = np.isfinite(x)
    c = np.cumsum(np.where(valid, x, 0.0), axis=-1)
    n = np.cumsum(valid, axis=-1)
    c = np.concatenate([np.zeros(c.shape[:-1] + (1,)), c], axis=-1)
    n = np.concatenate([np.zeros(n.shape[:-1] + (1,)), n], axis=-1)
    idx = np.arange(1, x.shape[-1] + 1)
    lo = np.maximum(idx - window, 0)
    s = c[..., idx] - c[..., lo]
    k = n[..., idx] - n[..., lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(k > 0, s / np.maximum(k, 1), np.nan)
    return np.moveaxis(out, -1, axis)


def quantile_band(x: np.ndarray, q=(0.25, 0.5, 0.75), axis: int = 0) -> np.ndarray:
    """Quantiles over ``axis`` (seeds), ignoring NaNs: ``[len(q), ...]``."""
    with np.errstate(all="ignore"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            return np.nanquantile(np.asarray(x, np.float64), q, axis=axis)


def learning_curve_band(
    x, window: int = 100, q=(0.25, 0.5, 0.75), axis_seed: int = 0, axis_trial: int = -1
) -> dict[str, np.ndarray]:
    """Quantile band over seeds of per-seed trailing moving averages (Fig. 6 style).

    ``x`` holds one value per seed and trial (e.g. ``[seed, trial]``). Returns
    ``{"q": q, "band": [len(q), ...], "n": ...}``: ``band[i]`` is the ``q[i]`` quantile over
    seeds of :func:`moving_average` ``(x, window)``; ``n`` counts, per remaining position, the
    seeds that contributed (a seed whose window holds only NaNs, e.g. after it diverged, drops
    out: plot ``n`` with the band so that this is not hidden).
    """
    arr = _numbers("x", x)  # NaN/inf allowed: moving_average skips them, "n" counts the rest
    if arr.ndim < 2:
        raise ConfigError(f"x has shape {arr.shape}: expected at least 2-D (seed, trial)")
    axis_seed = check_int("axis_seed", axis_seed, lo=-arr.ndim, hi=arr.ndim - 1) % arr.ndim
    axis_trial = check_int("axis_trial", axis_trial, lo=-arr.ndim, hi=arr.ndim - 1) % arr.ndim
    if axis_seed == axis_trial:
        raise ConfigError(f"axis_seed and axis_trial are both {axis_seed}: they must differ")
    qs = np.atleast_1d(np.asarray(q, np.float64))
    check_real("q", qs, lo=0.0, hi=1.0)
    ma = moving_average(arr, window, axis=axis_trial)
    return {
        "q": qs,
        "band": quantile_band(ma, qs, axis=axis_seed),
        "n": np.sum(np.isfinite(ma), axis=axis_seed),
    }
