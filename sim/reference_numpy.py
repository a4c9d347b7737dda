"""A straightforward NumPy implementation of one simulated Labmate (reference and baseline).

Same model as :mod:`sim.labmate` written as plain Python loops over sub-steps, back-up
candidates and headings, vectorized over wall segments (and sonars), in float64. Used by the
tests as an independent re-implementation and by ``experiments/bench/sim.py`` as the NumPy baseline.
"""

from __future__ import annotations

import math

import numpy as np


def _cross(u, v):
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def point_seg(p, a, b):
    ab = b - a
    t = np.clip(np.sum((p - a) * ab, -1) / np.maximum(np.sum(ab * ab, -1), 1e-12), 0.0, 1.0)
    return np.linalg.norm(p - a - t[..., None] * ab, axis=-1)


def ray_seg(p, ang, a, b):
    """Ray-cast distances; ``p [..., 2]`` and ``ang [...]`` broadcast against ``a, b [S, 2]``."""
    u = np.stack([np.cos(ang), np.sin(ang)], -1)
    ab = b - a
    ap = a - p
    den = _cross(u, ab)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = _cross(ap, ab) / den
        t = _cross(ap, u) / den
    hit = (np.abs(den) > 1e-12) & (s >= 0) & (t >= 0) & (t <= 1)
    return np.where(hit, s, np.inf)


def _clip(lo, hi, c0, c1):
    with np.errstate(divide="ignore", invalid="ignore"):
        root = -c0 / c1
    lo = np.where(c1 > 0, np.maximum(lo, root), lo)
    hi = np.where(c1 < 0, np.minimum(hi, root), hi)
    return lo, np.where((c1 == 0) & (c0 < 0), -1.0, hi)


def wedge_seg(p, ang, half, a, b):
    """Minimum distance from apex ``p`` to each segment's part inside the wedge: clip the
    segment to the wedge's half-planes, then point-to-sub-segment. ``p [..., 2]``,
    ``ang [...]`` broadcast against the segments ``a, b [S, 2]`` (e.g. ``p[:, None]``)."""
    ang = np.asarray(ang, np.float64)[..., None]
    dl = np.concatenate([np.cos(ang + half), np.sin(ang + half)], -1)
    dr = np.concatenate([np.cos(ang - half), np.sin(ang - half)], -1)
    d = np.concatenate([np.cos(ang), np.sin(ang)], -1)
    ab = b - a
    w0 = a - p
    shape = np.broadcast_shapes(w0.shape[:-1], d.shape[:-1])
    lo, hi = np.zeros(shape), np.ones(shape)
    lo, hi = _clip(lo, hi, -_cross(dl, w0), -_cross(dl, ab))
    lo, hi = _clip(lo, hi, _cross(dr, w0), _cross(dr, ab))
    lo, hi = _clip(lo, hi, np.sum(w0 * d, -1), np.sum(ab * d, -1))
    t = np.clip(-np.sum(w0 * ab, -1) / np.maximum(np.sum(ab * ab, -1), 1e-12), lo, hi)
    dist = np.linalg.norm(w0 + t[..., None] * ab, axis=-1)
    out = np.where(lo <= hi, dist, np.inf)
    return np.minimum(out, ray_seg(p, ang[..., 0], a, b))


def box_seg(hx, hy, a, b):
    """Box-segment distance; intersection by parametric slab clipping (the JAX version uses
    a separating-axis test, so the two are independent)."""
    ab = b - a
    lo = np.zeros(len(a))
    hi = np.ones(len(a))
    for c0, c1 in (
        (hx - a[:, 0], -ab[:, 0]),
        (hx + a[:, 0], ab[:, 0]),
        (hy - a[:, 1], -ab[:, 1]),
        (hy + a[:, 1], ab[:, 1]),
    ):
        lo, hi = _clip(lo, hi, c0, c1)
    h = np.array([hx, hy])
    d = np.full(len(a), np.inf)
    for sx, sy in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
        d = np.minimum(d, point_seg(np.array([sx * hx, sy * hy]), a, b))
    for q in (a, b):
        d = np.minimum(d, np.linalg.norm(np.maximum(np.abs(q) - h, 0.0), axis=-1))
    return np.where(lo <= hi, 0.0, d)


