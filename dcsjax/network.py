"""The dynamic cell structure (DCS) as padded, masked JAX arrays (paper §2, docs/design.md §2–3).

A DCS with capacity ``n_max`` is a pytree of fixed-size arrays (:class:`DCSState`): unit
centers, an ``active`` mask, the non-symmetric lateral connection matrix ``C`` (row *i* holds
the connections *emerging* from unit *i*), the units' resources (error variables) and an
``outputs`` pytree whose leaves have a leading unit axis. Inactive slots are masked everywhere,
growth writes into the first free slot, and a full network turns every insertion into a no-op
that reports ``inserted=False`` — never a Python branch on a traced value or a shape change.

Every function here is pure and works under ``jax.jit`` and ``jax.vmap`` (over networks and
over hyper-parameters). Shapes live in the static :class:`DCSConfig`; everything a user may
sweep lives in the traced :class:`DCSParams`.

Paper equations implemented here: (1) normalized RBF readout, (2) neighbourhood, (3) best
matching unit, (4) competitive Hebbian rule (with the decay of §2.2), (8) activations, (9)
readout of several output leaves, (15) error-modulated Kohonen rule; insertion of §2.1–2.2
and footnote 2.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any, NamedTuple

import chex
import jax
import jax.numpy as jnp
import numpy as np

from dcsjax import neighbours as nb
from dcsjax.neighbours import EMPTY, NeighbourLists
from dcsjax.validation import (
    ConfigError,
    check_choice,
    check_float32,
    check_int,
    check_real,
    check_shape,
)

Array = jax.Array
KOHONEN_MODES = ("modulated", "plain")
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
    """A DCS network of fixed capacity ``N`` (see module docstring).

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
# Forward pass: eqs. (2), (3), (8), (1)/(9)
# --------------------------------------------------------------------------------------------


class Forward(NamedTuple):
    """Everything one stimulus ``x`` determines about the network (before any update)."""

    bmu: Array  # int: best matching unit (eq. 3)
    second: Array  # int: second-best unit
    has_second: Array  # bool: at least two active units
    any_active: Array  # bool: at least one active unit
    sqdist: Array  # f32[N]: ||x - e_i||^2 (finite for every slot; mask with `active`)
    nh: Array  # bool[N]: the bmu's neighbourhood Nh(bmu) (eq. 2)
    act: Array  # f32[N]: normalized activations over Nh(bmu) (eq. 8), 0 elsewhere
    rbf_bmu: Array  # f32: unnormalized rbf_bmu(x) = exp(-||x - e_bmu||^2 / d^2)
    # int32[K]: the bmu's neighbours (Nh(bmu) without the bmu, EMPTY in free slots) when the
    # lateral structure is neighbour lists; None for the dense matrix
    nbrs: Array | None = None


def sq_distances(state: DCSState, x: Array) -> Array:
    """``||x - e_i||^2`` for every slot (inactive slots included; mask them yourself).

    For an input dimension up to 16 the sum over it is written out term by term: XLA on CPU
    then computes it in one pass over the centers, where ``jnp.sum`` over the short minor
    axis broadcast ``x`` to the centers' shape first (measured: about an eighth of the
    training step at 1024 seeds). The terms are added in index order."""
    diff = state.centers - x
    dim = diff.shape[-1]
    if dim > 16:
        return jnp.sum(diff * diff, axis=-1)
    out = diff[..., 0] * diff[..., 0]
    for k in range(1, dim):
        out = out + diff[..., k] * diff[..., k]
    return out


def best_two(state: DCSState, sqdist: Array) -> tuple[Array, Array, Array, Array]:
    """Best matching unit (eq. 3) and second-best unit among active units."""
    masked = jnp.where(state.active, sqdist, jnp.inf)
    if masked.shape[-1] == 1:
        bmu = jnp.zeros((), jnp.int32)
        return bmu, bmu, jnp.zeros((), bool), state.active[0]
    # two first-index minima, not lax.top_k (the slowest op of a controller step under vmap
    # on CPU, measured ~30 % of the step) and not jnp.argmin (a variadic value-index
    # reduction, ~7 % of the training step at 1024 seeds): the same indices from plain ones
    idx = jnp.arange(masked.shape[-1], dtype=jnp.int32)
    bmu = _first_argmin(masked, idx)
    rest = jnp.where(idx == bmu, jnp.inf, masked)
    second = _first_argmin(rest, idx)
    return bmu, second, jnp.isfinite(rest[second]), jnp.isfinite(masked[bmu])


