"""State and parameters of a DCS: the static :class:`DCSConfig` (shapes), the traced
:class:`DCSParams` (hyper-parameters) with the validation helpers the learners' parameters
share, the network :class:`DCSState`, and constructors (:func:`init`, :func:`from_prototypes`)."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import chex
import jax
import jax.numpy as jnp
import numpy as np

from dcsjax import neighbours as nb
from dcsjax.neighbours import NeighbourLists
from dcsjax.validation import (
    ConfigError,
    check_choice,
    check_float32,
    check_int,
    check_real,
    check_shape,
)

Array = jax.Array
LATERAL_FORMS = ("dense", "lists")


# --------------------------------------------------------------------------------------------
# Static configuration (shapes) and traced hyper-parameters
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class DCSConfig:
    """Static (hashable) shape configuration of a DCS.

    Args:
      n_max: capacity, the maximum number of units (rules).
      dim: input dimension ``D``.
      outputs: per-unit output leaves, ``{name: shape}``; an ``int`` shape means a vector of
        that length and ``()`` a scalar, e.g. ``{"mu": 2, "sigma": 2, "value": ()}``; ``{}``
        for a pure vector quantizer.
      lateral: how the lateral matrix ``C`` is stored: ``"dense"`` (default, ``f32[N, N]``)
        or ``"lists"`` (bounded-degree neighbour lists, :mod:`dcsjax.neighbours`: ``K`` slots
        per unit; eq. 4, eq. 15 and the insertions read and write only the rows of the units
        they concern). Without an overflow both give bit-identical results (tested).
      max_degree: ``K``, the slots per unit of ``lateral="lists"`` (>= 2: a unit inserted
        between two others starts with both); ignored for ``"dense"``.
    """

    n_max: int
    dim: int
    outputs: Any = (("y", (1,)),)
    lateral: str = "dense"
    # [decision] K = 16 by default: in the avoidance experiment (n_max = 100, 32 seeds x 2000
    # trials, 380k steps each) 22 seeds never needed a 17th slot and the other 10 dropped
    # 1-7 connections each; K = 12 dropped 12-105 per seed, K = 8 about 1,500, K = 24 none
    max_degree: int = 16

    def __post_init__(self):
        check_int("DCSConfig.n_max", self.n_max, lo=1, hi=1_000_000)
        check_int("DCSConfig.dim", self.dim, lo=1, hi=1_000_000)
        check_choice("DCSConfig.lateral", self.lateral, LATERAL_FORMS)
        check_int("DCSConfig.max_degree", self.max_degree, lo=2, hi=1_000_000)
        items = self.outputs.items() if isinstance(self.outputs, Mapping) else self.outputs
        norm = []
        try:
            items = list(items)
        except TypeError:
            raise ConfigError(
                "DCSConfig.outputs must be a mapping {name: shape}, e.g. {'y': 1}"
            ) from None
        for item in items:
            if not (isinstance(item, tuple | list) and len(item) == 2):
                raise ConfigError("DCSConfig.outputs must be a mapping {name: shape}")
            name, shape = item
            if not isinstance(name, str) or not name:
                raise ConfigError(f"DCSConfig.outputs key {name!r} must be a non-empty string")
            if isinstance(shape, int | np.integer):
                shape = (shape,)
            elif not isinstance(shape, tuple | list):
                raise ConfigError(
                    f"DCSConfig.outputs[{name!r}] = {shape!r} has the wrong type: "
                    "a shape is an int or a tuple of ints"
                )
            for s in shape:
                check_int(f"DCSConfig.outputs[{name!r}] shape entry", s, lo=1, hi=1_000_000)
            norm.append((name, tuple(int(s) for s in shape)))
        if len({n for n, _ in norm}) != len(norm):
            raise ConfigError("DCSConfig.outputs has duplicate names")
        object.__setattr__(self, "outputs", tuple(norm))

    @property
    def output_shapes(self) -> dict[str, tuple[int, ...]]:
        return dict(self.outputs)


@chex.dataclass(frozen=True)
class DCSParams:
    """Traced hyper-parameters of the DCS (sweepable; changing a value never recompiles).

    Build with :meth:`DCSParams.create`, which validates every field outside ``jit``.

    Fields:
      d: uniform RBF width ``d`` of eq. (8), > 0 (in input units).
      alpha: forgetting factor of the lateral connections emerging from the bmu (§2.2,
        eq. 4 with decay), in (0, 1]; 1 = no forgetting.
      theta: deletion threshold: decayed connections below it are removed, in [0, 1).
      eps_b: Kohonen learning rate of the bmu (eq. 15), in [0, 1]; 0 freezes it.
      eps_n: Kohonen learning rate of the bmu's neighbours (eq. 15), in [0, 1].
      resource_decay: factor multiplying every resource each step, in (0, 1]
        **[decision]** (the paper does not say how resources forget).
      err_threshold: error-driven insertion when the largest resource exceeds it, > 0.
      act_threshold: distance-driven insertion when the bmu's (unnormalized) RBF activation
        at the stimulus is below it, in [0, 1); 0 disables distance-driven insertion.
    """

    d: Any = 0.2
    alpha: Any = 0.9
    theta: Any = 0.05
    eps_b: Any = 0.05
    eps_n: Any = 0.005
    resource_decay: Any = 0.999
    err_threshold: Any = 1.0
    act_threshold: Any = 0.1

    # (field, lo, hi, lo_open, hi_open)
    _RANGES = {
        "d": (0.0, None, True, False),
        "alpha": (0.0, 1.0, True, False),
        "theta": (0.0, 1.0, False, True),
        "eps_b": (0.0, 1.0, False, False),
        "eps_n": (0.0, 1.0, False, False),
        "resource_decay": (0.0, 1.0, True, False),
        "err_threshold": (0.0, None, True, False),
        "act_threshold": (0.0, 1.0, False, True),
    }

    @classmethod
    def create(cls, **values) -> DCSParams:
        """Validate and convert to float32 arrays. Scalars or equal-shaped arrays (a batch)."""
        return _create_params(cls, "DCSParams", values)

    def validate(self) -> DCSParams:
        """Re-check every field (outside jit). Returns ``self``."""
        validate_fields(self, "DCSParams")
        return self


def _field_names(cls) -> list[str]:
    return [f.name for f in dataclasses.fields(cls)]


def validate_fields(obj, where: str) -> None:
    """Check every field listed in ``type(obj)._RANGES`` (lo, hi, lo_open, hi_open)."""
    shapes = {}
    for name, (lo, hi, lo_open, hi_open) in type(obj)._RANGES.items():
        bounds = dict(lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open)
        check_real(f"{where}.{name}", getattr(obj, name), **bounds)
        check_float32(f"{where}.{name}", getattr(obj, name), **bounds)  # what jit sees
        if np.ndim(getattr(obj, name)):
            shapes[name] = np.shape(getattr(obj, name))
    check_batch_shapes(where, shapes)


def check_batch_shapes(where: str, shapes: Mapping[str, tuple]) -> None:
    """A batch of hyper-parameters (for ``vmap``) needs one shape for every non-scalar field."""
    if len(set(shapes.values())) > 1:
        listed = ", ".join(f"{k} {v}" for k, v in shapes.items())
        raise ConfigError(
            f"{where}: batched fields have different shapes ({listed}): a batch of "
            "hyper-parameters needs one shape (scalars are shared)"
        )


def _create_params(cls, where: str, values: Mapping[str, Any]):
    from dcsjax.validation import check_keys

    check_keys(where, values.keys(), _field_names(cls))
    obj = cls(**values)
    validate_fields(obj, where)
    return to_float32(obj)


def to_float32(obj):
    """Every ``_RANGES`` field as one float32 array (a list ``[0.1, 0.2]`` becomes one array of
    shape ``(2,)``, not a pytree of two scalars)."""
    return obj.replace(**{n: jnp.asarray(getattr(obj, n), jnp.float32) for n in type(obj)._RANGES})


def create_learner_params(cls, where: str, dcs, values: Mapping[str, Any]):
    """``cls(dcs=..., **values)`` for a learner's parameters (a ``dcs`` field plus the fields of
    ``cls._RANGES``): unknown keys, a ``dcs`` that is not a :class:`DCSParams`, out-of-range or
    float32-overflowing values and batches of different shapes are refused (naming the field);
    everything is converted to float32 arrays."""
    from dcsjax.validation import check_keys

    check_keys(where, values.keys(), list(cls._RANGES))
    if dcs is not None and not isinstance(dcs, DCSParams):
        raise ConfigError(f"{where}.dcs must be a DCSParams, got {dcs!r}")
    obj = cls(dcs=DCSParams.create() if dcs is None else dcs.validate(), **values)
    return validate_learner_params(obj, where)


def validate_learner_params(obj, where: str):
    """Validate ``obj`` (see :func:`create_learner_params`) and convert it to float32."""
    obj.dcs.validate()
    validate_fields(obj, where)
    shapes = {  # one batch shape across these fields and the DCS ones
        f"{pre}{k}": np.shape(getattr(o, k))
        for pre, o in (("dcs.", obj.dcs), ("", obj))
        for k in type(o)._RANGES
        if np.ndim(getattr(o, k))
    }
    check_batch_shapes(where, shapes)
    return to_float32(obj.replace(dcs=to_float32(obj.dcs)))


# --------------------------------------------------------------------------------------------
# State
# --------------------------------------------------------------------------------------------


@chex.dataclass(frozen=True)
class DCSState:
    """A DCS network of fixed capacity ``N`` (see the :mod:`dcsjax.network` docstring).

    Fields: ``centers f32[N, D]``, ``active bool[N]``, ``lateral`` (``C[i, j] > 0``: a
    connection emerging from unit *i* to unit *j*; ``f32[N, N]``, or a
    :class:`~dcsjax.neighbours.NeighbourLists` when ``DCSConfig.lateral = "lists"``: every
    function here reads the form off the state), ``resource f32[N]`` and ``outputs``, a dict
    of arrays with leading axis ``N``.
    """

    centers: Array
    active: Array
    lateral: Array | NeighbourLists
    resource: Array
    outputs: dict

    @property
    def n_units(self) -> Array:
        """Number of active units (traced integer)."""
        return jnp.sum(self.active, axis=-1)


def has_lists(state: DCSState) -> bool:
    """Whether ``state`` stores its lateral structure as neighbour lists (static: the pytree's
    structure, not a traced value)."""
    return isinstance(state.lateral, NeighbourLists)


def lateral_matrix(state: DCSState) -> Array:
    """The dense lateral matrix ``C`` (``f32[N, N]``) of either form (traceable; one network)."""
    return nb.to_dense(state.lateral) if has_lists(state) else state.lateral


def init(config: DCSConfig) -> DCSState:
    """An empty network (no active unit) of the given static shape."""
    n, dim = config.n_max, config.dim
    if config.lateral == "lists":
        lateral = nb.empty(n, config.max_degree)
    else:
        lateral = jnp.zeros((n, n), jnp.float32)
    return DCSState(
        centers=jnp.zeros((n, dim), jnp.float32),
        active=jnp.zeros((n,), bool),
        lateral=lateral,
        resource=jnp.zeros((n,), jnp.float32),
        outputs={k: jnp.zeros((n, *s), jnp.float32) for k, s in config.outputs},
    )


def from_prototypes(
    config: DCSConfig,
    centers: Any,
    outputs: Mapping[str, Any],
    lateral: Any | None = None,
    resource: Any | None = None,
) -> DCSState:
    """A network whose first ``K`` units are the given prototypes (validated, outside jit).

    Args:
      centers: ``[K, D]`` unit centers, ``K <= n_max``.
      outputs: ``{name: [K, *shape]}`` output weights, one entry per configured leaf.
      lateral: optional ``[K, K]`` connection strengths (``C[i, j]``: emerging from *i*);
        default: no connections (each unit is alone in its neighbourhood). With
        ``config.lateral = "lists"`` a row with more than ``max_degree`` connections keeps
        the strongest (the overflow rule, :mod:`dcsjax.neighbours`).
      resource: optional ``[K]`` initial resources (default 0).
    """
    if not isinstance(config, DCSConfig):
        raise ConfigError(f"from_prototypes: config must be a DCSConfig, got {config!r}")
    c = check_shape("from_prototypes centers", centers, (None, config.dim))
    check_float32("from_prototypes centers", c)
    k = c.shape[0]
    if k > config.n_max:
        raise ConfigError(f"from_prototypes: {k} prototypes exceed capacity n_max={config.n_max}")
    from dcsjax.validation import check_keys

    if not isinstance(outputs, Mapping):
        raise ConfigError("from_prototypes outputs must be a mapping {leaf: values}")
    check_keys("from_prototypes outputs", outputs.keys(), config.output_shapes.keys())
    state = init(config)
    new_out = {}
    for name, shape in config.outputs:
        if name not in outputs:
            raise ConfigError(f"from_prototypes outputs: missing leaf {name!r}")
        o = check_shape(f"from_prototypes outputs[{name!r}]", outputs[name], (k, *shape))
        check_float32(f"from_prototypes outputs[{name!r}]", o)
        new_out[name] = state.outputs[name].at[:k].set(o)
    lat = state.lateral
    if lateral is not None:
        lm = check_shape("from_prototypes lateral", lateral, (k, k))
        check_float32("from_prototypes lateral", lm)
        if np.any(lm < 0):
            raise ConfigError("from_prototypes lateral: connection strengths must be >= 0")
        lm = lm * (1.0 - np.eye(k))  # no self-connections
        if has_lists(state):
            full = np.zeros((config.n_max, config.n_max), np.float32)
            full[:k, :k] = lm
            lat, _ = nb.from_dense_numpy(full, config.max_degree)
        else:
            lat = lat.at[:k, :k].set(lm)
    res = state.resource
    if resource is not None:
        r = check_shape("from_prototypes resource", resource, (k,))
        check_float32("from_prototypes resource", r)
        if np.any(r < 0):
            raise ConfigError("from_prototypes resource: resources must be >= 0")
        res = res.at[:k].set(r)
    return state.replace(
        centers=state.centers.at[:k].set(c),
        active=state.active.at[:k].set(True),
        lateral=lat,
        resource=res,
        outputs=new_out,
    )


# --------------------------------------------------------------------------------------------
# Helpers on the state: output masks, the undirected edges
# --------------------------------------------------------------------------------------------


def unit_mask(active: Array, leaf: Array) -> Array:
    """``active`` broadcast against an output leaf with leading unit axis (as its dtype)."""
    return active.reshape(active.shape + (1,) * (leaf.ndim - 1)).astype(leaf.dtype)


def undirected_edges(state: DCSState, mode: str = "mutual") -> np.ndarray:
    """Active undirected edges ``{i, j}`` as an ``[E, 2]`` NumPy array with ``i < j``
    (host-side helper for analysis and plots).

    ``mode="mutual"``: both ``C_ij > 0`` and ``C_ji > 0``; ``mode="either"``: one of them. With
    the non-symmetric rule a unit that never wins keeps its own row forever while the others
    forget it, so "mutual" is the structure the network actually uses **[decision]**.
    """
    active = np.asarray(state.active)
    lat = np.asarray(state.lateral) > 0  # neighbour lists convert to the dense matrix
    sym = (lat & lat.T) if mode == "mutual" else (lat | lat.T)
    sym &= active[:, None] & active[None, :]
    i, j = np.nonzero(np.triu(sym, 1))
    return np.stack([i, j], axis=1)
