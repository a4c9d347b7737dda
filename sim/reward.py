"""The environment's reward: the paper's reinforcement (eqs. 17-18) and ``r_final``.

The Labmate environment owns its reward; the experiment, the NumPy reference of the training
loop and outside clients (e.g. the gymnax client, :mod:`sim.gymnax_env`) all use this one
definition. Its weights are traced fields of :class:`sim.SimParams`, so a sweep can vary them:

* ``psi_weights`` (``c_i`` of eq. 18, one per sonar; 1 for the four front sonars 0-3,
  0 otherwise, as in the paper);
* ``reward_collision`` (``r_final``, the reinforcement when a collision ends the trial; -100);
* ``reward_final_adds`` (a variant, 0 by default): on the step that collides, the reinforcement
  is ``r_final + a · (Ψ(s_t) − Ψ(s_{t−1}))``. **[decision]** The paper gives ``r_final`` "when the
  robot comes closer than 20 cm" without saying whether it replaces the step's ``Ψ`` difference
  or adds to it; we read it as replacing (``a = 0``), and ``a = 1`` adds it (an ablation);
* ``reward_progress`` (a named variant, **not the paper's**: reinforcement per metre driven in
  the step, 0 by default). The paper's return telescopes to at most ``1 − Ψ(s_t)``, which
  standing still in open space maximises (docs/design.md §10); ``w`` per metre makes driving pay: at
  ``w = 5`` one collision costs what 20 m earn, so it breaks even at 5 collisions per 100 m.

Eq. 17: ``φ(x) = sqrt((x − x_min)/(x_max − x_min))`` (clipped to [0, 1]).
Eq. 18: ``Ψ(s) = Σ c_i φ(s_i) / Σ c_i``.
Reinforcement: ``r(t) = Ψ(s_t) − Ψ(s_{t−1})``, or ``r_final`` when the step collided (plus
``reward_final_adds`` times the difference); plus
``reward_progress × d_t`` for the distance ``d_t`` driven in the step **[decision]** (on every
step, the colliding one included: the metres were driven).
"""

from __future__ import annotations

import jax.numpy as jnp


def phi(readings, params):
    """Eq. (17): ``φ(x) = sqrt((x − x_min)/(x_max − x_min))``, clipped to ``[0, 1]``."""
    return jnp.sqrt(jnp.clip((readings - params.x_min) / (params.x_max - params.x_min), 0.0, 1.0))


def psi(readings, params):
    """Eq. (18): ``Ψ(s) = Σ c_i φ(s_i) / Σ c_i`` with ``c = params.psi_weights``."""
    c = params.psi_weights
    return jnp.sum(c * phi(readings, params)) / jnp.sum(c)


def from_potentials(prev_psi, psi_now, collision, params, distance=0.0):
    """The reinforcement from the potentials ``Ψ(s_{t−1})`` and ``Ψ(s_t)``: their difference,
    or ``params.reward_collision`` when the step collided (plus ``params.reward_final_adds``
    times the difference: 0 replaces it, 1 adds to it); plus ``params.reward_progress`` per
    metre of ``distance`` driven in the step. A caller that keeps ``Ψ`` of the current
    readings (as the experiment's loop does) computes each ``Ψ`` once."""
    d = psi_now - prev_psi
    r = jnp.where(collision, params.reward_collision + params.reward_final_adds * d, d)
    return r + params.reward_progress * distance


def reinforcement(prev_readings, readings, collision, params, distance=0.0):
    """``r(t) = Ψ(s_t) − Ψ(s_{t−1})`` (eqs. 17-18), ``params.reward_collision`` at a collision,
    plus ``params.reward_progress × distance`` (0 in the paper's reward)."""
    return from_potentials(
        psi(prev_readings, params), psi(readings, params), collision, params, distance
    )


def paper_reward(state, action, next_state, info, params):
    """The environment's default reward hook (:class:`sim.LabmateEnv`): :func:`reinforcement`
    from the readings before the step to the terminal readings of the step (with the step's
    distance, which counts only when ``reward_progress`` is set)."""
    return reinforcement(
        state.readings, info["terminal_obs"], info["collision"], params, info["distance"]
    )


def zero_reward(state, action, next_state, info, params):
    """A reward hook that always returns 0 (for clients that compute their own)."""
    return jnp.zeros((), jnp.float32)
