"""Plots of results over seeds and grids of hyper-parameters (matplotlib; never shows).

Every function takes an :class:`xarray.Dataset` of per-run results (e.g. the experiment's,
``experiments.avoidance.load``) — a single run
(dims ``seed``, ``trial``, ``eval``) or a sweep (the same variables with one leading dim per grid
axis, listed in order in ``ds.attrs["grid_axes"]``) — and an optional ``ax``; it draws into that
Axes (or a new figure) and returns it, so notebooks can compose panels::

    import matplotlib.pyplot as plt
    from dcsjax import plots
    from experiments.avoidance import load

    ds = load("runs/sweep")
    fig, axs = plt.subplots(1, 3, figsize=(15, 4), layout="constrained")
    plots.sensitivity(ds, "beta_mu", "learned", by="beta_sigma", ax=axs[0])
    plots.heatmap(ds, "beta_mu", "beta_sigma", "trials_to_criterion", ax=axs[1])
    plots.distribution(ds, "trials_to_criterion", by="beta_mu", ax=axs[2])
    fig.savefig("sweep.png")

The numbers behind a figure are available without drawing: :func:`metric_over_seeds` (one value
per run, dims ``(grid..., seed)``) and :func:`summarize` (the statistic and its interval per grid
point).

Metrics (the ``metric`` argument) are a name or a callable ``f(ds) -> DataArray`` with a ``seed``
dim (and any of the grid dims):

* ``"learned"``, ``"diverged"`` and other boolean per-seed variables are *rates*: the fraction of
  seeds with a 95 % Wilson score interval (:func:`dcsjax.stats.wilson_interval`);
* ``"met_criterion"``: whether a seed ever met the criterion (``trials_to_criterion >= 0``);
* ``"trials_to_criterion"``: continuous, censored — see below;
* any other per-seed variable (``final_units``, ``max_trapped_run``, …) by name; a per-evaluation
  variable (``eval_speed``, …) by name gives its value at the final evaluation.

Continuous metrics are summarized by their median over seeds with a percentile-bootstrap interval
(``stat="mean"`` for the mean).

Decisions:

* [decision] ``trials_to_criterion`` of a seed that never met the criterion (stored as −1) is
  **+inf** in the median and its bootstrap, i.e. treated as right-censored at the trial budget:
  such a seed would have needed more trials than any seed that met it within the same budget, so
  the median over *all* seeds is exact as long as more than half met it, and is reported as "not
  reached" (plotted as a ▲ at the budget, an open-ended interval) otherwise. Plots of this metric
  also say how many seeds never met it; ``"met_criterion"`` plots that fraction as a rate.
* [decision] Grid axes that a plot does not show are **pooled**: every (grid point, seed) counts
  as one run, i.e. the average over those axes with equal weight per grid point. Fix them instead
  with ``where={"beta_sigma": 0.1}`` (a value, or a list of values to keep a subset).
* [decision] Rates are plotted at the observed fraction ``k/n``, with the (asymmetric) Wilson
  interval as the error bar.
* [decision] A positive numeric grid axis is drawn on a log scale when its values span at least
  one decade (``max/min >= 10``), the value axis of :func:`distribution` beyond two decades;
  ``log=True/False`` overrides. Heat-map cells are equally sized and
  ordered by value whatever the spacing, with ticks labeled by the actual values.
"""

from __future__ import annotations

import difflib
import json
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import xarray as xr

from dcsjax.stats import moving_average, quantile_band, wilson_interval
from dcsjax.validation import ConfigError, check_choice, check_int, check_real

__all__ = [
    "distribution",
    "final_mean",
    "grid_axes",
    "heatmap",
    "learning_curves",
    "metric_over_seeds",
    "sensitivity",
    "summarize",
]

_RUN_DIMS = ("seed", "trial", "eval")
BUILTIN_METRICS = ("learned", "met_criterion", "trials_to_criterion")
_LABELS = {
    "learned": "fraction learned (final evaluation)",
    "met_criterion": "fraction that ever met the criterion",
    "trials_to_criterion": "trials to criterion",
    "diverged": "fraction diverged",
}

Metric = str | Callable[[xr.Dataset], xr.DataArray]


# ---- bootstrap (temporary) -------------------------------------------------------------------


