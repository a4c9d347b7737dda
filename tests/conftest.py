"""What the tests share: the tiny configurations of the avoidance experiment and their fixtures.

One tiny static configuration (2 seeds, 6 trials, chunks of 60 steps, 40 evaluation steps, at
most 12 units) serves the command-line tests, the in-process runs and the reliability tests, so
each test process compiles its program once. Tests that need other sizes override fields of it
(``tiny_config(seeds=4, sets=[...])``) instead of writing a configuration of their own.

Tests are grouped by the package they test: ``tests/test_dcsjax/``, ``tests/test_sim/``,
``tests/test_experiments/`` (named so that no folder of tests shadows the package it tests);
the tests of the whole project (its layers, docs, notebooks, and the property tests that cross
packages) sit in ``tests/`` itself.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import tempfile

import pytest

CACHE_ENV = "JAX_COMPILATION_CACHE_DIR"


def pytest_configure(config):
    """One persistent XLA compilation cache for the whole session, empty at its start: the
    test processes (both pytest-xdist workers) and every subprocess a test starts (the
    command-line, notebook and multi-device tests) load a program another one compiled
    instead of compiling it again. A loaded program is the compiled one, so results are the
    same; each session starts cold, as CI does. A cache the caller names in the environment is
    used instead (and kept)."""
    if hasattr(config, "workerinput") or os.environ.get(CACHE_ENV):
        return  # a worker inherits the controller's environment
    path = tempfile.mkdtemp(prefix="dcsjax-tests-xla-")
    os.environ[CACHE_ENV] = path
    config._dcsjax_xla_cache = path
    if "jax" in sys.modules:  # imported already (a plugin): set it in this process too
        sys.modules["jax"].config.update("jax_compilation_cache_dir", path)


def pytest_unconfigure(config):
    path = getattr(config, "_dcsjax_xla_cache", None)
    if path:
        shutil.rmtree(path, ignore_errors=True)


# The test files that take longest, longest first (worker-seconds of a whole `make test` on the
# 2-core AMD EPYC, from `pytest --junitxml`): `make test` runs the files in this order, each
# file on one worker (`--dist loadfile --no-loadscope-reorder`), so the two workers start on
# the two longest files and the short ones fill in at the end. pytest-xdist's own order (files
# with the most tests first) left the notebooks and the sweep, few tests and the longest
# files, for last, and one worker idle for minutes while the other finished them. A stale
# entry only costs time; files not listed run after these, in pytest's order.
SLOW_FIRST = (
    "tests/test_experiments/test_sweep.py",  # 768 s
    "tests/test_notebooks.py",  # 753 s
    "tests/test_experiments/test_avoidance.py",  # 310 s
    "tests/test_experiments/test_baselines.py",  # ~300 s (under load)
    "tests/test_sim/test_sim_dynamics.py",  # 273 s
    "tests/test_experiments/test_reliability.py",  # 272 s
    "tests/test_experiments/test_rooms.py",  # 212 s
    "tests/test_sim/test_gymnax_env.py",  # 206 s
    "tests/test_experiments/test_evaluation.py",  # 164 s
    "tests/test_layers.py",  # 140 s
    "tests/test_experiments/test_early_stop.py",  # 140 s
    "tests/test_experiments/test_bench_train.py",  # 137 s
    "tests/test_experiments/test_bench_learners.py",  # ~90 s (under load; new)
    "tests/test_experiments/test_train_rooms.py",  # 136 s
    "tests/test_experiments/test_prior_knowledge.py",  # 133 s
    "tests/test_sim/test_sim_orient.py",  # 119 s
    "tests/test_dcsjax/test_reinforce.py",  # 112 s
)


def pytest_collection_modifyitems(session, config, items):
    """Order the files by :data:`SLOW_FIRST` (a stable sort: a file's tests stay together and
    in their order)."""
    rank = {path: i for i, path in enumerate(SLOW_FIRST)}
    items.sort(key=lambda item: rank.get(item.nodeid.split("::", 1)[0], len(rank)))


# the tiny run: the command line's options and the configuration keys it sets
TINY_SIZE = {"seeds": 2, "trials": 6, "chunk_steps": 60, "eval_steps": 40}
TINY_SETS = ("controller.n_max=12",)


def _cli_size(size: dict) -> list[str]:
    return [a for k, v in size.items() for a in (f"--{k.replace('_', '-')}", str(v))]


def make_tiny_config(*sets: str, over: dict | None = None, **size):
    """The tiny configuration, resolved and validated: ``sets`` as ``--set`` strings, ``over``
    as ``{dotted key: value}``, ``size`` replaces the run's size (``seeds``, ``trials``,
    ``chunk_steps``, ``eval_steps``)."""
    from experiments.avoidance import resolve_config

    more = [f"{k}={json.dumps(v)}" for k, v in (over or {}).items()]
    return resolve_config(None, [*TINY_SETS, *sets, *more], **{**TINY_SIZE, **size})


@pytest.fixture(scope="session")
def tiny_args() -> list[str]:
    """The tiny run as command-line options (size and ``--set``s), for
    ``python -m experiments.avoidance``."""
    return [*_cli_size(TINY_SIZE), *(a for s in TINY_SETS for a in ("--set", s))]


@pytest.fixture(scope="session")
def tiny_config():
    """A factory of tiny configurations: ``tiny_config(*sets, over={...}, **size)``
    (:func:`make_tiny_config`)."""
    return make_tiny_config


@pytest.fixture(scope="session")
def tiny_setup():
    """A factory of resolved tiny runs: ``tiny_setup(*sets, over=..., **size)`` is the
    :class:`experiments.avoidance.Setup` (program, parameters, worlds, keys by stream) of that
    configuration."""
    from experiments.avoidance import resolve

    return lambda *sets, over=None, **size: resolve(make_tiny_config(*sets, over=over, **size))