def _first_argmin(v: Array, idx: Array) -> Array:
    """``jnp.argmin(v)`` (the first index of the minimum; the first NaN if there is one) from
    two plain reductions."""
    m = jnp.min(v)
    hit = (v == m) | jnp.isnan(v)
    return jnp.min(jnp.where(hit, idx, v.shape[-1] - 1))


def neighbourhood(state: DCSState, unit: Array) -> Array:
    """``Nh(j) = {j} ∪ {i : C_ji ≠ 0}`` over active units (eq. 2)."""
    n = state.active.shape[-1]
    if has_lists(state):
        row = nb.units_mask(nb.row_units(state.lateral, unit, state.active), n)
        return state.active & (row | (jnp.arange(n) == unit))
    return state.active & ((state.lateral[unit] > 0) | (jnp.arange(n) == unit))


def forward(state: DCSState, x: Array, params: DCSParams) -> Forward:
    """bmu, second, neighbourhood and normalized activations for stimulus ``x`` (eqs. 2, 3, 8).

    Activations are computed shifted by the bmu's distance,
    ``exp(-(||x−e_i||² − ||x−e_bmu||²)/d²)``, then normalized over ``Nh(bmu)``: identical to
    eq. (8) in exact arithmetic, and finite and normalized even for a stimulus far from every
    center **[decision]**. An empty network gives all-zero activations.

    With neighbour lists the bmu's row is read from its ``K`` slots; the activations are then
    computed on the same ``[N]`` arrays as with the dense matrix (the reinforcement learner's
    traces need them over all units anyway), so the sums run in the same order and the
    results are bit-identical.
    """
    x = jnp.asarray(x, jnp.float32)
    sq = sq_distances(state, x)
    bmu, second, has_second, any_active = best_two(state, sq)
    nbrs = None
    if has_lists(state):
        nbrs = nb.row_units(state.lateral, bmu, state.active)
        n = state.active.shape[-1]
        nh = state.active & (nb.units_mask(nbrs, n) | (jnp.arange(n) == bmu))
    else:
        nh = neighbourhood(state, bmu)
    d2 = params.d * params.d
    logits = jnp.where(nh, -(sq - sq[bmu]) / d2, -jnp.inf)
    h = jnp.exp(logits)
    act = h / jnp.maximum(jnp.sum(h), 1e-30)
    rbf_bmu = jnp.where(any_active, jnp.exp(-sq[bmu] / d2), 0.0)
    return Forward(bmu, second, has_second, any_active, sq, nh, act, rbf_bmu, nbrs)


def readout(state: DCSState, act: Array) -> dict:
    """Eqs. (1) and (9): each output leaf ``Σ_{j∈Nh(bmu)} a_j θ_j``."""
    return jax.tree.map(lambda o: jnp.tensordot(act, o, axes=1), state.outputs)


def predict(state: DCSState, x: Array, params: DCSParams) -> dict:
    """The network's outputs at ``x`` (eq. 1 / eq. 9)."""
    return readout(state, forward(state, x, params).act)


# --------------------------------------------------------------------------------------------
# Lateral structure: eq. (4) with forgetting (§2.2)
# --------------------------------------------------------------------------------------------