def _ci(values, seed, *, stat: str = "median", confidence: float = 0.95, n_boot: int = 2000):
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


# ---- validation and selection ----------------------------------------------------------------


def _hint(name: str, choices: Sequence[str]) -> str:
    close = difflib.get_close_matches(str(name), list(choices), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _check_ds(ds) -> None:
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
        seen += [d for d in v.dims if d not in _RUN_DIMS and d not in seen]
    return seen


def _check_axis(ds: xr.Dataset, axis: str) -> str:
    axes = grid_axes(ds)
    if axis not in axes:
        if not axes:
            raise ConfigError(f"unknown grid axis {axis!r}; this dataset has no grid axes")
        raise ConfigError(
            f"unknown grid axis {axis!r}; grid axes are {', '.join(axes)}{_hint(axis, axes)}"
        )
    return axis


def _check_var(ds: xr.Dataset, var: str, *, kind: str = "variable") -> xr.DataArray:
    if var not in ds.data_vars:
        names = sorted(map(str, ds.data_vars))
        raise ConfigError(
            f"unknown {kind} {var!r}; variables are {', '.join(names)}{_hint(var, names)}"
        )
    return ds[var]


def _numeric(values: np.ndarray) -> bool:
    return np.asarray(values).dtype.kind in "iuf"


def _fmt(v: Any) -> str:
    if isinstance(v, bytes | np.bytes_):
        return v.decode()
    if isinstance(v, str | np.str_) or not _numeric(np.asarray(v)):
        return str(v)
    if np.asarray(v).dtype.kind in "iu" or float(v).is_integer() and abs(float(v)) < 1e4:
        return str(int(v))
    return f"{float(v):.3g}"


def _index_of(coord: np.ndarray, axis: str, value: Any) -> int:
    if _numeric(coord):
        try:
            hit = np.flatnonzero(np.isclose(coord.astype(float), float(value), rtol=1e-6, atol=0))
        except (TypeError, ValueError):
            hit = np.array([], int)
    else:
        hit = np.flatnonzero(coord.astype(str) == str(value))
    if hit.size == 0:
        shown = [_fmt(c) for c in coord]
        raise ConfigError(
            f"where: {axis} = {value!r} is not on the grid; values are {', '.join(shown)}"
            + ("" if _numeric(coord) else _hint(value, shown))
        )
    return int(hit[0])


def _select(ds: xr.Dataset, where: Mapping[str, Any] | None) -> xr.Dataset:
    """Fix (a scalar) or subset (a list) grid axes; values match to a relative 1e-6."""
    if not where:
        return ds
    if not isinstance(where, Mapping):
        raise ConfigError(f"where must be a dict {{grid axis: value}}, got {where!r}")
    for axis, value in where.items():
        _check_axis(ds, axis)
        coord = ds[axis].values
        if isinstance(value, list | tuple | np.ndarray):
            ds = ds.isel({axis: [_index_of(coord, axis, v) for v in value]})
        else:
            ds = ds.isel({axis: _index_of(coord, axis, value)})
    return ds


def _sorted(obj, axes: Sequence[str]):
    """Order numeric grid axes by value (categorical axes keep their order)."""
    for a in axes:
        if a in obj.coords and obj[a].ndim == 1 and _numeric(obj[a].values):
            obj = obj.sortby(a)
    return obj


# ---- metrics ---------------------------------------------------------------------------------


def final_mean(ds: xr.Dataset, var: str, last: int = 500) -> xr.DataArray:
    """Per run, the mean of the per-trial variable ``var`` over its last ``last`` *reached*
    trials (a callable metric: ``functools.partial(final_mean, var="collided")``).

    [decision] Seeds advance through trials at their own pace, so trials not reached are NaN at
    different places; each seed's own last ``last`` finite trials are used (all of them if it
    reached fewer; NaN if none). Example::

        final_mean(ds, "speed", last=200).median("seed")
    """
    _check_ds(ds)
    last = check_int("final_mean: last", last, lo=1)
    x = _check_var(ds, var)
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
    _check_ds(ds)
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
        ttc = _check_var(ds, "trials_to_criterion", kind="metric")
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
                f"unknown metric {metric!r}; metrics are {', '.join(names)}{_hint(metric, names)}"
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


def _label(da: xr.DataArray) -> str:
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
    ds = _select(ds, where)
    dims = list(dims)
    for d in dims:
        _check_axis(ds, d)
    if len(set(dims)) != len(dims):
        raise ConfigError(f"dims {dims} repeat an axis")
    da = _sorted(metric_over_seeds(ds, metric), dims)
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
            out["lo"][idx], out["hi"][idx] = _ci(v, [seed, flat], stat=stat, confidence=ci)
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
        "label": _label(da),
        "rate": int(rate),
        "stat": "fraction" if rate else stat,
        "interval": f"{ci:.0%} " + ("Wilson" if rate else "bootstrap"),
        "pooled": json.dumps(pooled),
        "budget": da.attrs.get("budget", -1),
    }
    return res


