"""Growth of a DCS (§2.1, §2.2, footnote 2): one-shot insertion of a prototype, distance-
and error-driven insertion, all masked writes into the first free slot that are no-ops (with
``inserted=False``) when the network is full."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from dcsjax import neighbours as nb
from dcsjax.neighbours import EMPTY
from dcsjax.network.forward_pass import Forward, forward, readout
from dcsjax.network.state import DCSParams, DCSState, has_lists

Array = jax.Array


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
