"""Grids of a sweep: axes over traced configuration keys, and one configuration per point.

Grid specs: ``key=v1,v2,…`` (JSON values, or bare strings such as ``sonar=realistic,ideal``),
``key=logspace:a:b:n`` (``n`` values ``10**a … 10**b``), ``key=linspace:a:b:n``; from Python
also a dict ``{key: [v1, v2] | "logspace:a:b:n"}``. Keys that fix shapes or the compiled
program (the schema's static keys) are refused: run one sweep per value.
"""

from __future__ import annotations

import copy
import dataclasses
import itertools
import json

import jax
import jax.numpy as jnp
import numpy as np

from dcsjax.batching import stack
from dcsjax.validation import ConfigError
from experiments.avoidance.config import STATIC_KEYS, parse_value, resolve_key, validate_config
from experiments.avoidance.program import by_sharing


@dataclasses.dataclass(frozen=True)
class Axis:
    name: str  # the dim name in the results dataset (the bare key where unique)
    section: str
    key: str
    values: tuple

    @property
    def dotted(self) -> str:
        return f"{self.section}.{self.key}"


def _num(text: str, spec: str) -> float:

    try:
        return float(text)
    except ValueError:
        raise ConfigError(f"--grid {spec!r}: {text!r} is not a number") from None


def parse_axis(spec: str) -> Axis:
    """``key=v1,v2`` | ``key=logspace:a:b:n`` | ``key=linspace:a:b:n`` → :class:`Axis`."""

    if "=" not in spec:
        raise ConfigError(f"--grid {spec!r}: expected key=values, e.g. beta_mu=1e-3,3e-3")
    key, text = (t.strip() for t in spec.split("=", 1))
    sec, k = resolve_key(key)  # "did you mean" on unknown keys
    if (sec, k) in STATIC_KEYS:
        raise ConfigError(
            f"--grid {sec}.{k}: this key fixes array shapes or the compiled program and cannot "
            "be a grid axis; run one sweep per value"
        )
    if text.startswith(("logspace:", "linspace:")):
        parts = text.split(":")
        if len(parts) != 4:
            raise ConfigError(f"--grid {spec!r}: expected {parts[0]}:start:stop:count")
        a, b = _num(parts[1], spec), _num(parts[2], spec)
        n = _num(parts[3], spec)
        if n != int(n) or not 1 <= n <= 10_000:
            raise ConfigError(f"--grid {spec!r}: count must be an integer in [1, 10000]")
        f = np.logspace if parts[0] == "logspace" else np.linspace
        values = tuple(float(f"{v:.6g}") for v in f(a, b, int(n)))
    else:
        values = tuple(parse_value(v.strip()) for v in text.split(",") if v.strip())
    if not values:
        raise ConfigError(f"--grid {spec!r}: no values")
    if len(set(map(json.dumps, values))) != len(values):
        raise ConfigError(f"--grid {spec!r}: repeated values")
    return Axis(name=k, section=sec, key=k, values=values)


def parse_grid(specs: list[str]) -> list[Axis]:

    if not specs:
        raise ConfigError("--grid is required (at least one axis, e.g. --grid beta_mu=1e-3,1e-2)")
    axes = [parse_axis(s) for s in specs]
    dotted = [a.dotted for a in axes]
    for d in dotted:
        if dotted.count(d) > 1:
            raise ConfigError(f"--grid {d} is given twice")
    names = [a.name for a in axes]
    # [decision] dims are named by the bare key; by section.key only where bare keys collide
    return [dataclasses.replace(a, name=a.dotted) if names.count(a.name) > 1 else a for a in axes]


def grid_configs(base: dict, axes: list[Axis]) -> list[dict]:
    """One validated configuration per grid point (C order: the last axis varies fastest)."""

    out = []
    for values in itertools.product(*(a.values for a in axes)):
        cfg = copy.deepcopy(base)
        for a, v in zip(axes, values):
            cfg[a.section][a.key] = v
        try:
            validate_config(cfg)
        except ConfigError as e:
            point = ", ".join(f"{a.name}={v}" for a, v in zip(axes, values))
            raise ConfigError(f"grid point {point}: {e}") from None
        out.append(cfg)
    return out


def stack_params(points: list, n_seeds: int, shared: tuple[str, ...] = ()):
    """The traced parameters of every grid point (``build_params`` of each), each repeated
    for the seeds: leaves ``[G·S, …]``; the leaves named in ``shared`` (key paths,
    :func:`shared_leaves`) once, with no run axis."""
    return by_sharing(
        stack(points), shared, lambda x: jnp.repeat(x, n_seeds, axis=0), lambda x: x[0]
    )


def shared_leaves(points: list) -> tuple[str, ...]:
    """The key paths (``jax.tree_util.keystr``) of the traced parameters that are equal at every
    grid point (``points``: ``build_params`` of each): a sweep passes them once, shared by all
    its runs (``Static.shared_params``), so that its step costs what a single run's does."""
    flat = [jax.tree_util.tree_flatten_with_path(p)[0] for p in points]
    return tuple(
        jax.tree_util.keystr(path)
        for i, (path, x) in enumerate(flat[0])
        if all(np.array_equal(np.asarray(f[i][1]), np.asarray(x)) for f in flat[1:])
    )


def grid_specs(grid) -> list[str]:
    """``["key=v1,v2", ...]`` or ``{key: [v1, v2] | "logspace:a:b:n"}`` as ``--grid`` specs."""
    if isinstance(grid, dict):
        return [
            f"{k}={v if isinstance(v, str) else ','.join(json.dumps(x) for x in v)}"
            for k, v in grid.items()
        ]
    return list(grid)
