"""Reports on the experiment's runs and sweeps: the library and its commands.

Commands
--------
``python -m experiments.report DIR [DIR …]`` (:mod:`experiments.report.__main__`)
    The settling report of finished runs and sweeps: one row per condition (a run, or each
    grid point of a sweep) from the final evaluation, the cost of learning, the periodic checks
    (``--checks N``), every condition against a reference (``--versus DIR``), realistic vs
    idealized sonar as effect sizes, the numbers as JSON (``--json FILE``); ``--interim``
    reports runs and sweeps that have not finished from their checkpoints.
``python -m experiments.report.compare DIR [DIR …]`` (console script ``dcsjax-summarize``)
    The seed statistics of each run as a Markdown table, and a two-run comparison.

Modules
-------
:mod:`~experiments.report.tables`
    The numbers, computed by :mod:`dcsjax.stats`: the conditions of a run or sweep
    (:func:`conditions`), per condition a row (:func:`row`: fractions with Wilson intervals,
    quartiles over seeds, :func:`useful`, :func:`collision_cost`, :func:`check_progress`),
    realistic vs idealized (:func:`pairs`, :func:`effect`: bootstrap differences, probability
    of improvement, Mann-Whitney, seeds needed for 80 % power), a condition against a
    reference (:func:`versus`) and the whole JSON record (:func:`record`).
:mod:`~experiments.report.formatting`
    The rendering: :func:`markdown` (the report), :func:`condition_card` (one condition as a
    two-column table), :func:`checks_markdown`,
    :func:`interim_markdown`, and the cells' formats (:func:`pct`, :func:`name`,
    :func:`pick_checks`).
:mod:`~experiments.report.archive`
    The archive ``results/``: a run's small record and the ledger of root seeds
    (:func:`~experiments.report.archive.archive_run`, ``--archive``), and the docs' tables
    generated from it (``python -m experiments.report.archive [--write]``, ``make tables``).
:mod:`~experiments.report.drawing`
    The report's figure: the conditions' threshold profiles (``--profiles PNG``).
:mod:`~experiments.report.unfinished`
    Runs and sweeps that have not finished: :func:`interim`, from their checkpoints.
:mod:`~experiments.report.compare`
    The per-run seed statistics (:func:`~experiments.report.compare.stats_of`), their table
    and the two-run comparison, with its command: ``from experiments.report import compare``
    (not imported with the package, so that ``python -m experiments.report.compare`` runs it
    once).

:func:`report` is the settling report in one call: its Markdown and its JSON record. The
experiment library
(:mod:`experiments.avoidance`) does not import this package; the Markdown tables of both come
from :func:`experiments.avoidance.summary.markdown_table`.
"""

from __future__ import annotations

from pathlib import Path

from experiments.report.formatting import (
    checks_markdown,
    condition_card,
    heldout_markdown,
    interim_markdown,
    markdown,
    pct,
)
from experiments.report.tables import (
    GOAL_COLLISIONS,
    GOAL_SPEED,
    LASTING_CHECKS,
    TRAPPED_RUN,
    collision_cost,
    conditions,
    effect,
    record,
    useful,
    versus,
)
from experiments.report.unfinished import interim

# What a user calls: the report and its record, its Markdown, the interim report, the
# statistics of one condition (useful, collision cost, effect, versus) and the goal's
# thresholds. The rows' helpers (row, pairs, pick_checks, label_of, ...) stay in their modules.
__all__ = [
    "GOAL_COLLISIONS",
    "GOAL_SPEED",
    "LASTING_CHECKS",
    "TRAPPED_RUN",
    "checks_markdown",
    "collision_cost",
    "condition_card",
    "conditions",
    "effect",
    "heldout_markdown",
    "interim",
    "interim_markdown",
    "markdown",
    "pct",
    "record",
    "report",
    "useful",
    "versus",
]


def report(
    paths: list[Path],
    versus_path: Path | None = None,
    goal_speed: float = GOAL_SPEED,
    goal_collisions: float = GOAL_COLLISIONS,
    checks: int = 0,
    lasting_checks: int = LASTING_CHECKS,
) -> tuple[str, dict]:
    """The Markdown report and its JSON record (:func:`record`) for the runs and sweeps in
    ``paths``; ``versus_path``: a run (one condition) every other condition is compared with;
    ``checks``: the periodic checks printed per condition (the record holds them all);
    ``lasting_checks``: the passing checks at the end that make a lasting pass."""
    rec = record(paths, versus_path, goal_speed, goal_collisions, lasting_checks)
    text = markdown(
        rec["conditions"],
        rec["realistic_vs_ideal"],
        rec["versus"],
        checks,
        rec["heldout"],
        rec["heldout_versus"],
    )
    return text, rec
