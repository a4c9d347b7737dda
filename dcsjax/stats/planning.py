"""Planning experiments: :func:`power` and :func:`seeds_needed` for a two-sided two-sample
t test or two proportions."""

from __future__ import annotations

import math

from scipy import stats as _st

from dcsjax.stats.base import check_alpha
from dcsjax.validation import ConfigError, check_choice, check_int, check_real

__all__ = ["power", "seeds_needed"]


_TESTS = ("welch", "proportions")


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
    alpha = check_alpha(alpha)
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
