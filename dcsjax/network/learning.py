"""The learning rules of a DCS: the competitive Hebbian rule of the lateral structure
(:func:`hebbian`, eq. 4 with the decay of §2.2), the Kohonen rule of the centers
(:func:`kohonen`, :func:`modulation`, eq. 15) and the resources
(:func:`accumulate_resource`)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from dcsjax import neighbours as nb
from dcsjax.network.forward_pass import Forward
from dcsjax.network.state import DCSParams, DCSState, has_lists
from dcsjax.validation import ConfigError

Array = jax.Array
KOHONEN_MODES = ("modulated", "plain")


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
