"""Shared pieces of :mod:`dcsjax.stats`: the result types (:class:`Estimate`,
:class:`TestResult`) and the input checks every statistic uses."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from dcsjax.validation import ConfigError, check_real

__all__ = [
    "NAN_POLICIES",
    "Estimate",
    "TestResult",
    "as_array",
    "as_numbers",
    "check_alpha",
    "check_confidence",
    "nan_check",
    "need",
    "sample_1d",
]


NAN_POLICIES = ("raise", "omit")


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


def check_confidence(confidence: float) -> float:
    check_real("confidence", confidence, lo=0.0, hi=1.0, lo_open=True, hi_open=True)
    return float(confidence)


def check_alpha(alpha: float) -> float:
    check_real("alpha", alpha, lo=0.0, hi=1.0, lo_open=True, hi_open=True)
    return float(alpha)


def as_numbers(name: str, x: Any) -> np.ndarray:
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


def as_array(name: str, x: Any) -> np.ndarray:
    """:func:`as_numbers` without infinite values."""
    arr = as_numbers(name, x)
    # [decision] +-inf is always refused (a diverged run is an event to count and report, not a
    # value to resample), whatever nan_policy says.
    n_inf = int(np.sum(np.isinf(arr)))
    if n_inf:
        raise ConfigError(
            f"{name} contains {n_inf} infinite value(s): replace diverged runs explicitly "
            "(or drop them as NaN with nan_policy='omit') and report how many there were"
        )
    return arr


def nan_check(name: str, arr: np.ndarray, nan_policy: str) -> np.ndarray:
    """Boolean mask of NaNs; raises under ``nan_policy="raise"``."""
    nan = np.isnan(arr)
    if nan_policy == "raise" and nan.any():
        raise ConfigError(
            f"{name} contains {int(nan.sum())} NaN value(s) of {arr.size}: statistics never "
            "average NaNs silently; pass nan_policy='omit' to drop them (the returned n then "
            "says how many values were used)"
        )
    return nan


def need(name: str, n: int, at_least: int = 2, dropped: int = 0) -> None:
    if n < at_least:
        extra = f" after dropping {dropped} NaN(s)" if dropped else ""
        raise ConfigError(f"{name} has {n} value(s){extra}: need at least {at_least}")


def sample_1d(name: str, x: Any, nan_policy: str, at_least: int = 2) -> np.ndarray:
    arr = as_array(name, x)
    if arr.ndim != 1:
        raise ConfigError(f"{name} has shape {arr.shape}: expected a 1-D array (one per seed)")
    nan = nan_check(name, arr, nan_policy)
    arr = arr[~nan]
    need(name, arr.size, at_least, int(nan.sum()))
    return arr
