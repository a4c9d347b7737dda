"""Behaviour of an episode beyond speed and collisions: the cells it visits (coverage), how far
it ranges (radius of gyration) and how long it turns on the spot.

A robot that circles in open space can be fast and never collide; these measures tell it from
one that explores. They accumulate per step inside a ``lax.scan`` (pure functions over a small
pytree, ``vmap``-able), counting only the steps the caller marks as driving.

* **coverage**: the number of distinct ``cell``-metre grid cells (0.5 m by default) the robot's
  centre has been in, on a grid of ``n_cells x n_cells`` cells whose corner is ``origin``
  (e.g. the world's lower-left corner); a pose outside the grid counts in its nearest edge
  cell **[decision]**;
* **radius of gyration** (m): ``sqrt(mean |p - mean p|^2)`` over the driving steps' positions;
* **turning on the spot** (s): the driving steps whose speed is below ``v_still`` (0.05 m/s)
  while the turn rate is above ``omega_turning`` (0.2 rad/s) **[decision]**, times ``dt``.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

CELL = 0.5  # m
N_CELLS = 32  # per axis: a 16 m square at 0.5 m
V_STILL = 0.05  # m/s
OMEGA_TURNING = 0.2  # rad/s


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Behaviour:
    """Running sums of one episode (leading axes allowed)."""

    visited: jax.Array  # bool[..., n_cells * n_cells]
    steps: jax.Array  # f32[...]: driving steps counted
    sum_xy: jax.Array  # f32[..., 2]
    sum_sq: jax.Array  # f32[...]: sum of |p|^2
    turning: jax.Array  # f32[...]: driving steps turning on the spot


def init(n_cells: int = N_CELLS) -> Behaviour:
    z = jnp.zeros((), jnp.float32)
    return Behaviour(jnp.zeros((n_cells * n_cells,), bool), z, jnp.zeros((2,), jnp.float32), z, z)


def update(
    b: Behaviour,
    pose,
    vel,
    drove,
    origin,
    *,
    cell: float = CELL,
    v_still: float = V_STILL,
    omega_turning: float = OMEGA_TURNING,
) -> Behaviour:
    """Add one step: ``pose (x, y, theta)`` after the step, ``vel (v, omega)`` during it,
    ``drove`` (bool) whether it counts, ``origin (x, y)`` the grid's corner."""
    n = int(round(b.visited.shape[-1] ** 0.5))
    xy = pose[:2]
    ij = jnp.clip(jnp.floor((xy - origin) / cell).astype(jnp.int32), 0, n - 1)
    idx = ij[0] * n + ij[1]
    d = jnp.asarray(drove, bool)
    w = d.astype(jnp.float32)
    turning = (jnp.abs(vel[0]) < v_still) & (jnp.abs(vel[1]) > omega_turning)
    return Behaviour(
        visited=b.visited.at[idx].set(b.visited[idx] | d),
        steps=b.steps + w,
        sum_xy=b.sum_xy + w * xy,
        sum_sq=b.sum_sq + w * jnp.sum(xy * xy),
        turning=b.turning + w * turning.astype(jnp.float32),
    )


def summary(b: Behaviour, dt) -> dict:
    """``coverage`` (cells), ``gyration`` (m) and ``turning_s`` (s) of the sums (any leading
    axes)."""
    n = jnp.maximum(b.steps, 1.0)
    mean = b.sum_xy / n[..., None]
    var = b.sum_sq / n - jnp.sum(mean * mean, -1)
    return {
        "coverage": jnp.sum(b.visited, -1).astype(jnp.float32),
        "gyration": jnp.sqrt(jnp.maximum(var, 0.0)),
        "turning_s": b.turning * dt,
    }
