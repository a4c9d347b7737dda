"""Bounded-degree neighbour lists: a sparse form of the lateral connection matrix ``C``.

The paper's case for DCS (§2) is that a stimulus only concerns its best matching unit and that
unit's topological neighbours. The dense form of the lateral structure (``f32[N, N]``, see
:mod:`dcsjax.network`) is 40 kB of a network of 100 units and every update of eq. (4) streams
whole rows of it. Here each unit ``i`` keeps at most ``K`` of the connections emerging from it
(row ``i`` of ``C``) in ``K`` slots:

* ``index int[N, K]``: the unit ``j`` of each slot, :data:`EMPTY` (−1) for a free slot;
* ``strength f32[N, K]``: ``C[i, j] > 0`` of a used slot, 0 for a free one;
* ``overflows int32[]``: how many connections the overflow rule has dropped so far (a counter
  for diagnostics; it never changes the network's behaviour).

Invariants (kept by every operation of :mod:`dcsjax.network`): a row holds no unit twice and
never the unit itself; a used slot has a strength > 0 and names an active unit; the order of
the slots carries no meaning. So a row of neighbour lists and the same row of ``C`` hold the
same connections as long as no row needed more than ``K``.

**Overflow** **[decision]**: when a connection must be added to a row whose ``K`` slots are
all used, the *weakest* connection of that row is dropped to make room (the smallest strength;
among equal strengths the one to the lowest-indexed unit, so the rule does not depend on the
slots' history), and ``overflows`` counts it. The weakest connection is the one eq. (4)'s
decay would delete next. Only that row changes: the dropped unit keeps its own connection back
(the lateral structure is non-symmetric anyway, docs/design.md §3).

Everything here is pure and works under ``jax.jit`` and ``jax.vmap`` except the host-side
converters :func:`from_dense_numpy` and :func:`to_dense_numpy` (NumPy, for construction,
analysis and tests); :func:`to_dense` is the traceable converter. ``np.asarray(lists)`` gives
the dense matrix (host-side code that reads ``np.asarray(state.lateral)`` keeps working).
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np

Array = jax.Array
EMPTY = -1  # the index of a free slot


def index_dtype(n_max: int):
    """``int16`` when every unit index fits (``n_max <= 32767``), else ``int32``
    **[decision]**: at ``n_max = 100`` and ``K = 16`` the indices take 3.2 kB instead of
    6.4 kB per network."""
    return jnp.int16 if n_max <= np.iinfo(np.int16).max else jnp.int32


@chex.dataclass(frozen=True)
class NeighbourLists:
    """Row ``i``: the connections emerging from unit ``i`` (see the module docstring)."""

    index: Array  # int[N, K]: neighbour unit per slot, EMPTY for a free slot
    strength: Array  # f32[N, K]: C[i, index[i, k]] > 0 for a used slot, 0 for a free one
    overflows: Array  # int32[]: connections dropped by the overflow rule so far

    @property
    def max_degree(self) -> int:
        return self.index.shape[-1]

    def __array__(self, dtype=None, copy=None):
        """The dense matrix ``C`` (host-side; a leading batch axis is kept)."""
        dense = to_dense_numpy(self)
        return dense if dtype is None else dense.astype(dtype)


def empty(n_max: int, max_degree: int) -> NeighbourLists:
    """No connections: every slot free."""
    return NeighbourLists(
        index=jnp.full((n_max, max_degree), EMPTY, index_dtype(n_max)),
        strength=jnp.zeros((n_max, max_degree), jnp.float32),
        overflows=jnp.zeros((), jnp.int32),
    )


# --------------------------------------------------------------------------------------------
# Converters
# --------------------------------------------------------------------------------------------


def to_dense(lists: NeighbourLists) -> Array:
    """The dense ``f32[N, N]`` matrix ``C`` of one network (traceable; ``vmap`` for a batch)."""
    n, k = lists.index.shape
    rows = jnp.broadcast_to(jnp.arange(n)[:, None], (n, k))
    cols = jnp.where(lists.index >= 0, lists.index.astype(jnp.int32), n)  # free: dropped
    return jnp.zeros((n, n), jnp.float32).at[rows, cols].set(lists.strength, mode="drop")


def to_dense_numpy(lists: NeighbourLists) -> np.ndarray:
    """The dense matrix ``C`` as NumPy (host-side); leading batch axes are kept."""
    idx = np.asarray(lists.index)
    w = np.asarray(lists.strength, np.float32)
    n = idx.shape[-2]
    out = np.zeros((*idx.shape[:-1], n), np.float32)
    used = idx >= 0
    where = np.nonzero(used)
    out[(*where[:-1], idx[used].astype(np.int64))] = w[used]
    return out


def from_dense_numpy(lateral, max_degree: int, active=None) -> tuple[NeighbourLists, np.ndarray]:
    """Neighbour lists holding the connections of a dense ``[N, N]`` matrix (host-side).

    Self-connections, connections ``<= 0`` and (with ``active``) connections from or to an
    inactive unit are left out. A row with more than ``max_degree`` connections keeps the
    strongest (ties: the lowest unit indices), the overflow rule applied all at once; the
    number dropped is the lists' ``overflows``. Slots are filled in increasing unit order.
    Returns the lists and the per-row number of connections dropped.
    """
    lat = np.array(lateral, np.float32)
    n = lat.shape[0]
    if lat.shape != (n, n):
        raise ValueError(f"from_dense_numpy: expected a square matrix, got shape {lat.shape}")
    keep = (lat > 0) & ~np.eye(n, dtype=bool)
    if active is not None:
        a = np.asarray(active, bool)
        keep &= a[:, None] & a[None, :]
    index = np.full((n, max_degree), EMPTY, np.int64)
    strength = np.zeros((n, max_degree), np.float32)
    dropped = np.zeros(n, np.int64)
    for i in range(n):
        js = np.flatnonzero(keep[i])
        if js.size > max_degree:
            order = np.lexsort((js, -lat[i, js]))  # strongest first, then lowest index
            dropped[i] = js.size - max_degree
            js = np.sort(js[order[:max_degree]])
        index[i, : js.size] = js
        strength[i, : js.size] = lat[i, js]
    lists = NeighbourLists(
        index=jnp.asarray(index, index_dtype(n)),
        strength=jnp.asarray(strength),
        overflows=jnp.asarray(int(dropped.sum()), jnp.int32),
    )
    return lists, dropped


# --------------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------------


def row_units(lists: NeighbourLists, unit: Array, active: Array) -> Array:
    """The units of ``unit``'s row (int32[K], :data:`EMPTY` in free slots and for a unit that
    is not active)."""
    idx = lists.index[unit].astype(jnp.int32)
    ok = (idx >= 0) & active[jnp.maximum(idx, 0)]
    return jnp.where(ok, idx, EMPTY)


def units_mask(units: Array, n: int) -> Array:
    """``bool[n]``: which units appear in ``units`` (int[K], :data:`EMPTY` entries ignored).

    A comparison of every unit with every slot (``n × K``), not a scatter: under ``vmap`` on
    CPU XLA runs a scatter as a loop over its updates, the comparison as one vectorized pass
    (faster in a micro-benchmark at 1024 seeds, n = 100, K = 16) **[decision]**."""
    return jnp.any(jnp.arange(n, dtype=jnp.int32)[:, None] == units[None, :], axis=-1)


def column_mask(lists: NeighbourLists, unit: Array) -> Array:
    """``bool[N]``: the units whose row holds ``unit`` (column ``unit`` of ``C`` is > 0);
    O(N·K)."""
    return jnp.any(lists.index.astype(jnp.int32) == unit, axis=-1)


# --------------------------------------------------------------------------------------------
# Writing one row (all O(K))
# --------------------------------------------------------------------------------------------


def _slot_for(idx: Array, w: Array, unit: Array) -> tuple[Array, Array]:
    """Where ``unit`` goes in a row ``(idx, w)``: its own slot when present, else the first
    free slot, else the weakest connection's slot (the overflow rule). Also returns whether
    that last case (an overflow) applies.

    One key per slot ranks the three cases (−2: ``unit`` itself, −1: free, else the strength;
    strengths are > 0), ties go to the lowest unit index (−1 for every free slot) and then
    to the lowest slot: three reductions over ``K``."""
    k = idx.shape[-1]
    key = jnp.where(idx == unit, -2.0, jnp.where(idx >= 0, w, -1.0))
    m = jnp.min(key)
    cand = key == m
    u = jnp.min(jnp.where(cand, idx, jnp.iinfo(jnp.int32).max))
    slot = jnp.min(jnp.where(cand & (idx == u), jnp.arange(k, dtype=jnp.int32), k))
    return slot, m >= 0


def connect(lists: NeighbourLists, i: Array, j: Array, ok: Array) -> NeighbourLists:
    """``C[i, j] = 1`` where ``ok`` (the overflow rule makes room in a full row). Writes one
    slot, not the row: under ``vmap`` a scatter of one element per network (with the
    three-reduction slot search, eq. 4 on the lists ran 1.5x faster at 1024 seeds than
    writing whole rows)."""
    idx, w = lists.index[i].astype(jnp.int32), lists.strength[i]
    slot, over = _slot_for(idx, w, j)
    new_j = jnp.where(ok, j, idx[slot]).astype(lists.index.dtype)
    return lists.replace(
        index=lists.index.at[i, slot].set(new_j),
        strength=lists.strength.at[i, slot].set(jnp.where(ok, 1.0, w[slot])),
        overflows=lists.overflows + (ok & over).astype(jnp.int32),
    )


def disconnect(lists: NeighbourLists, i: Array, j: Array, ok: Array) -> NeighbourLists:
    """``C[i, j] = 0`` where ``ok`` (frees ``j``'s slot in row ``i``, if it has one)."""
    idx, w = lists.index[i], lists.strength[i]
    cut = (idx == j) & ok
    return lists.replace(
        index=lists.index.at[i].set(jnp.where(cut, EMPTY, idx).astype(idx.dtype)),
        strength=lists.strength.at[i].set(jnp.where(cut, 0.0, w)),
    )


def set_row(lists: NeighbourLists, i: Array, units: Array, ok: Array) -> NeighbourLists:
    """Row ``i`` := strength 1 to each of ``units`` (int[L], L <= K, :data:`EMPTY` entries
    skipped) and nothing else, where ``ok``."""
    k = lists.max_degree
    units = units.astype(jnp.int32)
    if units.shape[-1] < k:
        pad = jnp.full((k - units.shape[-1],), EMPTY, jnp.int32)
        units = jnp.concatenate([units, pad])
    w = jnp.where(units >= 0, 1.0, 0.0).astype(jnp.float32)
    return lists.replace(
        index=lists.index.at[i].set(jnp.where(ok, units, lists.index[i]).astype(lists.index.dtype)),
        strength=lists.strength.at[i].set(jnp.where(ok, w, lists.strength[i])),
    )


def hebbian_rows(
    lists: NeighbourLists, bmu: Array, sec: Array, alpha: Array, theta: Array, ok: Array
) -> NeighbourLists:
    """Eq. (4) with decay on the lists (see :func:`dcsjax.network.hebbian`): the bmu's other
    connections are multiplied by ``alpha`` and deleted below ``theta`` (or at 0), then
    ``C[bmu, sec] = 1`` (the overflow rule if the row is still full) and ``C[sec, bmu] = 1``.
    The same float32 products and comparisons as the dense rule, so the same strengths."""
    idx, w = lists.index[bmu].astype(jnp.int32), lists.strength[bmu]
    decayed = w * alpha
    # dense: where(row < theta, 0, row) and a connection is an entry > 0
    keep = (idx >= 0) & (idx != sec) & ~(decayed < theta) & (decayed > 0)
    idx = jnp.where(keep, idx, EMPTY)
    w = jnp.where(keep, decayed, 0.0)
    slot, over = _slot_for(idx, w, sec)  # sec's slot was freed: the first free slot
    sel = jnp.arange(idx.shape[-1]) == slot
    idx, w = jnp.where(sel, sec, idx), jnp.where(sel, 1.0, w)
    old_idx, old_w = lists.index[bmu], lists.strength[bmu]
    out = lists.replace(
        index=lists.index.at[bmu].set(jnp.where(ok, idx, old_idx).astype(old_idx.dtype)),
        strength=lists.strength.at[bmu].set(jnp.where(ok, w, old_w)),
        overflows=lists.overflows + (ok & over).astype(jnp.int32),
    )
    return connect(out, sec, bmu, ok)
