"""Helpers to build batches of pytrees for ``jax.vmap`` (seeds, grids of hyper-parameters)."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def broadcast(tree, n: int):
    """Repeat every leaf of ``tree`` along a new leading axis of length ``n``."""
    return jax.tree.map(lambda v: jnp.broadcast_to(jnp.asarray(v), (n,) + jnp.shape(v)), tree)


def stack(trees):
    """Stack a sequence of equal-structured pytrees along a new leading axis."""
    return jax.tree.map(lambda *v: jnp.stack(v), *trees)


def apply_where(fn, mask, carry, args=(), arg_axes=None, cap: int | None = None):
    """``vmap(fn)(carry, *args)`` for the rows where ``mask`` holds; the other rows of ``carry``
    are returned unchanged (``fn`` must return a pytree shaped like one row of ``carry``).

    The indices of the masked rows are compacted into fixed-size passes of ``cap`` rows
    processed by a ``lax.while_loop`` until none is left (zero passes when the mask is empty),
    so the cost follows the number of masked rows, not the batch — the point where a masked
    ``vmap`` would run ``fn`` for every row. ``arg_axes``: per entry of ``args``, ``None``
    (shared) or a ``vmap`` in_axes prefix (``0``, or a pytree of per-leaf axes) for an entry
    batched along the rows.
    """
    n = mask.shape[0]
    cap = min(cap or max(4, n // 32), n)
    arg_axes = (0,) * len(args) if arg_axes is None else tuple(arg_axes)
    # batched entries get every leaf along axis 0 (the shared leaves of a prefix broadcast)
    args = [
        a if ax is None else jax.vmap(lambda x: x, in_axes=(ax,), axis_size=n)(a)
        for a, ax in zip(args, arg_axes)
    ]
    in_axes = tuple(None if ax is None else 0 for ax in arg_axes)

    def body(c):
        cur, rem = c
        (idx,) = jnp.nonzero(rem, size=cap, fill_value=n)
        gi = jnp.minimum(idx, n - 1)
        take = lambda x: x[gi]  # noqa: E731
        sub = [a if ax is None else jax.tree.map(take, a) for a, ax in zip(args, in_axes)]
        out = jax.vmap(fn, in_axes=(0, *in_axes))(jax.tree.map(take, cur), *sub)
        put = lambda full, part: full.at[idx].set(part, mode="drop")  # noqa: E731
        return jax.tree.map(put, cur, out), rem.at[idx].set(False, mode="drop")

    out, _ = jax.lax.while_loop(lambda c: jnp.any(c[1]), body, (carry, mask))
    return out
