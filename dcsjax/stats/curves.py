"""Learning curves over seeds: :func:`moving_average`, :func:`quantile_band` and
:func:`learning_curve_band` (NaN-aware, so diverged seeds drop out visibly),
:func:`lasting_start` (where a run's final streak of passing checks starts), and curves of runs
measured at their own points (e.g. env steps) on one grid: :func:`on_grid`, :func:`band_over`
(quantiles) and :func:`fraction_over` (a fraction with its Wilson interval)."""

from __future__ import annotations

import warnings

import numpy as np

from dcsjax.stats.base import as_numbers
from dcsjax.stats.rates import wilson_interval
from dcsjax.validation import ConfigError, check_int, check_real

__all__ = [
    "band_over",
    "fraction_over",
    "lasting_start",
    "learning_curve_band",
    "moving_average",
    "on_grid",
    "quantile_band",
]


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
    arr = as_numbers("x", x)  # NaN/inf allowed: moving_average skips them, "n" counts the rest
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


def lasting_start(passes, valid=None, at_least: int = 3) -> np.ndarray:
    """Where each run's lasting pass starts: ``passes`` and ``valid`` are ``(run, check)``
    (``valid``: the checks that count, e.g. not those after the run had finished; default all).
    A run has a lasting pass when its last ``at_least`` or more valid checks all pass; the
    result is the index of the first check of that final streak, -1 for a run without one
    (``at_least = 1``: the streak may be the last valid check alone)."""
    at_least = check_int("at_least", at_least, lo=1)
    p = np.asarray(passes, bool)
    if p.ndim != 2:
        raise ConfigError(f"passes must be (run, check); got shape {p.shape}")
    v = np.ones_like(p) if valid is None else np.asarray(valid, bool)
    if v.shape != p.shape:
        raise ConfigError(f"valid has shape {v.shape}: expected that of passes {p.shape}")
    # the final streak: this valid check and every later valid one pass
    streak = np.flip(np.cumprod(np.flip(p | ~v, 1), 1), 1).astype(bool) & v
    length = streak.sum(1)  # the streak is a suffix of the valid checks
    first = np.where(streak.any(1), streak.argmax(1), -1)
    return np.where(length >= at_least, first, -1)


def on_grid(x, y, grid) -> np.ndarray:
    """Runs measured at their own points, carried onto one grid: ``x`` and ``y`` are
    ``(runs, points)`` (each run's ``x`` increasing; NaN marks a point it did not measure),
    ``grid`` increasing; returns ``(runs, len(grid))``, each run's ``y`` at its last point with
    ``x <= grid``. [decision] Step-wise, not interpolated: a cumulative count or a check's
    verdict holds until the next measurement. NaN before a run's first point and beyond its
    last one (a run is never extrapolated)."""
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    grid = np.asarray(grid, np.float64)
    if x.ndim != 2 or x.shape != y.shape:
        raise ConfigError(f"on_grid: x {x.shape} and y {y.shape} must be equal (runs, points)")
    if grid.ndim != 1 or not np.all(np.diff(grid) > 0):
        raise ConfigError("on_grid: grid must be a strictly increasing 1-d array")
    out = np.full((x.shape[0], grid.size), np.nan)
    for r in range(x.shape[0]):
        ok = np.isfinite(x[r])
        xr, yr = x[r, ok], y[r, ok]
        if not xr.size:
            continue
        if np.any(np.diff(xr) < 0):
            raise ConfigError(f"on_grid: run {r}'s x is not increasing")
        j = np.searchsorted(xr, grid, side="right") - 1
        inside = (j >= 0) & (grid <= xr[-1])
        out[r, inside] = yr[j[inside]]
    return out


def band_over(x, y, grid, q=(0.25, 0.5, 0.75)) -> dict[str, np.ndarray]:
    """The quantiles over runs of ``y`` against ``x`` (:func:`on_grid`): ``{"grid", "low",
    "mid", "high", "n"}``, ``n`` the runs measured at each grid point (the quantiles are over
    them)."""
    g = on_grid(x, y, grid)
    lo, mid, hi = quantile_band(g, q, axis=0)
    return {
        "grid": np.asarray(grid, np.float64),
        "low": lo,
        "mid": mid,
        "high": hi,
        "n": np.isfinite(g).sum(axis=0),
    }


def fraction_over(x, passed, grid, confidence: float = 0.95) -> dict[str, np.ndarray]:
    """The fraction of runs whose last verdict (``passed``, boolean, against ``x``:
    :func:`on_grid`) at each grid point is a pass, with its Wilson interval: ``{"grid",
    "mid", "low", "high", "n"}`` over the runs measured there (NaN where none is)."""
    g = on_grid(x, np.where(np.isfinite(np.asarray(x, np.float64)), passed, np.nan), grid)
    n = np.isfinite(g).sum(axis=0)
    k = np.nansum(g, axis=0)
    mid, lo, hi = (np.full(n.shape, np.nan) for _ in range(3))
    for i in np.flatnonzero(n):
        mid[i] = k[i] / n[i]
        lo[i], hi[i] = wilson_interval(int(k[i]), int(n[i]), confidence)
    return {"grid": np.asarray(grid, np.float64), "low": lo, "mid": mid, "high": hi, "n": n}
