"""Checks of a results Dataset and of the names a plot is asked for, and selection of grid
points (``where=``): the data-side helpers every plot and metric of :mod:`dcsjax.plots` share."""

from __future__ import annotations

import difflib
import json
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import xarray as xr

from dcsjax.validation import ConfigError

RUN_DIMS = ("seed", "trial", "eval")


# ---- validation and selection ----------------------------------------------------------------


def hint(name: str, choices: Sequence[str]) -> str:
    close = difflib.get_close_matches(str(name), list(choices), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def check_ds(ds) -> None:
    if not isinstance(ds, xr.Dataset):
        raise ConfigError(f"expected an xarray.Dataset (e.g. dcsjax.results.load), got {type(ds)}")


def grid_axes(ds: xr.Dataset) -> list[str]:
    """The grid dims of a sweep, in order: ``ds.attrs["grid_axes"]`` (JSON list) restricted to the
    dims still present (a ``ds.sel`` may have dropped some). Without the attribute, the dims of the
    variables other than ``seed``/``trial``/``eval`` (so hand-built Datasets work); ``[]`` for a
    single run."""
    raw = ds.attrs.get("grid_axes")
    if raw is not None:
        axes = json.loads(raw) if isinstance(raw, str) else list(raw)
        return [a for a in axes if a in ds.dims]
    seen: list[str] = []
    for v in ds.data_vars.values():
        seen += [d for d in v.dims if d not in RUN_DIMS and d not in seen]
    return seen


def check_axis(ds: xr.Dataset, axis: str) -> str:
    axes = grid_axes(ds)
    if axis not in axes:
        if not axes:
            raise ConfigError(f"unknown grid axis {axis!r}; this dataset has no grid axes")
        raise ConfigError(
            f"unknown grid axis {axis!r}; grid axes are {', '.join(axes)}{hint(axis, axes)}"
        )
    return axis


def check_var(ds: xr.Dataset, var: str, *, kind: str = "variable") -> xr.DataArray:
    if var not in ds.data_vars:
        names = sorted(map(str, ds.data_vars))
        raise ConfigError(
            f"unknown {kind} {var!r}; variables are {', '.join(names)}{hint(var, names)}"
        )
    return ds[var]


def is_numeric(values: np.ndarray) -> bool:
    return np.asarray(values).dtype.kind in "iuf"


def fmt(v: Any) -> str:
    if isinstance(v, bytes | np.bytes_):
        return v.decode()
    if isinstance(v, str | np.str_) or not is_numeric(np.asarray(v)):
        return str(v)
    if np.asarray(v).dtype.kind in "iu" or float(v).is_integer() and abs(float(v)) < 1e4:
        return str(int(v))
    return f"{float(v):.3g}"


def _index_of(coord: np.ndarray, axis: str, value: Any) -> int:
    if is_numeric(coord):
        try:
            hit = np.flatnonzero(np.isclose(coord.astype(float), float(value), rtol=1e-6, atol=0))
        except (TypeError, ValueError):
            hit = np.array([], int)
    else:
        hit = np.flatnonzero(coord.astype(str) == str(value))
    if hit.size == 0:
        shown = [fmt(c) for c in coord]
        raise ConfigError(
            f"where: {axis} = {value!r} is not on the grid; values are {', '.join(shown)}"
            + ("" if is_numeric(coord) else hint(value, shown))
        )
    return int(hit[0])


def select(ds: xr.Dataset, where: Mapping[str, Any] | None) -> xr.Dataset:
    """Fix (a scalar) or subset (a list) grid axes; values match to a relative 1e-6."""
    if not where:
        return ds
    if not isinstance(where, Mapping):
        raise ConfigError(f"where must be a dict {{grid axis: value}}, got {where!r}")
    for axis, value in where.items():
        check_axis(ds, axis)
        coord = ds[axis].values
        if isinstance(value, list | tuple | np.ndarray):
            ds = ds.isel({axis: [_index_of(coord, axis, v) for v in value]})
        else:
            ds = ds.isel({axis: _index_of(coord, axis, value)})
    return ds


def sort_axes(obj, axes: Sequence[str]):
    """Order numeric grid axes by value (categorical axes keep their order)."""
    for a in axes:
        if a in obj.coords and obj[a].ndim == 1 and is_numeric(obj[a].values):
            obj = obj.sortby(a)
    return obj