# ---- drawing helpers -------------------------------------------------------------------------


def _new_ax(ax, figsize=(6.4, 4.2)):
    if ax is None:
        _, ax = plt.subplots(figsize=figsize, layout="constrained")
    return ax


def _auto_log(values: np.ndarray, log: bool | None, what: str, decades: float = 1.0) -> bool:
    values = np.asarray(values)
    if not _numeric(values):
        if log:
            raise ConfigError(f"log=True: {what} is categorical")
        return False
    v = values[np.isfinite(values.astype(float))].astype(float)
    positive = v.size > 0 and bool(np.all(v > 0))
    if log is None:
        return positive and v.max() / v.min() >= 10.0**decades * (1 - 1e-9)
    if log and not positive:
        raise ConfigError(f"log=True: {what} has values <= 0")
    return bool(log)


def _positions(values: np.ndarray) -> tuple[np.ndarray, bool]:
    if _numeric(values):
        return values.astype(float), False
    return np.arange(len(values), dtype=float), True


def _groups(da: xr.DataArray, by: str | None, max_lines: int, what: str):
    """Split ``da`` (dims (*grid, seed, ...)) into ``(label, runs)`` groups: one per value of
    ``by`` (other axes pooled) or, with ``by=None``, one per grid point."""
    axes = [d for d in da.dims if d not in _RUN_DIMS]
    keep = [by] if by is not None else axes
    pooled = [a for a in axes if a not in keep]
    rest = [d for d in da.dims if d not in axes and d != "seed"]
    arr = da.transpose(*keep, *pooled, "seed", *rest).values
    shape = arr.shape[: len(keep)]
    count = int(np.prod(shape))
    if count > max_lines:
        hint = f"; pick some with where={{{keep[0]!r}: [...]}}" if keep else ""
        raise ConfigError(
            f"{what}: {count} groups ({' x '.join(keep)}) exceed max_lines={max_lines}"
            f"{hint}, pool axes with by=..., or raise max_lines"
        )
    out = []
    for idx in np.ndindex(*shape):
        label = ", ".join(f"{a}={_fmt(da[a].values[i])}" for a, i in zip(keep, idx))
        runs = arr[idx].reshape(-1, *arr.shape[len(keep) + len(pooled) + 1 :])
        out.append((label or "all seeds", runs))
    return out, pooled


def _diverged(ds: xr.Dataset) -> xr.DataArray:
    """``diverged`` as a rate, whatever dtype it was stored with."""
    return (ds["diverged"] != 0).rename("diverged")


def _pooled_note(pooled: Sequence[str]) -> str:
    return f" (pooled over {', '.join(pooled)})" if pooled else ""


# ---- 1. sensitivity --------------------------------------------------------------------------


