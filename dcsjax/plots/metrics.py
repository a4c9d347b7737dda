"""The numbers behind the figures of :mod:`dcsjax.plots`: one value per run of a metric
(:func:`metric_over_seeds`, :func:`final_mean`) and its statistic with an interval per grid point
(:func:`summarize`)."""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
import xarray as xr

from dcsjax.plots.selection import (
    check_axis,
    check_ds,
    check_var,
    grid_axes,
    hint,
    select,
    sort_axes,
)
from dcsjax.stats import wilson_interval
from dcsjax.validation import ConfigError, check_choice, check_int, check_real

BUILTIN_METRICS = ("learned", "met_criterion", "trials_to_criterion")
_LABELS = {
    "learned": "fraction learned (final evaluation)",
    "met_criterion": "fraction that ever met the criterion",
    "trials_to_criterion": "trials to criterion",
    "diverged": "fraction diverged",
}

Metric = str | Callable[[xr.Dataset], xr.DataArray]


# ---- bootstrap (temporary) -------------------------------------------------------------------


def bootstrap_interval(
    values, seed, *, stat: str = "median", confidence: float = 0.95, n_boot: int = 2000
):
    """Percentile-bootstrap interval ``(lo, hi)`` of the median (or mean) of 1-D ``values``.

    NaNs are dropped. Finite values go to :func:`dcsjax.stats.bootstrap_ci`; with +inf
    (censored: a seed that never met the criterion) present, which that function refuses by
    design, the same percentile bootstrap is taken on order statistics without interpolation
    (interpolating would turn inf into nan) [decision]. Reproducible for a given ``seed``.
    """
    from dcsjax.stats import bootstrap_ci

    v = np.asarray(values, np.float64).ravel()
    v = v[~np.isnan(v)]
    if v.size == 0:
        return math.nan, math.nan
    rng = np.random.default_rng(seed)
    if np.isfinite(v).all():
        est = bootstrap_ci(v, statistic=stat, confidence=confidence, n_resamples=n_boot, seed=rng)
        return float(est.low), float(est.high)
    f = np.median if stat == "median" else np.mean
    boot = np.sort(f(v[rng.integers(0, v.size, (n_boot, v.size))], axis=1))
    a = (1.0 - confidence) / 2
    lo, hi = int(np.floor(a * (n_boot - 1))), int(np.ceil((1 - a) * (n_boot - 1)))
    return float(boot[lo]), float(boot[hi])


# ---- metrics ---------------------------------------------------------------------------------


def final_mean(ds: xr.Dataset, var: str, last: int = 500) -> xr.DataArray:
    """Per run, the mean of the per-trial variable ``var`` over its last ``last`` *reached*
    trials (a callable metric: ``functools.partial(final_mean, var="collided")``).

    [decision] Seeds advance through trials at their own pace, so trials not reached are NaN at
    different places; each seed's own last ``last`` finite trials are used (all of them if it
    reached fewer; NaN if none). Example::

        final_mean(ds, "speed", last=200).median("seed")
    """
    check_ds(ds)
    last = check_int("final_mean: last", last, lo=1)
    x = check_var(ds, var)
    if "trial" not in x.dims:
        raise ConfigError(f"final_mean: {var!r} has no 'trial' dim")

    def per_run(a: np.ndarray) -> np.ndarray:
        a = np.asarray(a, np.float64)
        ok = np.isfinite(a)
        from_end = np.cumsum(ok[..., ::-1], axis=-1)[..., ::-1]  # rank counted from the end
        use = ok & (from_end <= last)
        n = use.sum(-1)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(n > 0, np.where(use, a, 0.0).sum(-1) / np.maximum(n, 1), np.nan)

    out = xr.apply_ufunc(per_run, x, input_core_dims=[["trial"]])
    out.name = f"final_{var}"
    out.attrs = {"long_name": f"{var}, mean of the last {last} trials"}
    return out


def _metric_names(ds: xr.Dataset) -> list[str]:
    names = list(BUILTIN_METRICS)
    for name, v in ds.data_vars.items():
        if "seed" in v.dims and "trial" not in v.dims and name not in names:
            names.append(str(name))
    return names


