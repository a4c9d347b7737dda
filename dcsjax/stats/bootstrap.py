"""Bootstrap confidence intervals over seeds: :func:`bootstrap_ci`, :func:`difference_ci`, and
the statistics they resample (``"mean"``, ``"median"``, ``"iqm"`` -- :func:`iqm` -- or a
callable)."""

from __future__ import annotations

import inspect
from collections.abc import Callable
from typing import Any

import numpy as np
from scipy import stats as _st

from dcsjax.stats.base import Estimate, as_array, nan_check, need, sample_1d
from dcsjax.stats.resampling import (
    CHUNK_ELEMENTS,
    apply_statistic,
    bootstrap_interval,
    check_resampling,
    jackknife_values,
    make_rng,
    resample,
)
from dcsjax.validation import ConfigError, check_choice, check_int

__all__ = ["bootstrap_ci", "difference_ci", "iqm"]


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
    arr = as_array("x", x)
    nan_check("x", arr, "raise")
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


def _scalar(v):
    a = np.asarray(v, np.float64)
    return float(a) if a.ndim == 0 else a


def _bootstrap_last(x: np.ndarray, stat: Callable, confidence, n_resamples, method, rng):
    """Bootstrap over the last axis of NaN-free ``x[..., n]`` (one index matrix for all)."""
    n = x.shape[-1]
    batch = max(1, int(np.prod(x.shape[:-1])))
    theta = apply_statistic(stat, x)

    def draw(r, size):
        return apply_statistic(stat, x[..., r.integers(0, n, size=(size, n))])

    boot = resample(draw, rng, n_resamples, CHUNK_ELEMENTS // (batch * n))
    low, high, used = bootstrap_interval(
        theta, boot, lambda: [jackknife_values(stat, x)], confidence, method
    )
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
    confidence = check_resampling(confidence, n_resamples, method, nan_policy)
    rng = make_rng(seed)
    arr = as_array("x", x)
    axis = check_int("axis", axis, lo=-arr.ndim, hi=arr.ndim - 1)
    arr = np.moveaxis(arr, axis, -1)
    nan = nan_check("x", arr, nan_policy)
    if not nan.any():
        need("x", arr.shape[-1])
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
        need("x", row.size, dropped=int(nan[ix].sum()))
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
    confidence = check_resampling(confidence, n_resamples, method, nan_policy)
    if not isinstance(paired, bool | np.bool_):
        raise ConfigError(f"paired = {paired!r} has the wrong type: expected True or False")
    rng = make_rng(seed)
    if paired:
        xa, xb = as_array("a", a), as_array("b", b)
        if xa.ndim != 1 or xb.ndim != 1 or xa.shape != xb.shape:
            raise ConfigError(
                f"paired=True needs a and b of equal length (1-D): got shapes {xa.shape} and "
                f"{xb.shape}"
            )
        nan = nan_check("a", xa, nan_policy) | nan_check("b", xb, nan_policy)
        xa, xb = xa[~nan], xb[~nan]
        n = xa.size
        need("pairs (a, b)", n, dropped=int(nan.sum()))
        theta = apply_statistic(stat, xa) - apply_statistic(stat, xb)

        def draw(r, size):
            idx = r.integers(0, n, size=(size, n))
            return apply_statistic(stat, xa[idx]) - apply_statistic(stat, xb[idx])

        def jack():
            return [jackknife_values(stat, xa) - jackknife_values(stat, xb)]

        boot = resample(draw, rng, n_resamples, CHUNK_ELEMENTS // (2 * n))
        n_out: Any = int(n)
    else:
        xa = sample_1d("a", a, nan_policy)
        xb = sample_1d("b", b, nan_policy)
        na, nb = xa.size, xb.size
        sa, sb = apply_statistic(stat, xa), apply_statistic(stat, xb)
        theta = sa - sb

        def draw(r, size):
            ia = r.integers(0, na, size=(size, na))
            ib = r.integers(0, nb, size=(size, nb))
            return apply_statistic(stat, xa[ia]) - apply_statistic(stat, xb[ib])

        def jack():
            return [jackknife_values(stat, xa) - sb, sa - jackknife_values(stat, xb)]

        boot = resample(draw, rng, n_resamples, CHUNK_ELEMENTS // (na + nb))
        n_out = (int(na), int(nb))
    low, high, used = bootstrap_interval(theta, boot, jack, confidence, method)
    return Estimate(float(theta), float(low), float(high), confidence, used, n_out)