def hebbian(state: DCSState, fwd: Forward, params: DCSParams, do: Array | bool = True) -> DCSState:
    """Competitive Hebbian update, non-symmetric with decay (eq. 4, §2.2).

    Sets ``C[bmu, sec] = C[sec, bmu] = 1``; the *other* connections emerging from the bmu
    are multiplied by ``alpha`` and those falling below ``theta`` are deleted. Only the bmu's
    row decays, so no unit can be cut off by the updates of others **[decision on the exact
    form]**. A no-op when fewer than two units are active or ``do`` is false. Touches one row
    and one entry: O(N), not O(N²); with neighbour lists two rows of ``K`` slots, and a row
    that is full when ``sec`` (or ``bmu``) joins it drops its weakest connection (the
    overflow rule of :mod:`dcsjax.neighbours`).
    """
    bmu, sec = fwd.bmu, fwd.second
    lat = state.lateral
    ok = jnp.logical_and(fwd.has_second, do)
    if has_lists(state):
        return state.replace(lateral=nb.hebbian_rows(lat, bmu, sec, params.alpha, params.theta, ok))
    old_row = lat[bmu]
    row = old_row * params.alpha
    row = jnp.where(row < params.theta, 0.0, row)
    row = row.at[sec].set(1.0).at[bmu].set(0.0)
    lat = lat.at[bmu].set(jnp.where(ok, row, old_row))
    lat = lat.at[sec, bmu].set(jnp.where(ok, 1.0, lat[sec, bmu]))
    return state.replace(lateral=lat)


# --------------------------------------------------------------------------------------------
# Centers: eq. (15)
# --------------------------------------------------------------------------------------------


def modulation(state: DCSState, fwd: Forward) -> Array:
    """Error modulation ``m`` of the Kohonen rate (eq. 15, §2.2) **[decision]**.

    ``m = 1 − min(τ_bmu, τ̄)/max(τ_bmu, τ̄)`` with ``τ̄`` the mean resource of the bmu's
    neighbours: ``m → 0`` as local errors equalize (the paper: "the learning parameter for
    center adaptation becomes the smaller the more equal the local error variables"). A bmu
    without neighbours gets ``m = 1``; all-zero local errors give ``m = 0``.
    """
    nbrs = fwd.nh & (jnp.arange(fwd.nh.shape[-1]) != fwd.bmu)
    k = jnp.sum(nbrs)
    tau_bar = jnp.sum(jnp.where(nbrs, state.resource, 0.0)) / jnp.maximum(k, 1)
    tau_b = state.resource[fwd.bmu]
    hi = jnp.maximum(tau_b, tau_bar)
    m = 1.0 - jnp.minimum(tau_b, tau_bar) / jnp.where(hi > 0, hi, 1.0)
    m = jnp.where(hi > 0, m, 0.0)
    return jnp.where(k > 0, m, 1.0)


def kohonen(
    state: DCSState,
    x: Array,
    fwd: Forward,
    params: DCSParams,
    mode: str = "modulated",
    do: Array | bool = True,
) -> DCSState:
    """Kohonen rule on the bmu and its neighbourhood (eq. 15).

    ``Δe_bmu = ε_b·m·(x − e_bmu)``, ``Δe_i = ε_n·m·(x − e_i)`` for the other units of
    ``Nh(bmu)``; ``m`` from :func:`modulation` when ``mode="modulated"``, ``m = 1`` when
    ``mode="plain"``. Freeze the centers with ``eps_b = eps_n = 0``. ``mode`` is static; a
    false ``do`` makes it a no-op.
    """
    if mode not in KOHONEN_MODES:
        raise ConfigError(f"kohonen mode = {mode!r} is not allowed: choose one of {KOHONEN_MODES}")
    m = modulation(state, fwd) if mode == "modulated" else 1.0
    x = jnp.asarray(x, jnp.float32)
    if fwd.nbrs is not None:  # neighbour lists: only the bmu's and its neighbours' rows
        return state.replace(centers=_kohonen_rows(state.centers, x, fwd, params, m, do))
    n = state.active.shape[-1]
    is_bmu = jnp.arange(n) == fwd.bmu
    rate = jnp.where(is_bmu, params.eps_b, jnp.where(fwd.nh, params.eps_n, 0.0)) * m
    rate = jnp.where(jnp.logical_and(fwd.any_active, do), rate, 0.0)
    return state.replace(centers=state.centers + rate[:, None] * (x - state.centers))