def metric_over_seeds(ds: xr.Dataset, metric: Metric) -> xr.DataArray:
    """One value per run of ``metric``, dims ``(grid..., seed)`` (grid axes in ``grid_axes``
    order; a callable's result may lack some of them).

    ``trials_to_criterion`` is float with never-met seeds as ``+inf`` ([decision], see the module
    docstring); its ``attrs["budget"]`` is the number of trials. Booleans stay boolean (rates).
    Example::

        metric_over_seeds(ds, "trials_to_criterion").median("seed")   # inf = not reached
    """
    check_ds(ds)
    if "seed" not in ds.dims:
        raise ConfigError("the dataset has no 'seed' dim (one value per seed expected)")
    axes = grid_axes(ds)
    if callable(metric):
        da = metric(ds)
        if not isinstance(da, xr.DataArray) or "seed" not in da.dims:
            raise ConfigError(f"metric {metric!r} must return a DataArray with a 'seed' dim")
        extra = [d for d in da.dims if d != "seed" and d not in axes]
        if extra:
            raise ConfigError(
                f"metric {getattr(metric, '__name__', metric)!r} returned extra dims {extra}: "
                f"only the grid axes {axes} and 'seed' are allowed"
            )
        if da.name is None:
            da = da.rename(getattr(metric, "__name__", "metric"))
    elif metric in ("trials_to_criterion", "met_criterion"):
        ttc = check_var(ds, "trials_to_criterion", kind="metric")
        if metric == "met_criterion":
            da = (ttc >= 0).rename("met_criterion")
        else:
            v = ttc.astype(np.float64)
            da = v.where(v >= 0, np.inf).rename("trials_to_criterion")
            if "trial" in ds.dims:
                da.attrs["budget"] = int(ds.sizes["trial"])
    else:
        names = _metric_names(ds)
        if metric not in names:
            raise ConfigError(
                f"unknown metric {metric!r}; metrics are {', '.join(names)}{hint(metric, names)}"
                " or a callable(ds) -> DataArray over seed"
            )
        da = ds[metric]
        if "eval" in da.dims:
            da = da.isel(eval=-1, drop=True)  # the final evaluation
        bad = [d for d in da.dims if d != "seed" and d not in axes]
        if bad:
            raise ConfigError(f"metric {metric!r} has dims {da.dims}; not one value per seed")
    if da.dtype.kind not in "bif":
        da = da.astype(np.float64)
    return da.transpose(*[a for a in axes if a in da.dims], "seed")


def metric_label(da: xr.DataArray) -> str:
    return _LABELS.get(str(da.name), da.attrs.get("long_name", str(da.name)))


def summarize(
    ds: xr.Dataset,
    metric: Metric = "learned",
    dims: Sequence[str] = (),
    *,
    where: Mapping[str, Any] | None = None,
    ci: float = 0.95,
    seed: int = 0,
    stat: str = "median",
) -> xr.Dataset:
    """The metric's statistic and interval per grid point of ``dims``, other grid axes pooled.

    Returns a Dataset over ``dims`` (numeric axes sorted) with ``estimate``, ``lo``, ``hi`` and
    ``n`` (runs), plus ``k`` (successes) for rates and ``n_never`` (censored runs) for
    ``trials_to_criterion``. Rates: ``k/n`` and the Wilson interval; continuous metrics: the
    median (or ``stat="mean"``) with a percentile-bootstrap interval, seeded per cell from
    ``seed`` so results are reproducible. Example::

        s = summarize(ds, "learned", ["beta_mu"])
        s.estimate.sel(beta_mu=1e-3).item(), s.lo.item(), s.hi.item()
    """
    check_real("ci", ci, lo=0.0, hi=1.0, lo_open=True, hi_open=True)
    check_choice("stat", stat, ["median", "mean"])
    ds = select(ds, where)
    dims = list(dims)
    for d in dims:
        check_axis(ds, d)
    if len(set(dims)) != len(dims):
        raise ConfigError(f"dims {dims} repeat an axis")
    da = sort_axes(metric_over_seeds(ds, metric), dims)
    missing = [d for d in dims if d not in da.dims]
    if missing:
        raise ConfigError(f"metric {str(da.name)!r} does not vary along {missing}")
    pooled = [a for a in da.dims if a not in dims and a != "seed"]
    arr = da.transpose(*dims, *pooled, "seed").values
    shape = arr.shape[: len(dims)]
    arr = arr.reshape(*shape, -1)
    rate = arr.dtype.kind == "b"
    out = {k: np.full(shape, np.nan) for k in ("estimate", "lo", "hi")}
    n = np.zeros(shape, np.int64)
    k = np.zeros(shape, np.int64)
    n_never = np.zeros(shape, np.int64)
    for flat, idx in enumerate(np.ndindex(*shape)):
        v = arr[idx]
        if rate:
            n[idx], k[idx] = v.size, int(v.sum())
            if v.size:
                out["estimate"][idx] = k[idx] / n[idx]
                out["lo"][idx], out["hi"][idx] = wilson_interval(k[idx], n[idx], ci)
            continue
        v = v.astype(np.float64)
        v = v[~np.isnan(v)]
        n[idx], n_never[idx] = v.size, int(np.isinf(v).sum())
        if v.size:
            out["estimate"][idx] = np.median(v) if stat == "median" else np.mean(v)
            out["lo"][idx], out["hi"][idx] = bootstrap_interval(
                v, [seed, flat], stat=stat, confidence=ci
            )
    coords = {d: da[d].values for d in dims}
    res = xr.Dataset(
        {key: (dims, val) for key, val in out.items()} | {"n": (dims, n)}, coords=coords
    )
    if rate:
        res["k"] = (dims, k)
    elif da.name == "trials_to_criterion":
        res["n_never"] = (dims, n_never)
    res.attrs = {
        "metric": str(da.name),
        "label": metric_label(da),
        "rate": int(rate),
        "stat": "fraction" if rate else stat,
        "interval": f"{ci:.0%} " + ("Wilson" if rate else "bootstrap"),
        "pooled": json.dumps(pooled),
        "budget": da.attrs.get("budget", -1),
    }
    return res
