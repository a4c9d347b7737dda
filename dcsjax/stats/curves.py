"""Learning curves over seeds: :func:`moving_average`, :func:`quantile_band` and
:func:`learning_curve_band` (NaN-aware, so diverged seeds drop out visibly), and
:func:`lasting_start` (where a run's final streak of passing checks starts)."""

from __future__ import annotations

import warnings

import numpy as np

from dcsjax.stats.base import as_numbers
from dcsjax.validation import ConfigError, check_int, check_real

__all__ = ["lasting_start", "learning_curve_band", "moving_average", "quantile_band"]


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