def _kohonen_rows(centers: Array, x: Array, fwd: Forward, params: DCSParams, m, do) -> Array:
    """Eq. (15) on the ``1 + K`` rows of the bmu and its neighbours (``fwd.nbrs``): the same
    float32 expression per row as the dense rule, whose other rows stay unchanged
    (``e + 0·(x − e) = e``)."""
    n = centers.shape[0]
    units = jnp.concatenate([fwd.bmu.astype(jnp.int32)[None], fwd.nbrs])
    rate = jnp.where(jnp.arange(units.shape[0]) == 0, params.eps_b, params.eps_n) * m
    rate = jnp.where(jnp.logical_and(fwd.any_active, do), rate, 0.0)
    write = (units >= 0) & fwd.any_active
    e = centers[jnp.maximum(units, 0)]
    new = e + rate[:, None] * (x - e)
    return centers.at[jnp.where(write, units, n)].set(new, mode="drop")


# --------------------------------------------------------------------------------------------
# Resources
# --------------------------------------------------------------------------------------------


def accumulate_resource(state: DCSState, unit: Array, err2: Array, params: DCSParams) -> DCSState:
    """Decay all resources by ``resource_decay``, then add ``err2`` to ``unit``'s
    **[decision: decay then accumulate, every step]**. Inactive slots stay 0."""
    tau = state.resource * params.resource_decay
    tau = tau.at[unit].add(jnp.asarray(err2, jnp.float32))
    return state.replace(resource=jnp.where(state.active, tau, 0.0))


# --------------------------------------------------------------------------------------------
# Insertion (§2.1, §2.2, footnote 2): masked writes into the first free slot
# --------------------------------------------------------------------------------------------


class Insertion(NamedTuple):
    inserted: Array  # bool: a unit was written
    slot: Array  # int: the slot written (meaningless when not inserted)


def free_slot(state: DCSState) -> tuple[Array, Array]:
    """The first inactive slot, and whether there is one."""
    return jnp.argmin(state.active), ~jnp.all(state.active)


def insert_unit(
    state: DCSState,
    center: Array,
    outputs: dict,
    links: Array,
    resource: Array | float = 0.0,
    do: Array | bool = True,
) -> tuple[DCSState, Insertion]:
    """Write a unit into the first free slot when ``do`` and there is room; else a no-op.

    ``links`` (bool[N]) are connected to the new unit in both directions (strength 1). With
    neighbour lists the new unit keeps at most ``K`` links, those to the lowest-indexed units
    **[decision]** (its row has ``K`` slots); see :func:`insert_linked`.
    """
    slot, room = free_slot(state)
    ok = jnp.logical_and(do, room)
    n = state.active.shape[-1]
    links = jnp.asarray(links, bool) & state.active & (jnp.arange(n) != slot)
    if has_lists(state):
        k = state.lateral.max_degree
        units = jnp.nonzero(links, size=k, fill_value=EMPTY)[0].astype(jnp.int32)
        return insert_linked(state, center, outputs, units, resource, do)
    lat = state.lateral
    row = jnp.where(ok, links.astype(jnp.float32), lat[slot])
    lat = lat.at[slot].set(row)
    lat = lat.at[:, slot].set(jnp.where(ok, links.astype(jnp.float32), lat[:, slot]))
    return _write_unit(state, slot, ok, center, outputs, resource, lat)


