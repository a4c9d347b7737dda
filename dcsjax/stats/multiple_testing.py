"""Multiple comparisons: :func:`holm` (family-wise error rate) and
:func:`benjamini_hochberg` (false discovery rate), for p-values of any shape."""

from __future__ import annotations

import numpy as np

from dcsjax.stats.base import check_alpha
from dcsjax.validation import ConfigError, check_real

__all__ = ["benjamini_hochberg", "holm"]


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
    alpha = check_alpha(alpha)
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
    alpha = check_alpha(alpha)
    p, shape = _pvalues(pvalues)
    m = p.size
    order = np.argsort(p, kind="stable")
    scaled = m * p[order] / np.arange(1, m + 1)
    adj = np.empty(m)
    adj[order] = np.minimum(1.0, np.minimum.accumulate(scaled[::-1])[::-1])
    return (adj <= alpha).reshape(shape), adj.reshape(shape)
