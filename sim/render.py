"""Matplotlib pictures of worlds, the robot, its sonar wedges and readings, and trajectories.

python -m sim.render --out docs/img/worlds.png
"""

from __future__ import annotations

import argparse
import math

import jax
import jax.numpy as jnp
import matplotlib.pyplot as plt
import matplotlib.transforms
import numpy as np
from matplotlib.patches import Circle, FancyBboxPatch, Wedge

from .labmate import LabmateEnv, SimParams, SimState, sonar_distances
from .worlds import World, segments_of, test_world, training_world

# [decision] no matplotlib.use() at import: the wanderer (wander_policy) is imported by the
# experiment's evaluation and pre-training, and forcing Agg here switched a notebook's inline
# backend off (its figures vanished); the command line below picks Agg itself


def plot_world(ax, world: World, *, color="k", lw=2.0, title=None):
    """Draw the valid wall segments of one world; equal aspect."""
    for (x0, y0), (x1, y1) in segments_of(world):
        ax.plot([x0, x1], [y0, y1], color=color, lw=lw, solid_capstyle="round")
    ax.set_aspect("equal")
    if title:
        ax.set_title(title, fontsize=9)
    return ax


def plot_robot(ax, pose, params: SimParams, readings=None, *, color="tab:blue", wedges=True):
    """Draw the footprint, heading, and each sonar's cone out to its reading (or ``x_max``).

    Trigger sonars (front, 0-3) are orange, the others grey; idealized (0 deg) sonars are drawn
    as lines. Sensor indices are written next to the mounts.
    """
    pose = np.asarray(pose, np.float64)
    hl, hw, r = (float(params.half_length), float(params.half_width), float(params.radius))
    x, y, th = pose
    c, s = math.cos(th), math.sin(th)
    rot = np.array([[c, -s], [s, c]])
    if hl + hw > 0:
        box = FancyBboxPatch(
            (-hl, -hw),
            2 * hl,
            2 * hw,
            boxstyle=f"round,pad={r}",
            fc=color,
            ec="k",
            alpha=0.5,
            lw=1.0,
        )
        box.set_transform(
            matplotlib.transforms.Affine2D().rotate(th).translate(x, y) + ax.transData
        )
        ax.add_patch(box)
    else:
        ax.add_patch(Circle((x, y), r, fc=color, ec="k", alpha=0.5))
    ax.annotate(
        "",
        xy=(x + 0.5 * c, y + 0.5 * s),
        xytext=(x, y),
        arrowprops=dict(arrowstyle="->", color="k", lw=1.5),
    )
    if not wedges:
        return ax
    mounts = np.asarray(params.mounts, np.float64)
    trig = np.asarray(params.trigger_mask, bool)
    x_max = float(params.x_max)
    half = math.degrees(0.5 * float(params.cone_width))
    if readings is None:
        readings = np.minimum(
            np.asarray(sonar_distances(jnp.asarray(pose, jnp.float32), params)), x_max
        )
    for i, (mx, my, ma) in enumerate(mounts):
        px, py = rot @ np.array([mx, my]) + pose[:2]
        ang = math.degrees(th + ma)
        rd = float(readings[i])
        col = "tab:orange" if trig[i] else "0.5"
        if half > 0.05:
            ax.add_patch(
                Wedge(
                    (px, py),
                    rd,
                    ang - half,
                    ang + half,
                    fc=col,
                    ec=col,
                    alpha=0.35 if rd < x_max else 0.12,
                    lw=0.8,
                )
            )
        else:
            ax.plot(
                [px, px + rd * math.cos(math.radians(ang))],
                [py, py + rd * math.sin(math.radians(ang))],
                color=col,
                lw=1.2,
            )
        ax.text(
            px + 0.18 * math.cos(math.radians(ang)),
            py + 0.18 * math.sin(math.radians(ang)),
            str(i),
            fontsize=6,
            ha="center",
            va="center",
        )
    return ax


def plot_trajectory(ax, poses, collisions=None, *, color="tab:green"):
    """A trajectory ``[T, 3]``; collisions (``bool[T]``) marked with red crosses."""
    poses = np.asarray(poses)
    ax.plot(poses[:, 0], poses[:, 1], color=color, lw=1.0, alpha=0.8)
    if collisions is not None:
        col = np.asarray(collisions, bool)
        ax.plot(poses[col, 0], poses[col, 1], "x", color="tab:red", ms=5)
    return ax


def wander_policy(readings, params: SimParams):
    """A hand-coded reactive wanderer (only for pictures and smoke runs)."""
    front = readings[:4]
    v = params.v_max * jnp.clip((jnp.min(front) - 0.3) / 1.0, 0.1, 1.0)
    turn = (front[0] + 0.5 * front[1]) - (front[3] + 0.5 * front[2])
    return jnp.stack([v, jnp.clip(1.5 * turn, -params.omega_max, params.omega_max)])


def simulate(env: LabmateEnv, params: SimParams, key, n_steps: int, policy=wander_policy):
    """Roll out ``policy(readings, params)``; returns terminal poses, collision flags, state."""

    @jax.jit
    def run(key):
        k0, k1 = jax.random.split(key)
        obs, state = env.reset(k0, params)

        def body(carry, k):
            obs, state = carry
            obs, state, _, _, info = env.step(k, state, policy(obs, params), params)
            return (obs, state), (info["pose"], info["collision"])

        (obs, state), (poses, coll) = jax.lax.scan(
            body, (obs, state), jax.random.split(k1, n_steps)
        )
        return poses, coll, state

    return run(key)


def render_worlds(out: str, n_steps: int = 600, seed: int = 0) -> str:
    """The two built-in worlds, each with a wander trajectory and the robot at its start pose
    showing its realistic sonar wedges out to the readings."""
    env = LabmateEnv()
    fig, axes = plt.subplots(1, 2, figsize=(11, 6.0))
    for ax, (name, world) in zip(axes, [("training", training_world()), ("test", test_world())]):
        params = env.default_params(world, heading_jitter=0.0)
        poses, coll, _ = simulate(env, params, jax.random.key(seed), n_steps)
        plot_world(
            ax,
            world,
            title=f"{name} world: {n_steps} steps of a hand-coded wanderer, "
            f"{int(np.sum(coll))} collisions (x)",
        )
        plot_trajectory(ax, poses, coll)
        _, state = env.reset(jax.random.key(seed), params)
        plot_robot(ax, state.pose, params, np.asarray(state.readings))
        ax.set_xlim(-0.3, 10.3)
        ax.set_ylim(-0.3, 10.3)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    fig.suptitle(
        "Labmate simulator: 0.75 m footprint, 8 sonars (front 0-3 orange), "
        "20° cones cut at the reading (2 m time-out)",
        fontsize=10,
    )
    fig.tight_layout(rect=(0, 0.01, 1, 0.95))
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description="Render the built-in worlds")
    ap.add_argument("--out", default="docs/img/worlds.png")
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    plt.switch_backend("Agg")
    print(render_worlds(args.out, args.steps, args.seed))


__all__ = [
    "plot_world",
    "plot_robot",
    "plot_trajectory",
    "simulate",
    "render_worlds",
    "wander_policy",
    "SimState",
]

if __name__ == "__main__":
    main()
