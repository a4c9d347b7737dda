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

from dcsjax.plots.grid import heatmap, sensitivity
from dcsjax.plots.metrics import BUILTIN_METRICS as BUILTIN_METRICS
from dcsjax.plots.metrics import Metric as Metric
from dcsjax.plots.metrics import final_mean, metric_over_seeds, summarize
from dcsjax.plots.runs import distribution, learning_curves
from dcsjax.plots.selection import grid_axes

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
