"""The whole training step of the experiment, one seed, in plain NumPy (the benchmark's
baseline): the loop-based controller step of :mod:`dcsjax.reference_numpy` and the NumPy
simulator of :mod:`sim.reference_numpy` (whose reward is the environment's, eqs. 17-18)."""

from __future__ import annotations

import time

import numpy as np

from dcsjax.reference_numpy import agent_to_numpy, controller_step, params_to_numpy
from experiments.avoidance.build import build_params, controller, initial_agent
from experiments.avoidance.config import resolve_config
from sim import SimConfig
from sim.reference_numpy import NumpyLabmate, wrap


def numpy_training_loop(
    n_steps: int,
    seed: int,
    params: dict | None = None,
    n_max: int = 100,
    kohonen_mode: str = "modulated",
    sim_config=None,
) -> dict:
    """``n_steps`` iterations of the avoidance experiment's loop for one seed, in plain NumPy.

    One iteration does the work of one iteration of ``experiments.avoidance.program.Program.steps``:
    the controller step (:func:`controller_step`: forward, readout, TD error, actor/critic,
    resource, divergence check, Hebbian, Kohonen, insertion, action draw), the per-trial
    metrics (accumulated, written once per trial), then the simulator
    (:class:`sim.reference_numpy.NumpyLabmate`: drive + sonars + trial end, or, when the trial
    ended at ``s_t``, its orientation behaviour), and the reinforcement of eqs. 17-18
    (−100 at a collision). It does not reproduce the JAX run (other random streams).

    Documented simplifications **[decision]**: learning never stops (the JAX program stops
    learning once a seed has its ``trials``); the start pose is the world's start with the
    reset's random heading; ``NumpyLabmate``'s orientation behaviour lacks the JAX fallback
    to a tight pivot (it matters only for a robot flush against a wall); a trial end costs one
    extra sonar cast (``NumpyLabmate.step`` re-reads the sonars after its orientation hook,
    which is deferred here to the next iteration as in the JAX loop); the sonars and the
    footprint see only the world's valid wall segments (the JAX arrays are padded to
    ``max_segments`` and masked).

    Args: ``params``: the dict of :func:`experiments.avoidance.build.build_params` (default: that
    of the experiment's default config); ``n_max``,
    ``kohonen_mode``: the controller's static choices; ``sim_config``: a
    :class:`sim.SimConfig` (default ``SimConfig(max_segments=64)``).

    Returns ``{steps, seconds, steps_per_s, seconds_controller, seconds_sim, trials,
    collisions, units, diverged}``; ``seconds`` is the loop alone (no setup).
    """
    if params is None:
        params = build_params(resolve_config())
    cfg = sim_config or SimConfig(max_segments=64)
    p_sim = params["sim_train"]
    p = params_to_numpy(params["agent"])

    class _Robot(NumpyLabmate):
        """The orientation behaviour deferred to the next iteration, as in the JAX loop."""

        pending = False

        def orient(self, collided):
            self.pending = collided
            return True

        def finish_trial(self):
            return NumpyLabmate.orient(self, self.pending)

    robot = _Robot(p_sim, cfg, seed=seed)
    rng = np.random.default_rng(seed + 1)
    jitter = float(np.asarray(p_sim.heading_jitter))
    robot.pose[2] = wrap(robot.pose[2] + rng.uniform(-1.0, 1.0) * jitter)
    ctl = controller(n_max, kohonen_mode, cfg)
    agent = agent_to_numpy(initial_agent(ctl, params))  # eq. 16, built by the experiment

    obs = robot.readings(robot.distances(robot.pose))
    reward, done, terminal = 0.0, False, False
    acc = dict.fromkeys(("steps", "reinf", "td2", "tdn", "dist", "speed", "sv", "sw", "coll"), 0.0)
    records: list[dict] = []
    t_ctl = t_sim = 0.0
    t0 = time.perf_counter()
    for _ in range(n_steps):
        ta = time.perf_counter()
        # 1. the agent sees s_t and r(t), learns from δ(t), draws u_t
        had_prev = agent["prev_valid"]
        agent, u, info = controller_step(
            agent, obs, reward, done, terminal, p, True, rng.standard_normal(2), kohonen_mode
        )
        tb = time.perf_counter()
        if had_prev:
            acc["td2"] += info["td_error"] ** 2
            acc["tdn"] += 1.0
        # 2. a trial that ended at s_t is recorded now
        if done:
            steps = max(acc["steps"], 1.0)
            records.append(
                {
                    "collided": acc["coll"],
                    "steps": acc["steps"],
                    "reinforcement": acc["reinf"],
                    "td_error": acc["td2"] / max(acc["tdn"], 1.0),
                    "units": info["units"],
                    "distance": acc["dist"],
                    "speed": acc["speed"] / steps,
                    "sigma_v": acc["sv"] / steps,
                    "sigma_w": acc["sw"] / steps,
                }
            )
            acc = dict.fromkeys(acc, 0.0)
        # 3. the simulator: orientation behaviour (done) or drive
        tc = time.perf_counter()
        if done:
            robot.finish_trial()
            obs = robot.readings(robot.distances(robot.pose))
            collision, new_done, dist = False, False, 0.0
        else:
            prev_obs = obs
            obs, collision, timeout, dist = robot.step(u)  # clipped there (execution only)
            new_done = collision or timeout
        # the environment's reward (eqs. 17-18, r_final) as the NumPy simulator computes it
        r = 0.0 if done else robot.reward(prev_obs, obs, collision, dist)
        td = time.perf_counter()
        if not done:
            acc["steps"] += 1.0
            acc["reinf"] += r
            acc["dist"] += dist
            acc["speed"] += robot.vel[0]
            acc["sv"] += info["sigma"][0]
            acc["sw"] += info["sigma"][1]
        acc["coll"] = float(collision)
        reward, terminal, done = r, collision, new_done
        t_ctl += tb - ta
        t_sim += td - tc
    seconds = time.perf_counter() - t0
    return {
        "steps": n_steps,
        "seconds": seconds,
        "steps_per_s": n_steps / seconds if seconds > 0 else float("inf"),
        "seconds_controller": t_ctl,
        "seconds_sim": t_sim,
        "trials": len(records),
        "collisions": int(sum(r_["collided"] for r_ in records)),
        "units": int(agent["active"].sum()),
        "diverged": agent["diverged"],
    }
