"""Statistics over seeds (NumPy/SciPy; seeded and reproducible).

So far: Wilson score intervals for rates (fraction learned, fraction diverged) and moving
averages / quantile bands for learning curves.
"""

from __future__ import annotations

import numpy as np
from scipy import stats as _st

from dcsjax.validation import ConfigError, check_real


def wilson_interval(successes, n, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval for a binomial rate ``successes / n``."""
    check_real("confidence", confidence, lo=0.0, hi=1.0, lo_open=True, hi_open=True)
    k, n = int(successes), int(n)
    if n <= 0 or k < 0 or k > n:
        raise ConfigError(f"wilson_interval: need 0 <= successes <= n and n > 0, got {k}/{n}")
    z = _st.norm.ppf(0.5 + confidence / 2)
    p = k / n
    den = 1 + z**2 / n
    center = (p + z**2 / (2 * n)) / den
    half = z * np.sqrt(p * (1 - p) / n + z**2 / (4 * n**2)) / den
    return max(0.0, center - half), min(1.0, center + half)


def moving_average(x: np.ndarray, window: int, axis: int = -1) -> np.ndarray:
    """Trailing moving average over ``window`` entries along ``axis``, ignoring NaNs (the first
    entries average what is there). Used for the paper's 100-trial averages (Fig. 6)."""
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
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            return np.nanquantile(np.asarray(x, np.float64), q, axis=axis)
