"""Binomial rates (fraction learned, fraction diverged): :func:`rate`, with the Wilson
(:func:`wilson_interval`) or Clopper--Pearson (:func:`clopper_pearson_interval`) interval, and
the difference of two independent rates with Newcombe's interval (:func:`newcombe_interval`)."""

from __future__ import annotations

import numpy as np
from scipy import stats as _st

from dcsjax.stats.base import NAN_POLICIES, Estimate, as_array, check_confidence, nan_check, need
from dcsjax.validation import ConfigError, check_choice, check_int, check_real

__all__ = [
    "clopper_pearson_interval",
    "newcombe_interval",
    "rate",
    "threshold_profile",
    "wilson_interval",
]


_RATE_METHODS = ("wilson", "clopper-pearson")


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


def newcombe_interval(k1, n1, k2, n2, confidence: float = 0.95) -> tuple[float, float, float]:
    """The difference ``k1/n1 - k2/n2`` of two independent binomial rates and its interval by
    Newcombe's hybrid score method (Newcombe 1998, "Interval estimation for the difference
    between independent proportions", method 10), built from each rate's Wilson interval
    ``(l_i, u_i)``: ``d - sqrt((p1 - l1)^2 + (u2 - p2)^2)`` to
    ``d + sqrt((u1 - p1)^2 + (p2 - l2)^2)``. Returns ``(difference, low, high)``. Unlike the
    Wald interval it stays inside [-1, 1] and keeps its coverage near 0 and 1, e.g. for the
    fractions of seeds useful in two settings."""
    k1, n1 = _counts(k1, n1, "k1")
    k2, n2 = _counts(k2, n2, "k2")
    p1, p2 = k1 / n1, k2 / n2
    l1, u1 = wilson_interval(k1, n1, confidence)
    l2, u2 = wilson_interval(k2, n2, confidence)
    d = p1 - p2
    low = d - np.sqrt((p1 - l1) ** 2 + (u2 - p2) ** 2)
    high = d + np.sqrt((u1 - p1) ** 2 + (p2 - l2) ** 2)
    return float(d), float(low), float(high)


def clopper_pearson_interval(k, n, confidence: float = 0.95) -> tuple[float, float]:
    """Clopper--Pearson ("exact") interval for a binomial rate ``k / n``:
    ``[Beta^-1(alpha/2; k, n-k+1), Beta^-1(1-alpha/2; k+1, n-k)]``, with 0 for ``k = 0`` and
    1 for ``k = n``. Conservative (coverage >= confidence)."""
    confidence = check_confidence(confidence)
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
    confidence = check_confidence(confidence)
    check_choice("nan_policy", nan_policy, NAN_POLICIES)
    if n is None:
        arr = np.asarray(k_or_bool_array)
        if arr.ndim == 0:
            raise ConfigError(
                "rate: pass n together with a count k, or an array of outcomes (one per seed)"
            )
        arr = as_array("outcomes", arr)
        arr = arr[~nan_check("outcomes", arr, nan_policy)]
        need("outcomes", arr.size, at_least=1)
        if not np.all((arr == 0) | (arr == 1)):
            raise ConfigError("outcomes must be booleans or 0/1 values (one per seed)")
        k, n = int(arr.sum()), int(arr.size)
    else:
        k, n = _counts(k_or_bool_array, n)
    f = wilson_interval if method == "wilson" else clopper_pearson_interval
    low, high = f(k, n, confidence)
    return Estimate(k / n, float(low), float(high), confidence, method, n)


def threshold_profile(
    x, thresholds, *, at_least: bool = True, also=None, confidence: float = 0.95
) -> dict:
    """A rate as a curve over its threshold (like a performance profile): for each ``t`` of
    ``thresholds``, the fraction of the entries of ``x`` (one per seed) with ``x >= t``
    (``at_least``) or ``x <= t`` (not ``at_least``), and, where ``also`` (bool per seed, e.g.
    the other half of a criterion) is given, with ``also`` true as well; NaN entries never
    pass. Returns ``{"threshold", "fraction", "low", "high"}`` (arrays; the band is each point's
    Wilson interval, pointwise, not simultaneous)."""
    x = as_array("x", x).astype(np.float64).reshape(-1)
    t = as_array("thresholds", thresholds).astype(np.float64).reshape(-1)
    need("x", x.size, at_least=1)
    need("thresholds", t.size, at_least=1)
    if not np.all(np.isfinite(t)):
        raise ConfigError("thresholds must be finite numbers")
    ok = np.ones_like(x, bool) if also is None else np.asarray(also, bool).reshape(-1)
    if ok.shape != x.shape:
        raise ConfigError(f"also has {ok.size} entries: expected one per entry of x ({x.size})")
    with np.errstate(invalid="ignore"):
        passes = (x[None] >= t[:, None]) if at_least else (x[None] <= t[:, None])
    k = (passes & ok[None] & np.isfinite(x)[None]).sum(1)
    bands = np.array([wilson_interval(int(ki), x.size, confidence) for ki in k])
    return {"threshold": t, "fraction": k / x.size, "low": bands[:, 0], "high": bands[:, 1]}
