"""The bootstrap engine behind :mod:`dcsjax.stats`: seeds, chunked index-matrix resampling,
the jackknife and the percentile / BCa interval from the resampled values."""

from __future__ import annotations

import warnings
from collections.abc import Callable

import numpy as np
from scipy import stats as _st

from dcsjax.stats.base import NAN_POLICIES, check_confidence
from dcsjax.validation import ConfigError, check_choice, check_int

__all__ = [
    "CHUNK_ELEMENTS",
    "apply_statistic",
    "bootstrap_interval",
    "check_resampling",
    "jackknife_values",
    "make_rng",
    "resample",
]


# [decision] at most this many float64 elements (32 MiB) per resampling / jackknife chunk.
CHUNK_ELEMENTS = 1 << 22
_METHODS = ("percentile", "bca")


def make_rng(seed: int | np.random.Generator) -> np.random.Generator:
    if isinstance(seed, np.random.Generator):
        return seed
    if isinstance(seed, bool | np.bool_) or not isinstance(seed, int | np.integer):
        raise ConfigError(
            f"seed = {seed!r} has the wrong type: expected an integer >= 0 or a "
            "numpy.random.Generator"
        )
    return np.random.default_rng(check_int("seed", seed, lo=0))


def check_resampling(confidence, n_resamples, method, nan_policy) -> float:
    confidence = check_confidence(confidence)
    check_int("n_resamples", n_resamples, lo=1)
    check_choice("method", method, _METHODS)
    check_choice("nan_policy", nan_policy, NAN_POLICIES)
    return confidence


def apply_statistic(stat: Callable, x: np.ndarray) -> np.ndarray:
    out = np.asarray(stat(x, axis=-1), np.float64)
    if out.shape != x.shape[:-1]:
        raise ConfigError(
            f"statistic returned shape {out.shape} for input {x.shape}: it must reduce the "
            "last axis to one number"
        )
    return out


def resample(draw: Callable, rng: np.random.Generator, n_resamples: int, chunk: int):
    parts, left = [], n_resamples
    while left:
        size = min(left, max(1, chunk))
        parts.append(draw(rng, size))
        left -= size
    return np.concatenate(parts, axis=-1)


def jackknife_values(stat: Callable, x: np.ndarray) -> np.ndarray:
    """Leave-one-out values ``stat(x without x_i)`` along the last axis: ``(..., n)``."""
    n = x.shape[-1]
    batch = max(1, int(np.prod(x.shape[:-1])))
    rows = max(1, CHUNK_ELEMENTS // (batch * max(1, n - 1)))
    j = np.arange(n - 1)[None, :]
    out = []
    for start in range(0, n, rows):
        i = np.arange(start, min(n, start + rows))[:, None]
        out.append(apply_statistic(stat, x[..., j + (j >= i)]))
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


def bootstrap_interval(theta, boot, jackknife: Callable, confidence: float, method: str):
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