def sensitivity(
    ds: xr.Dataset,
    axis: str,
    metric: Metric = "learned",
    *,
    by: str | None = None,
    where: Mapping[str, Any] | None = None,
    ax=None,
    log: bool | None = None,
    ci: float = 0.95,
    seed: int = 0,
    stat: str = "median",
    diverged: bool = True,
    max_lines: int = 8,
):
    """The metric (with its interval) against one grid axis.

    ``by=None`` pools the other grid axes; ``by="beta_sigma"`` draws one line per value of it
    (legend), pooling the rest; ``where`` fixes axes first. ``ax.lines[i]`` (``gid="estimate"``)
    is the i-th line: ``k/n`` for rates, the median for continuous metrics; the intervals are
    ``LineCollection``\\ s with ``gid="ci"``. Categorical axes (``sonar``) are evenly spaced with
    their names as ticks; numeric axes use a log scale when they span more than a decade.

    The fraction diverged (when the dataset has ``diverged`` and ``diverged=True``) is drawn on a
    twin y axis (dotted, ×; ``gid="diverged"``) — [decision] only when some seed diverged;
    otherwise the panel says "no seed diverged". For ``trials_to_criterion`` a median that is not
    reached (more than half never met) is a ▲ at the trial budget (dashed line), annotated with
    the number that met it. Returns the main Axes. Example::

        ax = sensitivity(ds, "beta_mu", "trials_to_criterion", by="sonar")
    """
    _check_ds(ds)
    ds = _select(ds, where)
    _check_axis(ds, axis)
    if by is not None:
        _check_axis(ds, by)
        if by == axis:
            raise ConfigError(f"by={by!r} is the plotted axis; choose another grid axis")
    dims = [axis] + ([by] if by else [])
    s = summarize(ds, metric, dims, ci=ci, seed=seed, stat=stat)
    nby = s.sizes[by] if by else 1
    if nby > max_lines:
        raise ConfigError(f"sensitivity: {nby} values of {by!r} exceed max_lines={max_lines}")
    ax = _new_ax(ax)
    xv = s[axis].values
    x, categorical = _positions(xv)
    use_log = _auto_log(xv, log, f"grid axis {axis!r}")
    rate = bool(s.attrs["rate"])
    budget = s.attrs["budget"]
    finite_hi = s.hi.values[np.isfinite(s.hi.values)]
    top = budget if budget > 0 else (finite_hi.max() * 1.1 if finite_hi.size else 1.0)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    series = []
    for j in range(nby):
        sub = s.isel({by: j}) if by else s
        c = colors[j % len(colors)]
        y, lo, hi = sub.estimate.values, sub.lo.values, sub.hi.values
        fin = np.isfinite(y)
        label = f"{by}={_fmt(s[by].values[j])}" if by else None
        ax.plot(x, np.where(fin, y, np.nan), "o-", color=c, label=label, gid="estimate")
        ok = ~np.isnan(lo)  # open-ended (censored) bounds are drawn up to the budget
        lo_c, hi_c = np.minimum(lo[ok], top), np.minimum(hi[ok], top)
        ax.vlines(x[ok], lo_c, hi_c, color=c, lw=5, alpha=0.3, gid="ci")
        nr = np.isinf(y)
        if nr.any():
            ax.scatter(
                x[nr],
                np.full(nr.sum(), top),
                marker="^",
                s=60,
                color=c,
                zorder=3,
                gid="not_reached",
            )
            if "n_never" in sub:
                met = (sub.n - sub.n_never).values[nr]
                for xi, kk, nn in zip(x[nr], met, sub.n.values[nr]):
                    ax.annotate(
                        f"{kk}/{nn} met",
                        (xi, top),
                        xytext=(0, 6 + 9 * j),  # stacked per line
                        textcoords="offset points",
                        ha="center",
                        fontsize=7,
                        color=c,
                    )
        series.append((c, label))
    if s.attrs["metric"] == "trials_to_criterion" and budget > 0:
        ax.axhline(budget, color="0.5", ls="--", lw=1, label=f"budget ({budget} trials)")
    if use_log:
        from matplotlib.ticker import NullFormatter

        ax.set_xscale("log")
        ax.set_xticks(x, [_fmt(v) for v in xv])  # label the grid values themselves
        ax.xaxis.set_minor_formatter(NullFormatter())
    if categorical:
        ax.set_xticks(x, [_fmt(v) for v in xv])
        ax.set_xlim(-0.5, len(x) - 0.5)
    if rate:
        ax.set_ylim(-0.03, 1.03)
    elif s.attrs["metric"] == "trials_to_criterion" and budget > 0:
        ax.set_ylim(top=budget * 1.1)  # room for the "not reached" markers
    ax.set_xlabel(axis)
    ax.set_ylabel(f"{s.attrs['label']}\n({s.attrs['stat']}, {s.attrs['interval']})")
    n = np.unique(s.n.values)
    nnote = f"n = {n[0]} runs per point" if n.size == 1 else f"n = {n.min()}-{n.max()} runs"
    ax.set_title(
        f"{s.attrs['label']} vs {axis}{_pooled_note(json.loads(s.attrs['pooled']))}\n{nnote}",
        fontsize=9,
    )
    if diverged and "diverged" in ds.data_vars and s.attrs["metric"] != "diverged":
        d = summarize(ds, _diverged, dims, ci=ci)
        if d.k.values.sum() > 0:
            tw = ax.twinx()
            for j, (c, _) in enumerate(series):
                sub = d.isel({by: j}) if by else d
                tw.plot(x, sub.estimate.values, ":x", color=c, gid="diverged")
            tw.set_ylim(0, max(0.1, 1.2 * float(np.nanmax(d.estimate.values))))
            tw.set_ylabel("fraction diverged (dotted, ×)")
        else:
            ax.text(
                0.99,
                0.01,
                "no seed diverged",
                transform=ax.transAxes,
                ha="right",
                va="bottom",
                fontsize=7,
                color="0.4",
            )
    if by or ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)
    return ax


