"""The forward pass and readout of a DCS: :func:`forward` (best matching unit, second,
neighbourhood and normalized activations, eqs. 2, 3, 8), :func:`readout` and :func:`predict`
(eqs. 1, 9)."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from dcsjax import neighbours as nb
from dcsjax.network.state import DCSParams, DCSState, has_lists

Array = jax.Array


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
