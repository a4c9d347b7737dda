"""Figures of runs themselves: :func:`learning_curves` (per-trial bands over runs),
:func:`distribution` (a metric's distribution over runs), :func:`profile` (a rate over its
threshold) and :func:`band` (a curve of runs measured at their own points, with its band)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import xarray as xr

from dcsjax.plots.metrics import Metric, metric_label, metric_over_seeds
from dcsjax.plots.selection import (
    RUN_DIMS,
    check_axis,
    check_ds,
    check_var,
    fmt,
    grid_axes,
    select,
    sort_axes,
)
from dcsjax.plots.style import auto_log, new_ax, pooled_note
from dcsjax.stats import moving_average, quantile_band
from dcsjax.validation import ConfigError, check_choice, check_int, check_real


def _groups(da: xr.DataArray, by: str | None, max_lines: int, what: str):
    """Split ``da`` (dims (*grid, seed, ...)) into ``(label, runs)`` groups: one per value of
    ``by`` (other axes pooled) or, with ``by=None``, one per grid point."""
    axes = [d for d in da.dims if d not in RUN_DIMS]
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
        label = ", ".join(f"{a}={fmt(da[a].values[i])}" for a, i in zip(keep, idx))
        runs = arr[idx].reshape(-1, *arr.shape[len(keep) + len(pooled) + 1 :])
        out.append((label or "all seeds", runs))
    return out, pooled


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
    runs that reached it. ``log=True`` puts the y axis on a log scale (e.g. a loss).
    Example::

        learning_curves(ds, "reward", by="lr", where={"variant": "a"})
    """
    check_ds(ds)
    window = check_int("learning_curves: window", window, lo=1)
    max_lines = check_int("learning_curves: max_lines", max_lines, lo=1)
    q = tuple(float(v) for v in q)
    if len(q) != 3 or not (q[0] <= q[1] <= q[2]):
        raise ConfigError(f"q = {q} must be three increasing quantiles (lower, line, upper)")
    check_real("q", q, lo=0.0, hi=1.0)
    ds = select(ds, where)
    if by is not None:
        check_axis(ds, by)
    da = check_var(ds, var)
    if "trial" not in da.dims or "seed" not in da.dims:
        raise ConfigError(f"learning_curves: {var!r} has dims {da.dims}; need (..., seed, trial)")
    axes = grid_axes(ds)
    da = sort_axes(da.transpose(*[a for a in axes if a in da.dims], "seed", "trial"), axes)
    groups, pooled = _groups(da, by, max_lines, "learning_curves")
    trials = da["trial"].values if "trial" in da.coords else np.arange(da.sizes["trial"]) + 1
    ax = new_ax(ax)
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
        f"{var}: q{100 * q[1]:g} line, {pct} % band over runs{pooled_note(pooled)}", fontsize=9
    )
    ax.legend(fontsize=7)
    return ax


# ---- 4. distribution -------------------------------------------------------------------------


