"""Figures of a metric across the grid of a sweep: :func:`sensitivity` (against one grid axis,
with intervals) and :func:`heatmap` (over two)."""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import xarray as xr

from dcsjax.plots.metrics import Metric, summarize
from dcsjax.plots.selection import check_axis, check_ds, check_var, fmt, is_numeric, select
from dcsjax.plots.style import auto_log, new_ax, pooled_note
from dcsjax.validation import ConfigError


def _positions(values: np.ndarray) -> tuple[np.ndarray, bool]:
    if is_numeric(values):
        return values.astype(float), False
    return np.arange(len(values), dtype=float), True


def _as_rate(name: str):
    """The per-seed variable ``name`` as a rate (a callable metric), whatever dtype it was
    stored with (nonzero = true)."""

    def rate(ds: xr.Dataset) -> xr.DataArray:
        return (check_var(ds, name, kind="failure variable") != 0).rename(name)

    return rate


# ---- 1. sensitivity --------------------------------------------------------------------------


def sensitivity(
    ds: xr.Dataset,
    axis: str,
    metric: Metric,
    *,
    by: str | None = None,
    where: Mapping[str, Any] | None = None,
    ax=None,
    log: bool | None = None,
    ci: float = 0.95,
    seed: int = 0,
    stat: str = "median",
    censored_at: float | None = None,
    censored_label: str | None = None,
    reached: str = "reached",
    failure: str | None = None,
    failure_label: str | None = None,
    max_lines: int = 8,
):
    """The metric (with its interval) against one grid axis.

    ``by=None`` pools the other grid axes; ``by="width"`` draws one line per value of it
    (legend), pooling the rest; ``where`` fixes axes first. ``ax.lines[i]`` (``gid="estimate"``)
    is the i-th line: ``k/n`` for rates, the median for continuous metrics; the intervals are
    ``LineCollection``\\ s with ``gid="ci"``. Categorical axes (``variant``) are evenly spaced
    with their names as ticks; numeric axes use a log scale when they span more than a decade.

    A censored metric (runs not reached are +inf: :func:`~dcsjax.plots.censored`, or
    ``censored_at=``, values at or above which are not reached) draws a median that is not
    reached (more than half not reached) as a ▲ at ``censored_at`` (a dashed line labelled
    ``censored_label``, default "censored at …"), annotated "k/n reached" (``reached`` names
    the word). ``failure`` names a boolean per-seed variable (e.g. runs that failed) whose
    fraction is drawn on a twin y axis (dotted, ×; ``gid="failure"``, labelled
    ``failure_label``, default "fraction <failure>") — [decision] only when some seed has it;
    otherwise the panel says "no seed <failure>". Returns the main Axes. Example::

        ax = sensitivity(ds, "lr", "final_loss", by="variant", failure="crashed")
    """
    check_ds(ds)
    ds = select(ds, where)
    check_axis(ds, axis)
    if by is not None:
        check_axis(ds, by)
        if by == axis:
            raise ConfigError(f"by={by!r} is the plotted axis; choose another grid axis")
    dims = [axis] + ([by] if by else [])
    s = summarize(ds, metric, dims, ci=ci, seed=seed, stat=stat, censored_at=censored_at)
    nby = s.sizes[by] if by else 1
    if nby > max_lines:
        raise ConfigError(f"sensitivity: {nby} values of {by!r} exceed max_lines={max_lines}")
    ax = new_ax(ax)
    xv = s[axis].values
    x, categorical = _positions(xv)
    use_log = auto_log(xv, log, f"grid axis {axis!r}")
    rate = bool(s.attrs["rate"])
    cap = s.attrs["censored_at"]
    capped = bool(np.isfinite(cap)) and not rate
    finite_hi = s.hi.values[np.isfinite(s.hi.values)]
    top = cap if capped else (finite_hi.max() * 1.1 if finite_hi.size else 1.0)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    series = []
    for j in range(nby):
        sub = s.isel({by: j}) if by else s
        c = colors[j % len(colors)]
        y, lo, hi = sub.estimate.values, sub.lo.values, sub.hi.values
        fin = np.isfinite(y)
        label = f"{by}={fmt(s[by].values[j])}" if by else None
        ax.plot(x, np.where(fin, y, np.nan), "o-", color=c, label=label, gid="estimate")
        ok = ~np.isnan(lo)  # open-ended (censored) bounds are drawn up to `censored_at`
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
            if "n_censored" in sub:
                got = (sub.n - sub.n_censored).values[nr]
                for xi, kk, nn in zip(x[nr], got, sub.n.values[nr]):
                    ax.annotate(
                        f"{kk}/{nn} {reached}",
                        (xi, top),
                        xytext=(0, 6 + 9 * j),  # stacked per line
                        textcoords="offset points",
                        ha="center",
                        fontsize=7,
                        color=c,
                    )
        series.append((c, label))
    if capped:
        cap_label = censored_label or f"censored at {fmt(cap)}"
        ax.axhline(cap, color="0.5", ls="--", lw=1, label=cap_label)
    if use_log:
        from matplotlib.ticker import NullFormatter

        ax.set_xscale("log")
        ax.set_xticks(x, [fmt(v) for v in xv])  # label the grid values themselves
        ax.xaxis.set_minor_formatter(NullFormatter())
    if categorical:
        ax.set_xticks(x, [fmt(v) for v in xv])
        ax.set_xlim(-0.5, len(x) - 0.5)
    if rate:
        ax.set_ylim(-0.03, 1.03)
    elif capped and cap > 0:
        ax.set_ylim(top=cap * 1.1)  # room for the "not reached" markers
    ax.set_xlabel(axis)
    ax.set_ylabel(f"{s.attrs['label']}\n({s.attrs['stat']}, {s.attrs['interval']})")
    n = np.unique(s.n.values)
    nnote = f"n = {n[0]} runs per point" if n.size == 1 else f"n = {n.min()}-{n.max()} runs"
    ax.set_title(
        f"{s.attrs['label']} vs {axis}{pooled_note(json.loads(s.attrs['pooled']))}\n{nnote}",
        fontsize=9,
    )
    if failure is not None and s.attrs["metric"] != failure:
        d = summarize(ds, _as_rate(failure), dims, ci=ci)
        if d.k.values.sum() > 0:
            tw = ax.twinx()
            for j, (c, _) in enumerate(series):
                sub = d.isel({by: j}) if by else d
                tw.plot(x, sub.estimate.values, ":x", color=c, gid="failure")
            tw.set_ylim(0, max(0.1, 1.2 * float(np.nanmax(d.estimate.values))))
            tw.set_ylabel(f"{failure_label or f'fraction {failure}'} (dotted, ×)")
        else:
            ax.text(
                0.99,
                0.01,
                f"no seed {failure}",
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
    metric: Metric,
    *,
    where: Mapping[str, Any] | None = None,
    ax=None,
    annotate: bool = True,
    ci: float = 0.95,
    seed: int = 0,
    stat: str = "median",
    censored_at: float | None = None,
    reached: str = "reached",
    failure: str | None = None,
    failure_label: str | None = None,
    cmap: str | None = None,
    fontsize: float = 7,
):
    """The metric over a 2-D grid: ``x`` along columns, ``y`` along rows (increasing upwards),
    one equally sized cell per grid point, ticks labeled with the actual values, a colorbar.

    With ``annotate`` each cell shows its value, ``n`` (runs) and, with ``failure`` (a boolean
    per-seed variable), the number of seeds that have it, if any: "k <failure_label>" (default
    the variable's name); other grid axes are pooled (or fixed with ``where``). A median of a
    censored metric (see :func:`sensitivity`; ``censored_at=``) that is not reached is a grey
    cell reading "not reached" with the count that reached it ("k/n reached", ``reached``
    names the word). The image (``ax.images[0].get_array()``) is the estimate, shape
    ``(len(y), len(x))``. Example::

        heatmap(ds, "lr", "width", "solved", where={"variant": "b"}, failure="crashed")
    """
    check_ds(ds)
    ds = select(ds, where)
    check_axis(ds, x)
    check_axis(ds, y)
    if x == y:
        raise ConfigError(f"heatmap: x and y are both {x!r}")
    s = summarize(ds, metric, [y, x], ci=ci, seed=seed, stat=stat, censored_at=censored_at)
    z = s.estimate.values
    rate = bool(s.attrs["rate"])
    ax = new_ax(ax)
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
    ax.set_xticks(np.arange(s.sizes[x]), [fmt(v) for v in s[x].values])
    ax.set_yticks(np.arange(s.sizes[y]), [fmt(v) for v in s[y].values])
    ax.set_xlabel(x)
    ax.set_ylabel(y)
    cb = ax.figure.colorbar(im, ax=ax)
    cb.set_label(s.attrs["label"] + ("" if rate else f" ({s.attrs['stat']})"))
    ndiv = None
    if failure is not None and s.attrs["metric"] != failure:
        ndiv = summarize(ds, _as_rate(failure), [y, x]).k.values
    if annotate:
        for (i, j), v in np.ndenumerate(z):
            lines = []
            if np.isinf(v) and "n_censored" in s:
                got = int(s.n.values[i, j] - s.n_censored.values[i, j])
                lines += ["not reached", f"{got}/{int(s.n.values[i, j])} {reached}"]
            else:
                lines.append("-" if np.isnan(v) else (f"{v:.2f}" if rate else f"{v:.3g}"))
                lines.append(f"n={int(s.n.values[i, j])}")
            if ndiv is not None and ndiv[i, j] > 0:
                lines.append(f"{int(ndiv[i, j])} {failure_label or failure}")
            if np.isfinite(v):
                r, g, b, _ = cm(im.norm(v))
                color = "black" if 0.299 * r + 0.587 * g + 0.114 * b > 0.5 else "white"
            else:
                color = "black"
            ax.text(
                j, i, "\n".join(lines), ha="center", va="center", fontsize=fontsize, color=color
            )
    pooled = json.loads(s.attrs["pooled"])
    ax.set_title(f"{s.attrs['label']}{pooled_note(pooled)}", fontsize=9)
    return ax