def wrap(x):
    return (x + math.pi) % (2 * math.pi) - math.pi


class NumpyLabmate:
    """One robot; ``params``/``config`` are a :class:`sim.SimParams` / :class:`sim.SimConfig`."""

    def __init__(self, params, config, seed=0):
        f = lambda x: float(np.asarray(x))  # noqa: E731
        self.p = {
            k: f(getattr(params, k))
            for k in (
                "dt",
                "v_min",
                "v_max",
                "omega_max",
                "acc_v",
                "acc_omega",
                "half_length",
                "half_width",
                "radius",
                "cone_width",
                "noise",
                "x_min",
                "x_max",
                "trigger_dist",
                "free_dist",
                "orient_margin",
                "reward_collision",
                "reward_progress",
                "reward_final_adds",
            )
        }
        self.psi_weights = np.asarray(params.psi_weights, np.float64)
        self.mounts = np.asarray(params.mounts, np.float64)
        self.trig = np.asarray(params.trigger_mask, bool)
        w = params.world
        segs = np.asarray(w.walls, np.float64)[np.asarray(w.valid)]
        self.a, self.b = segs[:, 0], segs[:, 1]
        self.cfg = config
        self.rng = np.random.default_rng(seed)
        self.pose = np.asarray(w.start, np.float64).copy()
        self.vel = np.zeros(2)
        self.t = 0

    def to_frame(self, pose, pts):
        c, s = math.cos(pose[2]), math.sin(pose[2])
        w = pts - pose[:2]
        return np.stack([c * w[:, 0] + s * w[:, 1], -s * w[:, 0] + c * w[:, 1]], -1)

    def clearance(self, pose, offset=0.0, extra=0.0):
        p = self.p
        sh = np.array([offset, 0.0])
        aa, bb = self.to_frame(pose, self.a) - sh, self.to_frame(pose, self.b) - sh
        return np.min(box_seg(p["half_length"] + extra, p["half_width"], aa, bb)) - p["radius"]

    def distances(self, pose):
        """All sonars at once: wedges ``[K, S]`` -> minimum over segments."""
        c, s = math.cos(pose[2]), math.sin(pose[2])
        m = self.mounts
        q = np.stack([pose[0] + c * m[:, 0] - s * m[:, 1], pose[1] + s * m[:, 0] + c * m[:, 1]], -1)
        d = wedge_seg(
            q[:, None, :], pose[2] + m[:, 2, None], 0.5 * self.p["cone_width"], self.a, self.b
        )
        return np.min(d, axis=1)

    def readings(self, true):
        p = self.p
        noisy = np.clip(
            true * (1 + p["noise"] * self.rng.standard_normal(true.shape)), p["x_min"], p["x_max"]
        )
        return np.where(true >= p["x_max"], p["x_max"], noisy)

    def psi(self, readings) -> float:
        """Eqs. 17-18 as a loop: Ψ(s) = Σ c_i φ(s_i)/Σ c_i, φ(x) = sqrt((x − x_min)/(x_max −
        x_min)) clipped to [0, 1], c = ``psi_weights``."""
        num = den = 0.0
        for c, x in zip(self.psi_weights, readings):
            z = min(max((x - self.p["x_min"]) / (self.p["x_max"] - self.p["x_min"]), 0.0), 1.0)
            num += c * math.sqrt(z)
            den += c
        return num / den

    def reward(self, prev_readings, readings, collision: bool, distance: float = 0.0) -> float:
        """The environment's reward: Ψ(s_t) − Ψ(s_{t−1}), ``reward_collision`` at a collision
        (plus ``reward_final_adds`` times the difference), plus ``reward_progress`` per metre
        driven."""
        d = self.psi(readings) - self.psi(prev_readings)
        if collision:
            r = self.p["reward_collision"] + self.p["reward_final_adds"] * d
        else:
            r = d
        return r + self.p["reward_progress"] * distance

    def step(self, action):
        p = self.p
        n = self.cfg.n_substeps
        h = p["dt"] / n
        cv = min(max(action[0], p["v_min"]), p["v_max"])
        cw = min(max(action[1], -p["omega_max"]), p["omega_max"])
        v, w = self.vel
        bumped, dist = False, 0.0
        for _ in range(n):
            v1 = v + min(max(cv - v, -p["acc_v"] * h), p["acc_v"] * h)
            w1 = w + min(max(cw - w, -p["acc_omega"] * h), p["acc_omega"] * h)
            th = self.pose[2]
            if abs(w1) > 1e-9:
                new = self.pose + np.array(
                    [
                        v1 / w1 * (math.sin(th + w1 * h) - math.sin(th)),
                        -v1 / w1 * (math.cos(th + w1 * h) - math.cos(th)),
                        w1 * h,
                    ]
                )
            else:
                new = self.pose + np.array([v1 * h * math.cos(th), v1 * h * math.sin(th), 0.0])
            if self.clearance(new) <= 0.0:
                bumped, v, w = True, 0.0, 0.0
                break
            self.pose, v, w = new, v1, w1
            dist += abs(v1) * h
        self.vel = np.array([v, w])
        true = self.distances(self.pose)
        obs = self.readings(true)
        collision = bumped or bool(np.any(self.trig & (true < p["trigger_dist"])))
        self.t += 1
        timeout = (not collision) and self.t >= self.cfg.max_trial_steps
        if collision or timeout:
            self.orient(collision)
            obs = self.readings(self.distances(self.pose))
        return obs, collision, timeout, dist

    def orient(self, collided):
        p = self.p
        th = self.pose[2]
        u = np.array([math.cos(th), math.sin(th)])
        rc = math.hypot(p["half_length"], p["half_width"]) + p["radius"]
        pivot = None
        for bk in self.cfg.orient_backups:
            c = self.pose[:2] - bk * u
            if (
                self.clearance(self.pose, -0.5 * bk, 0.5 * abs(bk)) > 0
                and np.min(point_seg(c, self.a, self.b)) >= rc + p["orient_margin"]
            ):
                pivot = c
                break
        self.vel = np.zeros(2)
        self.t = 0
        if pivot is None:
            return False
        if not collided:
            turn = self.rng.uniform(-math.pi, math.pi)
        else:
            nb = self.cfg.orient_bins
            delta = 2 * math.pi / nb
            prof = np.min(
                wedge_seg(
                    pivot, th + delta * np.arange(nb)[:, None], 0.5 * delta + 1e-4, self.a, self.b
                ),
                axis=1,
            )
            best, best_score = 0.0, -np.inf
            half = 0.5 * p["cone_width"]
            for k in range(nb):
                opening = np.inf
                for i, (mx, my, ma) in enumerate(self.mounts):
                    if not self.trig[i]:
                        continue
                    rm = math.hypot(mx, my)
                    off = wrap((math.atan2(my, mx) if rm > 1e-6 else ma) - ma)
                    lo, hi = ma + min(off, -half), ma + max(off, half)
                    mid, hw = 0.5 * (lo + hi), 0.5 * (hi - lo)
                    for j in range(nb):
                        if abs(wrap((j - k) * delta - mid)) <= 0.5 * delta + hw + 1e-4:
                            opening = min(opening, prof[j] - rm)
                opening = min(opening, p["x_max"])
                turn_k = wrap(k * delta)
                score = 10 - abs(turn_k) if opening >= p["free_dist"] else opening - 10
                if score > best_score:
                    best, best_score = turn_k, score
            turn = best
        self.pose = np.array([pivot[0], pivot[1], wrap(th + turn)])
        return True
