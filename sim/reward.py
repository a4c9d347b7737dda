"""The environment's reward: the paper's reinforcement (eqs. 17-18) and ``r_final``.

The Labmate environment owns its reward; the experiment, the NumPy reference of the training
loop and outside clients (e.g. the gymnax client, :mod:`sim.gymnax_env`) all use this one
definition. Its weights are traced fields of :class:`sim.SimParams`, so a sweep can vary them:

* ``psi_weights`` (``c_i`` of eq. 18, one per sonar; 1 for the four front sonars 0-3,
  0 otherwise, as in the paper);
* ``reward_collision`` (``r_final``, the reinforcement when a collision ends the trial; -100).

Eq. 17: ``φ(x) = sqrt((x − x_min)/(x_max − x_min))`` (clipped to [0, 1]).
Eq. 18: ``Ψ(s) = Σ c_i φ(s_i) / Σ c_i``.
Reinforcement: ``r(t) = Ψ(s_t) − Ψ(s_{t−1})``, or ``r_final`` when the step collided.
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


def from_potentials(prev_psi, psi_now, collision, params):
    """The reinforcement from the potentials ``Ψ(s_{t−1})`` and ``Ψ(s_t)``: their difference,
    or ``params.reward_collision`` when the step collided. A caller that keeps ``Ψ`` of the
    current readings (as the experiment's loop does) computes each ``Ψ`` once."""
    return jnp.where(collision, params.reward_collision, psi_now - prev_psi)


def reinforcement(prev_readings, readings, collision, params):
    """``r(t) = Ψ(s_t) − Ψ(s_{t−1})`` (eqs. 17-18), ``params.reward_collision`` at a collision."""
    return from_potentials(psi(prev_readings, params), psi(readings, params), collision, params)


def paper_reward(state, action, next_state, info, params):
    """The environment's default reward hook (:class:`sim.LabmateEnv`): :func:`reinforcement`
    from the readings before the step to the terminal readings of the step."""
    return reinforcement(state.readings, info["terminal_obs"], info["collision"], params)


def zero_reward(state, action, next_state, info, params):
    """A reward hook that always returns 0 (for clients that compute their own)."""
    return jnp.zeros((), jnp.float32)