# ---- 2. heatmap ------------------------------------------------------------------------------


def heatmap(
    ds: xr.Dataset,
    x: str,
    y: str,
    metric: Metric = "learned",
    *,
    where: Mapping[str, Any] | None = None,
    ax=None,
    annotate: bool = True,
    ci: float = 0.95,
    seed: int = 0,
    stat: str = "median",
    cmap: str | None = None,
    fontsize: float = 7,
):
    """The metric over a 2-D grid: ``x`` along columns, ``y`` along rows (increasing upwards),
    one equally sized cell per grid point, ticks labeled with the actual values, a colorbar.

    With ``annotate`` each cell shows its value, ``n`` (runs) and, if any, the number diverged;
    other grid axes are pooled (or fixed with ``where``). A ``trials_to_criterion`` median that
    is not reached is a grey cell reading "not reached" with the count that met it. The image
    (``ax.images[0].get_array()``) is the estimate, shape ``(len(y), len(x))``. Example::

        heatmap(ds, "beta_mu", "beta_sigma", "learned", where={"sonar": "realistic"})
    """
    _check_ds(ds)
    ds = _select(ds, where)
    _check_axis(ds, x)
    _check_axis(ds, y)
    if x == y:
        raise ConfigError(f"heatmap: x and y are both {x!r}")
    s = summarize(ds, metric, [y, x], ci=ci, seed=seed, stat=stat)
    z = s.estimate.values
    rate = bool(s.attrs["rate"])
    ax = _new_ax(ax)
    cm = plt.get_cmap(cmap or ("viridis" if rate else "viridis_r")).with_extremes(bad="0.85")
    kw = {"vmin": 0.0, "vmax": 1.0} if rate else {}
    im = ax.imshow(
        np.ma.masked_invalid(z),
        origin="lower",
        aspect="auto",
        cmap=cm,
        interpolation="nearest",
        **kw,
    )
    ax.set_xticks(np.arange(s.sizes[x]), [_fmt(v) for v in s[x].values])
    ax.set_yticks(np.arange(s.sizes[y]), [_fmt(v) for v in s[y].values])
    ax.set_xlabel(x)
    ax.set_ylabel(y)
    cb = ax.figure.colorbar(im, ax=ax)
    cb.set_label(s.attrs["label"] + ("" if rate else f" ({s.attrs['stat']})"))
    ndiv = None
    if "diverged" in ds.data_vars and s.attrs["metric"] != "diverged":
        ndiv = summarize(ds, _diverged, [y, x]).k.values
    if annotate:
        for (i, j), v in np.ndenumerate(z):
            lines = []
            if np.isinf(v) and "n_never" in s:
                met = int(s.n.values[i, j] - s.n_never.values[i, j])
                lines += ["not reached", f"{met}/{int(s.n.values[i, j])} met"]
            else:
                lines.append("-" if np.isnan(v) else (f"{v:.2f}" if rate else f"{v:.3g}"))
                lines.append(f"n={int(s.n.values[i, j])}")
            if ndiv is not None and ndiv[i, j] > 0:
                lines.append(f"{int(ndiv[i, j])} div.")
            if np.isfinite(v):
                r, g, b, _ = cm(im.norm(v))
                color = "black" if 0.299 * r + 0.587 * g + 0.114 * b > 0.5 else "white"
            else:
                color = "black"
            ax.text(
                j, i, "\n".join(lines), ha="center", va="center", fontsize=fontsize, color=color
            )
    pooled = json.loads(s.attrs["pooled"])
    ax.set_title(f"{s.attrs['label']}{_pooled_note(pooled)}", fontsize=9)
    return ax


