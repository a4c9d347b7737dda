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
