"""Plots of results over seeds and grids of hyper-parameters (matplotlib; never shows).

Every function takes an :class:`xarray.Dataset` of per-run results (e.g. one loaded with
:func:`dcsjax.results.load`) — a single run
(dims ``seed``, ``trial``, ``eval``) or a sweep (the same variables with one leading dim per grid
axis, listed in order in ``ds.attrs["grid_axes"]``) — and an optional ``ax``; it draws into that
Axes (or a new figure) and returns it, so notebooks can compose panels::

    import functools
    import matplotlib.pyplot as plt
    from dcsjax import plots, results

    ds = results.load("runs/sweep")  # one results directory (a sweep: the experiment's loader)
    steps = functools.partial(plots.censored, var="trials_to_goal")
    fig, axs = plt.subplots(1, 3, figsize=(15, 4), layout="constrained")
    plots.sensitivity(ds, "lr", "solved", by="width", failure="crashed", ax=axs[0])
    plots.heatmap(ds, "lr", "width", steps, ax=axs[1])
    plots.distribution(ds, steps, by="lr", ax=axs[2])
    fig.savefig("sweep.png")

The numbers behind a figure are available without drawing: :func:`metric_over_seeds` (one value
per run, dims ``(grid..., seed)``) and :func:`summarize` (the statistic and its interval per grid
point).

Metrics (the ``metric`` argument) are a name or a callable ``f(ds) -> DataArray`` with a ``seed``
dim (and any of the grid dims):

* boolean per-seed variables (``solved``, ``crashed``, …) are *rates*: the fraction of seeds with
  a 95 % Wilson score interval (:func:`dcsjax.stats.wilson_interval`);
* any other per-seed variable (``final_loss``, ``units``, …) by name; a per-evaluation variable
  by name gives its value at the final evaluation;
* callables: :func:`final_mean` (the mean of a per-trial variable over each run's last trials),
  :func:`censored` (a time to an event, right-censored: runs that never reached it are +inf)
  and :func:`reached` (whether they reached it, a rate), e.g.
  ``functools.partial(censored, var="trials_to_goal")``.

Continuous metrics are summarized by their median over seeds with a percentile-bootstrap interval
(``stat="mean"`` for the mean).

The caller names what a plot should know about its experiment: ``censored_at`` (where a censored
metric stops: values at or above it are not reached; a :func:`censored` metric carries it),
``failure`` (a boolean per-seed variable, e.g. runs that failed, drawn on a twin axis or counted
per cell) and the labels of both.

Decisions:

* [decision] A censored metric's run that never reached the event is **+inf** in the median and
  its bootstrap, i.e. treated as right-censored at ``censored_at`` (the budget): such a run would
  have needed more than any run that reached it within the same budget, so the median over *all*
  runs is exact as long as more than half reached it, and is reported as "not reached" (plotted
  as a ▲ at ``censored_at``, an open-ended interval) otherwise. Plots of such a metric also say
  how many runs never reached it; :func:`reached` plots that fraction as a rate.
* [decision] Grid axes that a plot does not show are **pooled**: every (grid point, seed) counts
  as one run, i.e. the average over those axes with equal weight per grid point. Fix them instead
  with ``where={"width": 0.1}`` (a value, or a list of values to keep a subset).
* [decision] Rates are plotted at the observed fraction ``k/n``, with the (asymmetric) Wilson
  interval as the error bar.
* [decision] A positive numeric grid axis is drawn on a log scale when its values span at least
  one decade (``max/min >= 10``), the value axis of :func:`distribution` beyond two decades;
  ``log=True/False`` overrides. Heat-map cells are equally sized and
  ordered by value whatever the spacing, with ticks labeled by the actual values.
"""

from __future__ import annotations

from dcsjax.plots.hyperparameters import heatmap, sensitivity
from dcsjax.plots.metrics import Metric as Metric
from dcsjax.plots.metrics import censored, final_mean, metric_over_seeds, reached, summarize
from dcsjax.plots.runs import band, distribution, learning_curves, profile
from dcsjax.plots.selection import grid_axes

__all__ = [
    "band",
    "censored",
    "distribution",
    "final_mean",
    "grid_axes",
    "heatmap",
    "learning_curves",
    "metric_over_seeds",
    "profile",
    "reached",
    "sensitivity",
    "summarize",
]