# ---- 3. learning curves ----------------------------------------------------------------------


def learning_curves(
    ds: xr.Dataset,
    var: str,
    window: int = 100,
    *,
    by: str | None = None,
    where: Mapping[str, Any] | None = None,
    q: Sequence[float] = (0.25, 0.5, 0.75),
    ax=None,
    max_lines: int = 8,
    log: bool = False,
):
    """Per-trial ``var``: the ``window``-trial moving average of every run, then the middle
    quantile (a line, ``ax.lines[i]``) and the band between the outer ones over runs.

    One band per grid point left after ``where`` (``by=None``), or one per value of ``by`` with the
    other axes pooled; legend labels give the values and ``n``. [decision] More groups than
    ``max_lines`` is an error (name some with ``where``), not a silent truncation. [decision] The
    moving average is NaN at trials a run did not reach, so each trial's quantiles are over the
    runs that reached it. ``log=True`` puts the y axis on a log scale (e.g. ``td_error``).
    Example::

        learning_curves(ds, "collided", by="beta_mu", where={"sonar": "ideal"})
    """
    _check_ds(ds)
    window = check_int("learning_curves: window", window, lo=1)
    max_lines = check_int("learning_curves: max_lines", max_lines, lo=1)
    q = tuple(float(v) for v in q)
    if len(q) != 3 or not (q[0] <= q[1] <= q[2]):
        raise ConfigError(f"q = {q} must be three increasing quantiles (lower, line, upper)")
    check_real("q", q, lo=0.0, hi=1.0)
    ds = _select(ds, where)
    if by is not None:
        _check_axis(ds, by)
    da = _check_var(ds, var)
    if "trial" not in da.dims or "seed" not in da.dims:
        raise ConfigError(f"learning_curves: {var!r} has dims {da.dims}; need (..., seed, trial)")
    axes = grid_axes(ds)
    da = _sorted(da.transpose(*[a for a in axes if a in da.dims], "seed", "trial"), axes)
    groups, pooled = _groups(da, by, max_lines, "learning_curves")
    trials = da["trial"].values if "trial" in da.coords else np.arange(da.sizes["trial"]) + 1
    ax = _new_ax(ax)
    for label, runs in groups:
        runs = np.asarray(runs, np.float64)
        ma = np.where(np.isfinite(runs), moving_average(runs, window, axis=-1), np.nan)
        lo, mid, hi = quantile_band(ma, q, axis=0)
        (line,) = ax.plot(trials, mid, lw=1.8, label=f"{label} (n={runs.shape[0]})", gid="quantile")
        ax.fill_between(trials, lo, hi, color=line.get_color(), alpha=0.2, lw=0)
    ax.set_xlabel("trial")
    ax.set_ylabel(f"{var}, {window}-trial moving average")
    if log:
        ax.set_yscale("log")
    pct = "–".join(f"{100 * v:g}" for v in (q[0], q[2]))
    ax.set_title(
        f"{var}: q{100 * q[1]:g} line, {pct} % band over runs{_pooled_note(pooled)}", fontsize=9
    )
    ax.legend(fontsize=7)
    return ax


# ---- 4. distribution -------------------------------------------------------------------------


