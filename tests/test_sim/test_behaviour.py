"""The behaviour measures (sim.behaviour) against hand-computed trajectories: a straight line,
a circle and a turn on the spot."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sim import behaviour as B


def _run(poses, vels, drove=None, origin=(0.0, 0.0), dt=0.1, n_cells=B.N_CELLS):
    poses = jnp.asarray(poses, jnp.float32)
    vels = jnp.asarray(vels, jnp.float32)
    drove = jnp.ones(len(poses), bool) if drove is None else jnp.asarray(drove)
    o = jnp.asarray(origin, jnp.float32)

    @jax.jit
    def go(poses, vels, drove):
        def body(b, x):
            return B.update(b, *x, o), None

        return jax.lax.scan(body, B.init(n_cells), (poses, vels, drove))[0]

    return {k: float(v) for k, v in B.summary(go(poses, vels, drove), dt).items()}


def test_a_straight_line():
    """Along y = 0.25 from x = 0.05 to 4.95 (0.1 m steps at 0.5 m/s): ten 0.5 m cells, a
    gyration of L / sqrt(12) for uniform samples over length L (discrete: sqrt((n^2-1)/12)
    steps), no turning."""
    x = np.arange(0.05, 5.0, 0.1)
    poses = np.stack([x, np.full_like(x, 0.25), np.zeros_like(x)], 1)
    vels = np.tile([0.5, 0.0], (len(x), 1))
    out = _run(poses, vels)
    n = len(x)
    assert out["coverage"] == 10
    assert out["gyration"] == pytest.approx(0.1 * math.sqrt((n * n - 1) / 12), rel=1e-5)
    assert out["turning_s"] == 0.0


def test_a_circle_and_its_cells():
    """A full circle of radius 0.9 m about (3, 3), uniformly sampled: gyration 0.9 m; it stays
    inside the 2 m square of 4 x 4 cells around the centre and never enters the inner 2 x 2
    (their far corners are 0.71 m out), so it visits the ring of 12; a dense NumPy sampling
    agrees."""
    a = np.linspace(0, 2 * np.pi, 2000, endpoint=False)
    poses = np.stack([3 + 0.9 * np.cos(a), 3 + 0.9 * np.sin(a), a + np.pi / 2], 1)
    vels = np.tile([0.5, 0.5], (len(a), 1))
    out = _run(poses, vels)
    assert out["gyration"] == pytest.approx(0.9, rel=1e-4)
    cells = {(int(x // 0.5), int(y // 0.5)) for x, y in poses[:, :2]}
    assert out["coverage"] == len(cells) == 12
    assert out["turning_s"] == 0.0


def test_turning_on_the_spot_counts_time_but_no_range():
    poses = np.tile([2.0, 2.0, 0.0], (30, 1))
    vels = np.tile([0.0, 1.0], (30, 1))
    out = _run(poses, vels, dt=0.1)
    assert out["turning_s"] == pytest.approx(3.0)
    assert out["coverage"] == 1 and out["gyration"] == pytest.approx(0.0, abs=1e-3)


def test_only_driving_steps_count_and_the_grid_clips_at_its_edge():
    poses = np.array([[0.25, 0.25, 0], [9.0, 9.0, 0], [100.0, -5.0, 0]])
    vels = np.array([[0.0, 1.0], [0.0, 1.0], [0.5, 0.0]])
    out = _run(poses, vels, drove=[True, False, True], n_cells=8)  # a 4 m grid
    # the second step does not count; the third lies beyond the grid: its edge cell (7, 0)
    assert out["coverage"] == 2
    assert out["turning_s"] == pytest.approx(0.1)
    assert out["gyration"] == pytest.approx(0.5 * math.hypot(100 - 0.25, -5 - 0.25), rel=1e-5)