def insert_linked(
    state: DCSState,
    center: Array,
    outputs: dict,
    units: Array,
    resource: Array | float = 0.0,
    do: Array | bool = True,
) -> tuple[DCSState, Insertion]:
    """:func:`insert_unit` with the links given as unit indices ``units`` (int[L], ``L <= K``
    with neighbour lists; :data:`~dcsjax.neighbours.EMPTY` entries and inactive units
    skipped). With neighbour lists it touches the new unit's row and the ``L`` linked rows
    only; a linked row that is full drops its weakest connection (the overflow rule)."""
    units = jnp.asarray(units, jnp.int32)
    if not has_lists(state):
        n = state.active.shape[-1]
        mask = jnp.any(jnp.arange(n)[:, None] == units[None, :], axis=-1)
        return insert_unit(state, center, outputs, mask, resource, do)
    slot, room = free_slot(state)
    ok = jnp.logical_and(do, room)
    live = (units >= 0) & state.active[jnp.maximum(units, 0)] & (units != slot)
    units = jnp.where(live, units, EMPTY)
    # [decision] no list refers to an inactive unit (every operation keeps it so), so the
    # dense rule's overwrite of column `slot` has nothing to clear here
    lat = nb.set_row(state.lateral, slot, units, ok)
    for i in range(units.shape[0]):
        lat = nb.connect(lat, units[i], slot, ok & live[i])
    return _write_unit(state, slot, ok, center, outputs, resource, lat)


def _write_unit(state, slot, ok, center, outputs, resource, lat) -> tuple[DCSState, Insertion]:
    """The new unit's center, resource and outputs written into ``slot`` where ``ok``."""
    new = state.replace(
        centers=state.centers.at[slot].set(
            jnp.where(ok, jnp.asarray(center, jnp.float32), state.centers[slot])
        ),
        active=state.active.at[slot].set(state.active[slot] | ok),
        lateral=lat,
        resource=state.resource.at[slot].set(
            jnp.where(ok, jnp.asarray(resource, jnp.float32), state.resource[slot])
        ),
        outputs=jax.tree.map(
            lambda o, v: o.at[slot].set(jnp.where(ok, jnp.asarray(v, o.dtype), o[slot])),
            state.outputs,
            outputs,
        ),
    )
    return new, Insertion(ok, slot)


def insert_prototype(
    state: DCSState,
    x: Array,
    y: dict,
    params: DCSParams,
    do: Array | bool = True,
    resource: Array | float = 0.0,
) -> tuple[DCSState, Insertion]:
    """One-shot learning of a prototype ``(x, y)`` (§2.1), exact even with overlap (footnote 2).

    The new unit ``r`` sits at ``x`` and is connected to the current bmu ``b`` (the pair the
    Hebbian rule would connect at ``x``), so at ``x`` the neighbourhood is ``{r, b}`` and eq. (1)
    reads ``y = (θ_r + h_b θ_b)/(1 + h_b)`` with ``h_b = rbf_b(x)``. Solving for
    ``θ_r = (1 + h_b)·y − h_b·θ_b`` makes the network output *exactly* ``y`` at ``x``. In an
    empty network ``θ_r = y``.
    """
    x = jnp.asarray(x, jnp.float32)
    fwd = forward(state, x, params)
    h_b = fwd.rbf_bmu  # 0 when the network is empty
    theta_r = jax.tree.map(
        lambda o, v: (1.0 + h_b) * jnp.asarray(v, jnp.float32) - h_b * o[fwd.bmu],
        state.outputs,
        y,
    )
    if has_lists(state):
        units = jnp.where(fwd.any_active, fwd.bmu, EMPTY).astype(jnp.int32)[None]
        return insert_linked(state, x, theta_r, units, resource, do)
    n = state.active.shape[-1]
    links = (jnp.arange(n) == fwd.bmu) & fwd.any_active
    return insert_unit(state, x, theta_r, links, resource, do)


def no_unit_responds(fwd: Forward, params: DCSParams) -> Array:
    """The distance-driven insertion criterion (§2.2): ``rbf_bmu(x) < act_threshold``, or an
    empty network."""
    return (fwd.rbf_bmu < params.act_threshold) | ~fwd.any_active


def insert_distance_driven(
    state: DCSState, x: Array, fwd: Forward, params: DCSParams, do: Array | bool = True
) -> tuple[DCSState, Insertion]:
    """Distance-driven insertion (§2.2): when ``rbf_bmu(x) < act_threshold`` (or the network is
    empty), insert a unit at ``x`` whose outputs keep the network's output at ``x`` unchanged
    (solved as in :func:`insert_prototype`, so behaviour stays continuous) **[decision]**."""
    cond = jnp.logical_and(do, no_unit_responds(fwd, params))
    y = readout(state, fwd.act)
    return insert_prototype(state, x, y, params, do=cond)