def distribution(
    ds: xr.Dataset,
    metric: Metric = "trials_to_criterion",
    *,
    by: str | None = None,
    where: Mapping[str, Any] | None = None,
    ax=None,
    kind: str = "ecdf",
    log: bool | None = None,
    max_lines: int = 8,
    seed: int = 0,
):
    """The distribution of a continuous metric over runs, one per grid point (``by=None``) or per
    value of ``by`` (others pooled): ``kind="ecdf"`` (``ax.lines[i]``, a step line), ``"strip"``
    (jittered points, median ticks) or ``"violin"``.

    Never-met seeds (``trials_to_criterion`` = +inf) are part of ``n``: the ECDF stops at
    ``met/n`` below 1 and runs on to the trial budget, and the legend says "k of n never met";
    strip and violin plots draw them as a ▲ at the budget line with their count, and a median
    tick (over all runs, never-met ones included) only where the median is reached. Rates (boolean
    metrics) have no distribution: use :func:`sensitivity`/:func:`heatmap`. Example::

        distribution(ds, "trials_to_criterion", by="beta_mu", kind="ecdf")
    """
    _check_ds(ds)
    check_choice("kind", kind, ["ecdf", "strip", "violin"])
    max_lines = check_int("distribution: max_lines", max_lines, lo=1)
    ds = _select(ds, where)
    if by is not None:
        _check_axis(ds, by)
    da = metric_over_seeds(ds, metric)
    if da.dtype.kind == "b":
        raise ConfigError(
            f"distribution: metric {str(da.name)!r} is a rate (boolean per seed); "
            "plot it with sensitivity() or heatmap()"
        )
    da = _sorted(da, grid_axes(ds))
    groups, pooled = _groups(da, by, max_lines, "distribution")
    budget = int(da.attrs.get("budget", -1))
    data = []
    for label, runs in groups:
        v = np.asarray(runs, np.float64).ravel()
        v = v[~np.isnan(v)]
        med = float(np.median(v)) if v.size else np.nan  # +inf: median not reached
        data.append((label, np.sort(v[np.isfinite(v)]), v.size, med))
    allfin = np.concatenate([d[1] for d in data]) if data else np.array([])
    right = budget if budget > 0 else (allfin.max() if allfin.size else 1.0)
    # [decision] metric values go on a log scale by themselves only beyond two decades
    vals = allfin if allfin.size else np.array([1.0])
    use_log = _auto_log(vals, log, f"metric {da.name!r}", decades=2.0)
    name = _label(da)
    ax = _new_ax(ax)
    if kind == "ecdf":
        for label, fin, n, _ in data:
            k = fin.size
            never = f"{n - k} of {n} never met" if n > k else f"n={n}"
            if k:
                xs = np.r_[fin[0], fin, max(right, fin[-1])]
                ys = np.r_[0.0, np.arange(1, k + 1) / n, k / n]
            else:
                xs, ys = np.array([0.0, right]), np.zeros(2)
            ax.step(xs, ys, where="post", label=f"{label} ({never})", gid="ecdf")
        ax.set_ylim(0, 1.02)
        ax.set_xlabel(name)
        ax.set_ylabel("fraction of runs ≤ x" + (" (met the criterion by x)" if budget > 0 else ""))
        if use_log:
            ax.set_xscale("log")
        if budget > 0:
            ax.axvline(budget, color="0.5", ls="--", lw=1)
        ax.legend(fontsize=7)
    else:
        rng = np.random.default_rng(seed)
        pos = np.arange(len(data), dtype=float)
        colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
        for i, (_, fin, n, med) in enumerate(data):
            c = colors[i % len(colors)]
            if kind == "violin" and np.unique(fin).size >= 2:
                parts = ax.violinplot([fin], positions=[i], widths=0.7)
                for body in parts["bodies"]:
                    body.set_facecolor(c)
            else:
                jit = rng.uniform(-0.18, 0.18, fin.size)
                ax.scatter(i + jit, fin, s=10, color=c, alpha=0.7, gid="runs")
            if np.isfinite(med):  # the median over all runs, never-met ones included
                ax.hlines(med, i - 0.3, i + 0.3, color="k", lw=2, gid="median")
            if n > fin.size:
                top = right
                ax.scatter(
                    [i], [top], marker="^", s=50, facecolors="none", edgecolors=c, gid="never"
                )
                ax.annotate(
                    f"{n - fin.size} of {n} never",
                    (i, top),
                    xytext=(0, 7),
                    textcoords="offset points",
                    ha="center",
                    fontsize=7,
                )
        ax.set_xticks(
            pos,
            [d[0] for d in data],
            rotation=30 if len(data) > 3 else 0,
            ha="right" if len(data) > 3 else "center",
        )
        ax.set_ylabel(name)
        if use_log:
            ax.set_yscale("log")
        if budget > 0:
            ax.axhline(budget, color="0.5", ls="--", lw=1)
    ax.set_title(f"{name}: distribution over runs{_pooled_note(pooled)}", fontsize=9)
    return ax