def distribution(
    ds: xr.Dataset,
    metric: Metric,
    *,
    by: str | None = None,
    where: Mapping[str, Any] | None = None,
    ax=None,
    kind: str = "ecdf",
    log: bool | None = None,
    max_lines: int = 8,
    seed: int = 0,
    censored_at: float | None = None,
    reached: str = "reached",
):
    """The distribution of a continuous metric over runs, one per grid point (``by=None``) or per
    value of ``by`` (others pooled): ``kind="ecdf"`` (``ax.lines[i]``, a step line), ``"strip"``
    (jittered points, median ticks) or ``"violin"``.

    Runs of a censored metric that were not reached (+inf: :func:`~dcsjax.plots.censored`, or
    ``censored_at=``, values at or above which are not reached) are part of ``n``: the ECDF
    stops at ``reached/n`` below 1 and runs on to ``censored_at`` (a dashed line), and the legend
    says "k of n never reached" (``reached`` names the word); strip and violin plots draw them
    as a ▲ at the ``censored_at`` line with their count, and a median tick (over all runs,
    not-reached ones included) only where the median is reached. Rates (boolean metrics) have no
    distribution: use :func:`sensitivity`/:func:`heatmap`. Example::

        distribution(ds, functools.partial(censored, var="trials_to_goal"), by="lr")
    """
    check_ds(ds)
    check_choice("kind", kind, ["ecdf", "strip", "violin"])
    max_lines = check_int("distribution: max_lines", max_lines, lo=1)
    ds = select(ds, where)
    if by is not None:
        check_axis(ds, by)
    da = metric_over_seeds(ds, metric, censored_at=censored_at)
    if da.dtype.kind == "b":
        raise ConfigError(
            f"distribution: metric {str(da.name)!r} is a rate (boolean per seed); "
            "plot it with sensitivity() or heatmap()"
        )
    da = sort_axes(da, grid_axes(ds))
    groups, pooled = _groups(da, by, max_lines, "distribution")
    cap = float(da.attrs.get("censored_at", np.nan))
    capped = bool(np.isfinite(cap))
    data = []
    for label, runs in groups:
        v = np.asarray(runs, np.float64).ravel()
        v = v[~np.isnan(v)]
        med = float(np.median(v)) if v.size else np.nan  # +inf: median not reached
        data.append((label, np.sort(v[np.isfinite(v)]), v.size, med))
    allfin = np.concatenate([d[1] for d in data]) if data else np.array([])
    right = cap if capped else (allfin.max() if allfin.size else 1.0)
    # [decision] metric values go on a log scale by themselves only beyond two decades
    vals = allfin if allfin.size else np.array([1.0])
    use_log = auto_log(vals, log, f"metric {da.name!r}", decades=2.0)
    name = metric_label(da)
    ax = new_ax(ax)
    if kind == "ecdf":
        for label, fin, n, _ in data:
            k = fin.size
            never = f"{n - k} of {n} never {reached}" if n > k else f"n={n}"
            if k:
                xs = np.r_[fin[0], fin, max(right, fin[-1])]
                ys = np.r_[0.0, np.arange(1, k + 1) / n, k / n]
            else:
                xs, ys = np.array([0.0, right]), np.zeros(2)
            ax.step(xs, ys, where="post", label=f"{label} ({never})", gid="ecdf")
        ax.set_ylim(0, 1.02)
        ax.set_xlabel(name)
        ax.set_ylabel("fraction of runs ≤ x" + (f" ({reached} by x)" if capped else ""))
        if use_log:
            ax.set_xscale("log")
        if capped:
            ax.axvline(cap, color="0.5", ls="--", lw=1)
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
            if np.isfinite(med):  # the median over all runs, not-reached ones included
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
        if capped:
            ax.axhline(cap, color="0.5", ls="--", lw=1)
    ax.set_title(f"{name}: distribution over runs{pooled_note(pooled)}", fontsize=9)
    return ax


def profile(prof: Mapping, *, label: str | None = None, xlabel: str = "threshold", ax=None):
    """Draw a :func:`dcsjax.stats.threshold_profile`: the fraction of runs that pass against
    the threshold, with its pointwise Wilson band; returns the Axes."""
    for key in ("threshold", "fraction", "low", "high"):
        if key not in prof:
            raise ConfigError(f"profile: missing {key!r} (give dcsjax.stats.threshold_profile's)")
    ax = new_ax(ax)
    (line,) = ax.plot(prof["threshold"], prof["fraction"], lw=2, label=label)
    ax.fill_between(prof["threshold"], prof["low"], prof["high"], color=line.get_color(), alpha=0.2)
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("fraction of runs that pass (95 % Wilson band)")
    if label:
        ax.legend(fontsize=8)
    return ax


def band(
    curve: Mapping,
    *,
    label: str | None = None,
    xlabel: str = "x",
    ylabel: str = "y",
    ax=None,
    log_x: bool = False,
):
    """Draw a curve with its band: a :func:`dcsjax.stats.band_over` (the middle quantile over
    runs, the band between the outer ones) or a :func:`dcsjax.stats.fraction_over` (a fraction
    of runs and its Wilson band); the line is ``ax.lines[i]`` (``gid="band"``). Grid points no
    run measured are left out. Returns the Axes."""
    for key in ("grid", "low", "mid", "high"):
        if key not in curve:
            raise ConfigError(
                f"band: missing {key!r} (give dcsjax.stats.band_over's or fraction_over's)"
            )
    x, lo, mid, hi = (np.asarray(curve[k], np.float64) for k in ("grid", "low", "mid", "high"))
    ax = new_ax(ax)
    (line,) = ax.plot(x, mid, lw=1.8, label=label, gid="band")
    ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.2, lw=0)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if log_x:
        ax.set_xscale("log")
    if label:
        ax.legend(fontsize=8)
    return ax
