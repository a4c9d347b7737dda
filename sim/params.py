"""The simulator's configuration: ``SimConfig`` (static: shapes and loop lengths) and
``SimParams`` (traced: a pytree of float32 arrays, the world included), built and validated by
:func:`make_params`. SI units: m, rad, s.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from dcsjax.validation import ConfigError, check_int, check_real

from .worlds import World, training_world


@dataclasses.dataclass(frozen=True)
class SimConfig:
    """Static configuration: everything that fixes an array shape or a loop length."""

    n_sonars: int = 8
    max_segments: int = 64
    n_substeps: int = 4
    max_trial_steps: int = 200
    # [decision] orientation behaviour: heading candidates every 360/orient_bins degrees, and
    # the back-up distances (m, >0 backwards, <0 forwards) tried in this order
    orient_bins: int = 24
    orient_backups: tuple[float, ...] = (0.0, 0.15, 0.3, 0.45, 0.6, -0.15, -0.3, 0.9, -0.6, -0.9)
    # [decision] when no straight back-up frees the robot (flush against a side wall a
    # differential drive cannot turn on the spot), it backs up straight by one of
    # orient_arc_starts, then along an arc of each of orient_arc_lengths at each of these
    # curvatures (1/m; the sign turns the heading), the swept path checked at
    # orient_arc_samples poses along the arc; () disables the fallback. A small set: under
    # vmap (e.g. jax.vmap(env.step)) every robot pays for every arc sample on every step
    orient_arcs: tuple[float, ...] = (1.5, -1.5)
    orient_arc_starts: tuple[float, ...] = (0.0, 0.3, 0.6)  # straight part before the arc (m)
    orient_arc_lengths: tuple[float, ...] = (0.3, 0.6)  # length of the arc (m)
    orient_arc_samples: int = 8
    # run the orientation behaviour inside `step` (lax.cond); `batch_step` runs it in a
    # separate, compacted pass instead
    orient_in_step: bool = True
    # rows per compacted orientation pass in `batch_step` (None: max(4, batch // 32))
    orient_pass_size: int | None = None
    # per-robot wall culling (sim.culling): each step casts against the cull_slots segments
    # nearest to the robot, with the results of the full cast (make_params raises if the
    # world needs more); 0 = off (the default: not faster in the shipped worlds)
    cull_slots: int = 0

    def __post_init__(self):
        check_int("SimConfig.n_sonars", self.n_sonars, lo=1, hi=64)
        check_int("SimConfig.max_segments", self.max_segments, lo=1, hi=100_000)
        check_int("SimConfig.n_substeps", self.n_substeps, lo=1, hi=1000)
        check_int("SimConfig.max_trial_steps", self.max_trial_steps, lo=1)
        check_int("SimConfig.orient_bins", self.orient_bins, lo=4, hi=360)
        if len(self.orient_backups) == 0:
            raise ConfigError("SimConfig.orient_backups is empty: give at least (0.0,)")
        for b in self.orient_backups:
            check_real("SimConfig.orient_backups[i]", b, lo=-2.0, hi=2.0)
        for c in self.orient_arcs:
            check_real("SimConfig.orient_arcs[i]", c, lo=-10.0, hi=10.0)
        for c in self.orient_arc_starts:
            check_real("SimConfig.orient_arc_starts[i]", c, lo=0.0, hi=2.0)
        for c in self.orient_arc_lengths:
            check_real("SimConfig.orient_arc_lengths[i]", c, lo=0.0, hi=2.0, lo_open=True)
        check_int("SimConfig.orient_arc_samples", self.orient_arc_samples, lo=2, hi=1000)
        if self.orient_pass_size is not None:
            check_int("SimConfig.orient_pass_size", self.orient_pass_size, lo=1)
        check_int("SimConfig.cull_slots", self.cull_slots, lo=0, hi=100_000)


# [decision] sonar layout (Fig. 4 is not in our copy): sensors 0-3 on the front edge at +30,
# +10, -10, -30 deg (their 20 deg cones tile -40..+40 deg), 4 right, 5/6 rear, 7 left.
DEFAULT_MOUNTS = np.array(
    [
        [0.375, 0.30, math.radians(30)],
        [0.375, 0.10, math.radians(10)],
        [0.375, -0.10, math.radians(-10)],
        [0.375, -0.30, math.radians(-30)],
        [0.0, -0.375, math.radians(-90)],
        [-0.375, -0.20, math.radians(-150)],
        [-0.375, 0.20, math.radians(150)],
        [0.0, 0.375, math.radians(90)],
    ],
    np.float32,
)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class SimParams:
    """Traced parameters (a pytree of float32 arrays). Build with :func:`make_params`."""

    dt: jax.Array  # control period (s)
    v_min: jax.Array  # forward velocity limits (m/s)
    v_max: jax.Array
    omega_max: jax.Array  # turn-rate limit (rad/s)
    acc_v: jax.Array  # acceleration limits (m/s^2, rad/s^2)
    acc_omega: jax.Array
    half_length: jax.Array  # footprint: box |x|<=hl, |y|<=hw grown by radius (m)
    half_width: jax.Array
    radius: jax.Array
    mounts: jax.Array  # f32[K, 3] sonar (x, y, angle) in the robot frame
    cone_width: jax.Array  # full opening angle of a sonar cone (rad)
    noise: jax.Array  # relative Gaussian noise of a reading
    x_min: jax.Array  # reading range (m); no echo -> x_max
    x_max: jax.Array
    trigger_dist: jax.Array  # a trigger sonar closer than this ends the trial (m)
    trigger_mask: jax.Array  # bool[K] sonars that trigger (and orient): 0-3
    free_dist: jax.Array  # orientation: front distance counted as free space (m)
    orient_margin: jax.Array  # orientation: clearance kept beyond contact/trigger (m)
    heading_jitter: jax.Array  # reset: start heading + U(-j, j) (rad)
    psi_weights: jax.Array  # f32[K] c_i of eq. 18 (the reward, sim.reward): 1 on sonars 0-3
    reward_collision: jax.Array  # r_final: the reinforcement when a collision ends a trial
    reward_progress: jax.Array  # a variant (not the paper's): reinforcement per metre driven
    reward_final_adds: jax.Array  # a variant: on the colliding step, r_final + this * dPsi
    world: World

    def replace(self, **kw) -> SimParams:
        return dataclasses.replace(self, **kw)


def make_params(
    world: World | None = None,
    *,
    sonar: str = "realistic",
    config: SimConfig | None = None,
    **overrides,
) -> SimParams:
    """Validated traced parameters. ``sonar="realistic"`` (20 deg cone, 5 % noise, paper
    §4.1/4.3) or ``"ideal"`` (one ray, no noise); any field may be overridden by keyword.

    Raises :class:`ConfigError` naming the field and its allowed range.
    """
    config = config or SimConfig()
    if sonar not in ("realistic", "ideal"):
        raise ConfigError(f"make_params: sonar = {sonar!r} is not allowed: 'realistic' or 'ideal'")
    k = config.n_sonars
    mounts = DEFAULT_MOUNTS if k == 8 else _ring_mounts(k)
    values = dict(
        dt=0.1,  # paper: 8 sonars at a 2 m time-out need ~94 ms per cycle
        v_min=0.0,  # [decision] jog forward only; the orientation behaviour backs up
        v_max=0.5,  # [decision] Labmate limits (paper gives none)
        omega_max=1.0,
        acc_v=1.0,
        acc_omega=3.0,
        half_length=0.375,
        half_width=0.375,
        radius=0.0,
        mounts=mounts,
        cone_width=math.radians(20.0) if sonar == "realistic" else 0.0,
        noise=0.05 if sonar == "realistic" else 0.0,
        x_min=0.2,
        x_max=2.0,
        trigger_dist=0.2,
        trigger_mask=np.arange(k) < min(4, k),
        free_dist=1.0,  # [decision] "front sensors indicate free space" = all >= 1 m
        orient_margin=0.05,
        heading_jitter=math.pi,  # [decision] reset at the start position, random heading
        psi_weights=(np.arange(k) < min(4, k)).astype(np.float32),  # eq. 18: the front sonars
        reward_collision=-100.0,  # r_final (paper §4.2)
        reward_progress=0.0,  # 0: the paper's reward (a variant rewards progress per metre)
        reward_final_adds=0.0,  # [decision] 0: r_final replaces dPsi on the colliding step
    )
    unknown = set(overrides) - set(values) - {"world"}
    if unknown:
        from dcsjax.validation import check_keys

        check_keys("make_params", sorted(unknown), list(values) + ["world"])
    for n, v in overrides.items():  # types first: jnp.asarray would take "0.1", True or None
        if n == "trigger_mask":
            if np.asarray(v).dtype.kind not in "biu":
                raise ConfigError(f"SimParams.trigger_mask = {v!r} must be booleans, one per sonar")
        else:
            check_real(f"SimParams.{n}", v)
    values.update(overrides)
    if world is None:
        world = training_world(config.max_segments)
    if not isinstance(world, World):
        raise ConfigError(f"make_params: world must be a sim.World, got {type(world).__name__}")
    # the values as given (float64: -1e-300 is negative) and as the program sees them (float32:
    # that value becomes -0.0 and 1e39 becomes inf)
    for np_, dtype in ((np, np.float64), (jnp, jnp.float32)):
        p = SimParams(
            **{
                n: np_.asarray(v, bool if n == "trigger_mask" else dtype) for n, v in values.items()
            },
            world=world,
        )
        validate_params(p, config)
    return p


def _ring_mounts(k):
    a = 2 * np.pi * np.arange(k) / k
    return np.stack([0.375 * np.cos(a), 0.375 * np.sin(a), a], axis=1).astype(np.float32)


# (lo, hi, lo_open, hi_open) of every scalar field, in the order they are checked; the
# experiment's configuration takes its ranges from here. trigger_dist's upper bound is x_max.
PARAM_RANGES = {
    "dt": (0.0, 10.0, True, False),
    "v_max": (0.0, 5.0, False, False),
    "v_min": (-5.0, 0.0, False, False),
    "omega_max": (0.0, 20.0, False, False),
    "acc_v": (0.0, None, True, False),
    "acc_omega": (0.0, None, True, False),
    "half_length": (0.0, 5.0, False, False),
    "half_width": (0.0, 5.0, False, False),
    "radius": (0.0, 5.0, False, False),
    "cone_width": (0.0, 2.0944, False, False),
    "noise": (0.0, 1.0, False, False),
    "x_min": (0.0, None, False, False),
    "x_max": (0.0, 100.0, True, False),
    "trigger_dist": (0.0, None, False, False),
    "free_dist": (0.0, None, False, False),
    "orient_margin": (0.0, 1.0, False, False),
    "heading_jitter": (0.0, 3.1416, False, False),
    "reward_collision": (-1e6, 0.0, False, False),
    "reward_progress": (0.0, 1e4, False, False),
    "reward_final_adds": (0.0, 1.0, False, False),
}


def validate_params(p: SimParams, config: SimConfig) -> None:
    """Check every traced value (scalars or arrays) outside ``jit``."""
    for name, (lo, hi, lo_open, hi_open) in PARAM_RANGES.items():
        if name != "trigger_dist":
            bounds = dict(lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open)
            check_real(f"SimParams.{name}", getattr(p, name), **bounds)
        elif np.any(np.asarray(p.x_min) >= np.asarray(p.x_max)):
            raise ConfigError(f"SimParams.x_min = {p.x_min} is out of range: must be < x_max")
        else:
            check_real("SimParams.trigger_dist", p.trigger_dist, lo=0.0, hi=float(np.max(p.x_max)))
    check_real("SimParams.psi_weights", p.psi_weights, lo=0.0)
    c = np.asarray(p.psi_weights)
    if c.shape[-1:] != (config.n_sonars,) or np.any(c < 0) or np.any(c.sum(-1) <= 0):
        raise ConfigError(
            f"SimParams.psi_weights = {c.tolist()} is not allowed: n_sonars = {config.n_sonars} "
            "weights >= 0 (eq. 18's c_i) with a positive sum"
        )
    m = np.asarray(p.mounts)
    if m.shape[-2:] != (config.n_sonars, 3) or not np.all(np.isfinite(m)):
        raise ConfigError(
            f"SimParams.mounts has shape {m.shape}: expected finite (n_sonars={config.n_sonars}, 3)"
        )
    if np.asarray(p.trigger_mask).shape[-1:] != (config.n_sonars,):
        raise ConfigError(f"SimParams.trigger_mask must have n_sonars = {config.n_sonars} entries")
    if p.world.walls.shape[-3] != config.max_segments:
        raise ConfigError(
            f"SimParams.world has {p.world.walls.shape[-3]} segment slots: expected "
            f"SimConfig.max_segments = {config.max_segments}"
        )
    # No tunnelling: in one sub-step no point of the footprint may move further than half the
    # footprint's thinnest extent, so a zero-thickness wall cannot be crossed unseen.
    h = np.asarray(p.dt) / config.n_substeps
    rc = np.hypot(np.asarray(p.half_length), np.asarray(p.half_width)) + np.asarray(p.radius)
    step = (
        np.maximum(np.asarray(p.v_max), -np.asarray(p.v_min)) + np.asarray(p.omega_max) * rc
    ) * h
    thin = np.minimum(np.asarray(p.half_length), np.asarray(p.half_width)) + np.asarray(p.radius)
    if np.any(thin <= 0.0):
        raise ConfigError("SimParams footprint is empty: half sizes + radius must be > 0")
    if np.any(step > thin):
        raise ConfigError(
            f"SimConfig.n_substeps = {config.n_substeps} is too small: a footprint point moves "
            f"{float(np.max(step)):.3f} m per sub-step, must be <= {float(np.min(thin)):.3f} m "
            "(raise n_substeps or lower v_max/omega_max)"
        )
    if config.cull_slots:
        from .culling import check_cull_slots

        check_cull_slots(p, config)
