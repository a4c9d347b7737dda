"""Statistics over seeds (NumPy/SciPy; seeded and reproducible).

What it offers
--------------
* Interval estimates, returned as :class:`Estimate` (``value``, ``low``, ``high``,
  ``confidence``, ``method``, ``n``; ``str()`` reads ``0.42 [0.31, 0.55] (95% bca, n=64)``):

  - :func:`bootstrap_ci` -- percentile or BCa bootstrap CI of a statistic over seeds
    (``"mean"``, ``"median"``, ``"iqm"`` or a callable), vectorized (chunked index matrices);
  - :func:`difference_ci` -- bootstrap CI of ``statistic(a) - statistic(b)``, paired or not;
  - :func:`probability_of_improvement` -- bootstrap CI of ``P(a > b) + 0.5 P(a = b)``;
  - :func:`rate` -- a rate with a Wilson or Clopper--Pearson interval
    (:func:`wilson_interval`, :func:`clopper_pearson_interval` give the bare bounds).

* Tests, returned as :class:`TestResult`: :func:`welch_test` (Welch's t, with the
  Welch--Satterthwaite CI of the mean difference) and :func:`mann_whitney` (U, p, and the
  common-language effect size).
* Multiple comparisons: :func:`holm` (family-wise error) and :func:`benjamini_hochberg` (false
  discovery rate), for p-values of any shape.
* Planning: :func:`seeds_needed` and :func:`power` for a two-sample t test or two proportions.
* Learning curves: :func:`moving_average`, :func:`quantile_band`, :func:`learning_curve_band`;
  :func:`lasting_start` (a run's final streak of passing checks); runs measured at their own
  points (env steps) on one grid: :func:`on_grid`, :func:`band_over`, :func:`fraction_over`.
* :func:`iqm`, the interquartile mean.

Every resampling function takes ``seed`` (an ``int`` or a ``numpy.random.Generator``); the same
integer seed gives identical output. NaNs are never averaged silently: ``nan_policy="raise"``
(the default) refuses them, ``"omit"`` drops them and the returned ``n`` says how many values
were used. Infinite values are always refused. Bad arguments raise
:class:`dcsjax.validation.ConfigError` naming the argument and the allowed range.

Recommended defaults
--------------------
* Per scalar-per-seed outcome (e.g. final collisions per 100 m, trials to criterion): report a
  95 % percentile bootstrap CI over seeds (``bootstrap_ci(x)``, 10,000 resamples, seeded), and
  compare two configurations with :func:`welch_test` plus :func:`difference_ci`; add
  :func:`mann_whitney` / :func:`probability_of_improvement` when the distribution is skewed.
* Report effect sizes (the mean difference with its CI, the probability of improvement), not
  only p-values; correct families of tests with :func:`holm` (or :func:`benjamini_hochberg`
  for large exploratory grids).
* Report failure rates (fraction learned, fraction diverged) with :func:`rate`, and never hide
  diverged runs: count them, show them, and say when a statistic was computed without them.
* The IQM is meant for aggregating many tasks; on a single task report the median or mean
  together with the distribution of runs (e.g. :func:`quantile_band` or all per-seed values).

Layout
------
:mod:`~dcsjax.stats.base` (result types, input checks), :mod:`~dcsjax.stats.resampling`
(the bootstrap engine), :mod:`~dcsjax.stats.bootstrap` (bootstrap CIs, :func:`iqm`),
:mod:`~dcsjax.stats.two_sample` (tests and effect sizes), :mod:`~dcsjax.stats.rates`,
:mod:`~dcsjax.stats.multiple_testing`, :mod:`~dcsjax.stats.planning` (power, seeds needed) and
:mod:`~dcsjax.stats.curves` (learning curves). Import from :mod:`dcsjax.stats` itself.
"""

from dcsjax.stats.base import Estimate, TestResult
from dcsjax.stats.bootstrap import bootstrap_ci, difference_ci, iqm
from dcsjax.stats.curves import (
    band_over,
    fraction_over,
    lasting_start,
    learning_curve_band,
    moving_average,
    on_grid,
    quantile_band,
)
from dcsjax.stats.multiple_testing import benjamini_hochberg, holm
from dcsjax.stats.planning import power, seeds_needed
from dcsjax.stats.rates import (
    clopper_pearson_interval,
    newcombe_interval,
    rate,
    threshold_profile,
    wilson_interval,
)
from dcsjax.stats.two_sample import mann_whitney, probability_of_improvement, welch_test

__all__ = [
    "Estimate",
    "TestResult",
    "band_over",
    "benjamini_hochberg",
    "bootstrap_ci",
    "clopper_pearson_interval",
    "difference_ci",
    "fraction_over",
    "holm",
    "iqm",
    "lasting_start",
    "learning_curve_band",
    "mann_whitney",
    "moving_average",
    "newcombe_interval",
    "on_grid",
    "power",
    "probability_of_improvement",
    "quantile_band",
    "rate",
    "seeds_needed",
    "threshold_profile",
    "welch_test",
    "wilson_interval",
]
