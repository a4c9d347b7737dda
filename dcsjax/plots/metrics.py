"""The numbers behind the figures of :mod:`dcsjax.plots`: one value per run of a metric
(:func:`metric_over_seeds`; the callable metrics :func:`final_mean`, :func:`censored` and
:func:`reached`) and its statistic with an interval per grid point (:func:`summarize`)."""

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

Metric = str | Callable[[xr.Dataset], xr.DataArray]


# ---- bootstrap (temporary) -------------------------------------------------------------------


def bootstrap_interval(
    values, seed, *, stat: str = "median", confidence: float = 0.95, n_boot: int = 2000
):
    """Percentile-bootstrap interval ``(lo, hi)`` of the median (or mean) of 1-D ``values``.

    NaNs are dropped. Finite values go to :func:`dcsjax.stats.bootstrap_ci`; with +inf
    (censored: a run that never reached the event) present, which that function refuses by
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
    trials (a callable metric: ``functools.partial(final_mean, var="error")``).

    [decision] Seeds advance through trials at their own pace, so trials not reached are NaN at
    different places; each seed's own last ``last`` finite trials are used (all of them if it
    reached fewer; NaN if none). Example::

        final_mean(ds, "reward", last=200).median("seed")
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


def censored(
    ds: xr.Dataset, var: str, *, at: float | None = None, long_name: str | None = None
) -> xr.DataArray:
    """Per run, the time-to-event variable ``var`` (e.g. the trial at which a run first met a
    goal, negative if it never did) as a right-censored metric: float, a negative value is
    **+inf** (not reached), and ``attrs["censored_at"]`` is ``at`` (default: the number of
    trials, the budget every run had). A callable metric: ``functools.partial(censored,
    var="trials_to_goal")``; the plots then draw not-reached medians at ``censored_at``.

    [decision] A run that never reached the event is +inf in the median and its bootstrap, i.e.
    right-censored at the budget: it would have needed more than any run that reached it within
    the same budget, so the median over *all* runs is exact as long as more than half reached
    it, and is reported as "not reached" otherwise. Example::

        censored(ds, "trials_to_goal").median("seed")   # inf = not reached
    """
    check_ds(ds)
    v = check_var(ds, var).astype(np.float64)
    out = v.where(v >= 0, np.inf).rename(var)
    if at is None and "trial" in ds.dims:
        at = int(ds.sizes["trial"])
    if at is not None:
        check_real("censored: at", at)
        out.attrs["censored_at"] = at
    if long_name is not None:
        out.attrs["long_name"] = long_name
    return out


def reached(ds: xr.Dataset, var: str, *, long_name: str | None = None) -> xr.DataArray:
    """Per run, whether the time-to-event variable ``var`` of :func:`censored` reached its event
    (``var >= 0``): a rate (boolean per seed), named ``"{var}_reached"``. Example::

        summarize(ds, functools.partial(reached, var="trials_to_goal"), ["lr"])
    """
    check_ds(ds)
    out = (check_var(ds, var) >= 0).rename(f"{var}_reached")
    out.attrs = {"long_name": long_name or f"fraction that reached {var}"}
    return out


def _metric_names(ds: xr.Dataset) -> list[str]:
    names: list[str] = []
    for name, v in ds.data_vars.items():
        if "seed" in v.dims and "trial" not in v.dims and name not in names:
            names.append(str(name))
    return names


def metric_over_seeds(
    ds: xr.Dataset, metric: Metric, *, censored_at: float | None = None
) -> xr.DataArray:
    """One value per run of ``metric``, dims ``(grid..., seed)`` (grid axes in ``grid_axes``
    order; a callable's result may lack some of them).

    Booleans stay boolean (rates). A continuous metric may be right-censored: runs that did not
    reach the event are ``+inf`` and ``attrs["censored_at"]`` says where (e.g. the budget; see
    :func:`censored`). ``censored_at`` sets that point here: values at or above it become
    ``+inf`` (not reached). Example::

        metric_over_seeds(ds, "final_loss").median("seed")
        metric_over_seeds(ds, "steps", censored_at=1000)   # 1000 = the budget, not reached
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
    if censored_at is not None:
        check_real("censored_at", censored_at)
        if da.dtype.kind == "b":
            raise ConfigError(
                f"censored_at: metric {str(da.name)!r} is a rate (boolean per seed), not censored"
            )
        v = da.astype(np.float64)
        da = v.where(~(v >= censored_at), np.inf)  # NaN (no value) stays NaN
        da.attrs = {**v.attrs, "censored_at": censored_at}
    return da.transpose(*[a for a in axes if a in da.dims], "seed")


def metric_label(da: xr.DataArray) -> str:
    """``attrs["long_name"]``, else ``"fraction NAME"`` for a rate, else the name."""
    if "long_name" in da.attrs:
        return str(da.attrs["long_name"])
    return f"fraction {da.name}" if da.dtype.kind == "b" else str(da.name)


def summarize(
    ds: xr.Dataset,
    metric: Metric,
    dims: Sequence[str] = (),
    *,
    where: Mapping[str, Any] | None = None,
    ci: float = 0.95,
    seed: int = 0,
    stat: str = "median",
    censored_at: float | None = None,
) -> xr.Dataset:
    """The metric's statistic and interval per grid point of ``dims``, other grid axes pooled.

    Returns a Dataset over ``dims`` (numeric axes sorted) with ``estimate``, ``lo``, ``hi`` and
    ``n`` (runs), plus ``k`` (successes) for rates and ``n_censored`` (runs at +inf, not
    reached) for continuous metrics. Rates: ``k/n`` and the Wilson interval; continuous metrics:
    the median (or ``stat="mean"``) with a percentile-bootstrap interval, seeded per cell from
    ``seed`` so results are reproducible. ``censored_at`` as in :func:`metric_over_seeds`;
    ``attrs["censored_at"]`` is the metric's (NaN if it is not censored). Example::

        s = summarize(ds, "solved", ["lr"])
        s.estimate.sel(lr=1e-3).item(), s.lo.item(), s.hi.item()
    """
    check_real("ci", ci, lo=0.0, hi=1.0, lo_open=True, hi_open=True)
    check_choice("stat", stat, ["median", "mean"])
    ds = select(ds, where)
    dims = list(dims)
    for d in dims:
        check_axis(ds, d)
    if len(set(dims)) != len(dims):
        raise ConfigError(f"dims {dims} repeat an axis")
    da = sort_axes(metric_over_seeds(ds, metric, censored_at=censored_at), dims)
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
    n_censored = np.zeros(shape, np.int64)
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
        n[idx], n_censored[idx] = v.size, int(np.isinf(v).sum())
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
    else:
        res["n_censored"] = (dims, n_censored)
    res.attrs = {
        "metric": str(da.name),
        "label": metric_label(da),
        "rate": int(rate),
        "stat": "fraction" if rate else stat,
        "interval": f"{ci:.0%} " + ("Wilson" if rate else "bootstrap"),
        "pooled": json.dumps(pooled),
        "censored_at": float(da.attrs.get("censored_at", np.nan)),
    }
    return res
