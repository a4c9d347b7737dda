"""Validation of user-supplied values, outside ``jit``.

Every user-facing constructor calls these helpers *before* anything is traced or compiled, so
a bad value fails fast with a message that names the field and the allowed range, e.g.::

    ConfigError: DCSParams.d = -1.0 is out of range: must be > 0

Values may be Python scalars or arrays (a batch of hyper-parameters for ``vmap``); every
element is checked.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable
from typing import Any

import numpy as np


class ConfigError(ValueError):
    """A user-supplied value is invalid. The message names the field and the allowed range."""


def _as_array(name: str, value: Any) -> np.ndarray:
    wrong = f"{name} = {value!r} has the wrong type: expected a number or an array of numbers"
    if value is None or isinstance(value, str | bytes | bool | np.bool_):
        raise ConfigError(wrong)
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError):
        raise ConfigError(wrong) from None
    if raw.dtype.kind not in "iuf":  # no bools, strings, objects or complex numbers
        raise ConfigError(wrong)
    return raw.astype(np.float64)


def _show(arr: np.ndarray) -> str:
    if arr.ndim == 0:
        return repr(arr.item())
    return " ".join(np.array2string(arr, threshold=6).split())  # one line


def check_real(
    name: str,
    value: Any,
    *,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    hi_open: bool = False,
) -> None:
    """Check that ``value`` (scalar or array) is finite and inside the given interval.

    ``lo``/``hi`` of ``None`` mean unbounded; ``*_open`` make a bound strict.
    """
    arr = _as_array(name, value)
    if arr.size == 0:
        raise ConfigError(f"{name} is empty: expected a number")
    lo_s = "(" if lo_open else "["
    hi_s = ")" if hi_open else "]"
    rng = f"{lo_s}{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}{hi_s}"
    if lo is not None and hi is None:
        rng = f"> {lo}" if lo_open else f">= {lo}"
    elif hi is not None and lo is None:
        rng = f"< {hi}" if hi_open else f"<= {hi}"
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{name} = {_show(arr)} is not finite: must be a finite number {rng}")
    bad = np.zeros(arr.shape, bool)
    if lo is not None:
        bad |= (arr <= lo) if lo_open else (arr < lo)
    if hi is not None:
        bad |= (arr >= hi) if hi_open else (arr > hi)
    if np.any(bad):
        raise ConfigError(f"{name} = {_show(arr)} is out of range: must be {rng}")


def check_float32(
    name: str,
    value: Any,
    *,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    hi_open: bool = False,
) -> None:
    """Check that ``value`` still passes :func:`check_real` once converted to ``float32``, the
    dtype every traced program sees: ``1e39`` would become ``inf`` and ``1e-50`` (where
    ``> 0`` is required) would become ``0``."""
    arr = _as_array(name, value)
    with np.errstate(over="ignore", under="ignore"):
        f32 = arr.astype(np.float32).astype(np.float64)
    head = f"{name} = {_show(arr)} does not survive conversion to float32"
    if np.all(np.isfinite(arr)) and not np.all(np.isfinite(f32)):
        big = float(np.finfo(np.float32).max)
        raise ConfigError(f"{head} (overflows to inf): must be within +-{big:.3g}")
    try:
        check_real(name, f32, lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open)
    except ConfigError as e:
        raise ConfigError(f"{head} (becomes {_show(f32)}): {str(e).split(': ', 1)[-1]}") from None


def check_int(name: str, value: Any, *, lo: int | None = None, hi: int | None = None) -> int:
    """Check a static integer (a shape): a Python/NumPy integer inside ``[lo, hi]``."""
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer):
        raise ConfigError(f"{name} = {value!r} has the wrong type: expected an integer")
    v = int(value)
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        rng = f"[{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}]"
        raise ConfigError(f"{name} = {v} is out of range: must be an integer in {rng}")
    return v


def check_choice(name: str, value: Any, choices: Iterable[str]) -> str:
    """Check that ``value`` is one of ``choices`` (with a "did you mean" hint)."""
    choices = list(choices)
    if value not in choices:
        hint = difflib.get_close_matches(str(value), choices, n=1)
        extra = f" (did you mean {hint[0]!r}?)" if hint else ""
        raise ConfigError(f"{name} = {value!r} is not allowed: choose one of {choices}{extra}")
    return value


def check_keys(where: str, given: Iterable[str], allowed: Iterable[str]) -> None:
    """Refuse unknown keys with a "did you mean" hint."""
    allowed = list(allowed)
    for key in given:
        if key not in allowed:
            hint = difflib.get_close_matches(key, allowed, n=1)
            extra = f"; did you mean {hint[0]!r}?" if hint else ""
            raise ConfigError(
                f"{where}: unknown key {key!r}{extra} (allowed: {', '.join(sorted(allowed))})"
            )


def check_shape(name: str, value: Any, shape: tuple[int | None, ...]) -> np.ndarray:
    """Check an array's trailing shape (``None`` = any length) and finiteness."""
    arr = _as_array(name, value)
    ok = arr.ndim == len(shape) and all(s is None or s == a for s, a in zip(shape, arr.shape))
    if not ok:
        want = "(" + ", ".join("any" if s is None else str(s) for s in shape) + ")"
        raise ConfigError(f"{name} has shape {arr.shape}: expected {want}")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{name} contains non-finite values")
    return arr
