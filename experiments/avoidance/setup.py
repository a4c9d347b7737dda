"""A run resolved once: its configuration, static part, compiled program, traced parameters,
worlds and random keys by stream, in one frozen object.

    from experiments.avoidance.setup import resolve
    s = resolve(cfg)                      # cfg: a validated configuration (make_config)
    carry = s.program.init(s.run_keys, s.params)
    carry = s.program.chunk(carry, s.keys("train"), s.params, "sim_train", 1000, True, True)

Training (:func:`experiments.avoidance.driver.run`), evaluation, loading a run's agents, the
sweep (one :class:`Setup` per program of a grid) and the benchmarks open a run through
:func:`resolve` instead of building its pieces one by one. The keys come from the stream table
of :mod:`experiments.avoidance.streams`.

[decision] The setup holds the program (``get_program(static)``, cached per static
configuration), so it sits above :mod:`~experiments.avoidance.program` in the layers:
configuration → build → program → setup → driver.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp

from experiments.avoidance import streams
from experiments.avoidance.build import build_params, load_worlds
from experiments.avoidance.config import Static, static_of
from experiments.avoidance.evaluation import poses_of
from experiments.avoidance.program import Program, get_program


@dataclasses.dataclass(frozen=True)
class Setup:
    """One compiled batch of runs, resolved from a configuration.

    ``config``: the validated configuration (a sweep's: its base point); ``static``: the
    static part (shapes, batching, devices); ``params``: the traced parameters (every run's, a
    leading run axis in a sweep); ``worlds``: ``{"train", "test"}`` :class:`sim.World`;
    ``run_keys[R, 2]``: the runs' keys (the batch padded to a multiple of the device count,
    the padding repeating the last run); ``n_real``: the runs that count (the rest is dropped
    from the results); ``checkpoint``: where the driver checkpoints (``None``: in memory
    only); ``label``: a prefix for progress lines (a sweep's program)."""

    config: dict
    static: Static
    params: Any
    worlds: dict
    run_keys: Any
    n_real: int
    checkpoint: Path | None = None
    label: str = ""

    @property
    def program(self) -> Program:
        return get_program(self.static)

    def keys(self, name: str):
        """The stream ``name`` (:data:`streams.RUN_STREAMS`) of every run, ``[R, 2]``."""
        return streams.stream(self.run_keys, name)

    def poses(self, k: int | None = None) -> dict:
        """The K start poses per world of the final evaluation and the checks (the same for
        every run; ``k`` defaults to ``evaluation.episodes``), from ``evaluation.pose_seed``."""
        return poses_of(self.config, k, (self.worlds["train"], self.worlds["test"]))

    def real(self, tree):
        """``tree`` (leading run axis) without the padding runs."""
        return jax.tree.map(lambda x: x[: self.n_real], tree)


def pad_runs(tree, n_pad: int):
    """Repeat the last run ``n_pad`` times along the leading axis (padding for sharding).
    [decision] Padding runs duplicate the last real run, so checkpoints hold only the real runs
    (``[:n_real]``) and a run can resume on a different number of devices."""
    if n_pad == 0:
        return tree
    return jax.tree.map(lambda x: jnp.concatenate([x, jnp.repeat(x[-1:], n_pad, 0)]), tree)


def resolve(
    cfg: dict,
    out: Path | None = None,
    n_devices: int | None = None,
    n_seeds: int | None = None,
    **static,
) -> Setup:
    """The :class:`Setup` of one configuration: every seed shares one parameter set; the seeds
    are split over ``n_devices`` local devices (default: all), the batch padded to a multiple
    of their number. ``out``: the results directory (its ``checkpoint``); ``n_seeds``: another
    number of runs than ``run.seeds`` (e.g. an evaluation of loaded agents); ``static``: other
    fields of :class:`Static` (e.g. ``eval_steps``)."""
    st = static_of(cfg)
    n = st.n_seeds if n_seeds is None else n_seeds
    n_dev = min(n_devices or jax.local_device_count(), n)
    n_pad = -n % n_dev
    st = dataclasses.replace(st, n_seeds=n + n_pad, n_devices=n_dev, **static)
    train, test = load_worlds(cfg)
    return Setup(
        config=cfg,
        static=st,
        params=build_params(cfg, worlds=(train, test)),
        worlds={"train": train, "test": test},
        run_keys=pad_runs(streams.run_keys(cfg["run"]["root_seed"], n), n_pad),
        n_real=n,
        checkpoint=None if out is None else Path(out) / "checkpoint",
    )