def insert_error_driven(
    state: DCSState, params: DCSParams, do: Array | bool = True
) -> tuple[DCSState, Insertion]:
    """Error-driven insertion (§2.1, after growing cell structures / DCS-GCS).

    When the largest resource ``τ_l`` exceeds ``err_threshold``: ``n`` = the neighbour of
    ``l`` with the largest resource, ``γ = τ_n/(τ_n + τ_l)``, new unit ``r`` at
    ``e_l + γ(e_n − e_l)`` with outputs interpolated the same way; resources split
    ``Δτ_l = ½(1−γ)τ_l``, ``Δτ_n = ½γτ_n``, ``τ_r = Δτ_l + Δτ_n``; connect ``r–l``, ``r–n``
    and cut ``l–n``. A no-op when ``l`` has no neighbour or the network is full. Neighbours
    count in either direction of ``C`` **[decision]**. With neighbour lists the column of
    ``l`` is a search of every row's ``K`` slots (O(N·K)); ``l–n`` is cut before ``r`` is
    linked, so a full row of ``l`` or ``n`` that held the other makes room without an
    overflow (without one the result is the dense rule's).
    """
    n_units = state.active.shape[-1]
    idx = jnp.arange(n_units)
    tau = state.resource
    l_ = jnp.argmax(jnp.where(state.active, tau, -jnp.inf))
    if has_lists(state):
        lists = state.lateral
        row = nb.units_mask(nb.row_units(lists, l_, state.active), n_units)
        nbrs = state.active & (row | nb.column_mask(lists, l_)) & (idx != l_)
    else:
        nbrs = state.active & ((state.lateral[l_] > 0) | (state.lateral[:, l_] > 0)) & (idx != l_)
    n_ = jnp.argmax(jnp.where(nbrs, tau, -jnp.inf))
    tl, tn = tau[l_], tau[n_]
    cond = jnp.logical_and(do, (tl > params.err_threshold) & jnp.any(nbrs))
    gamma = tn / jnp.maximum(tl + tn, 1e-30)
    center = state.centers[l_] + gamma * (state.centers[n_] - state.centers[l_])
    outs = jax.tree.map(lambda o: o[l_] + gamma * (o[n_] - o[l_]), state.outputs)
    d_l, d_n = 0.5 * (1.0 - gamma) * tl, 0.5 * gamma * tn
    if has_lists(state):
        ok = jnp.logical_and(cond, free_slot(state)[1])  # insert_linked's `inserted`
        lists = nb.disconnect(state.lateral, l_, n_, ok)
        lists = nb.disconnect(lists, n_, l_, ok)
        units = jnp.stack([l_, n_]).astype(jnp.int32)
        new, ins = insert_linked(state.replace(lateral=lists), center, outs, units, d_l + d_n, cond)
        lat = new.lateral
    else:
        links = (idx == l_) | (idx == n_)
        new, ins = insert_unit(state, center, outs, links, d_l + d_n, cond)
        ok = ins.inserted
        lat = new.lateral
        lat = lat.at[l_, n_].set(jnp.where(ok, 0.0, lat[l_, n_]))
        lat = lat.at[n_, l_].set(jnp.where(ok, 0.0, lat[n_, l_]))
    res = new.resource
    res = res.at[l_].add(jnp.where(ok, -d_l, 0.0)).at[n_].add(jnp.where(ok, -d_n, 0.0))
    return new.replace(lateral=lat, resource=res), ins


def insertion_due(step: Array, interval: Array) -> Array:
    """Whether error-driven insertion is tried at ``step``: every ``interval`` (>= 1) steps,
    as the λ of growing cell structures."""
    return (step % jnp.maximum(interval, 1.0).astype(jnp.int32)) == 0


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
