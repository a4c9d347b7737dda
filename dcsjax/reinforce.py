"""REINFORCE controller and adaptive critic integrated in one DCS (paper §3, docs/design.md §4).

Each unit ``j`` of the network carries a prototypical action ``μ_j``, a certainty ``σ_j`` and
a value ``V_j`` (output leaves ``mu``, ``sigma``, ``value``). For a stimulus ``s``:

* activations ``a`` (eq. 8) over the bmu's neighbourhood;
* ``μ = Σ a_j μ_j``, ``σ = Σ a_j σ_j``, ``V = Σ a_j V_j`` (eq. 9);
* the action is drawn ``u ~ N(μ, diag σ²)`` (eq. 10); clipping to the actuator limits is the
  environment's business (execution only).

Learning, at time ``t`` (with the **time alignment** made explicit): the reinforcement
``r(t)`` that arrives together with ``s_t`` judges the action ``u_{t−1}`` taken at ``s_{t−1}``.

* TD error ``δ(t) = r(t) − b(t)`` with ``b(t) = V(s_{t−1}) − γ V(s_t)``, i.e.
  ``δ = r(t) + γ V(s_t) − V(s_{t−1})``; ``V(s_t) = 0`` when ``s_t`` is terminal (a collision).
  A trial cut by the time limit is not terminal: it bootstraps on ``V(s_t)``.
* Critic, TD(λ) with eligibility traces (eq. 11): ``ΔV_j = β·δ(t)·e_j(t−1)``,
  ``e_j(t−1) = Σ_{τ≤t−1} (γλ)^{t−1−τ} a_j(τ)`` kept recursively; λ = 1 is the paper's TD(1).
  The trace runs up to ``s_{t−1}``, the state whose value ``δ(t)`` corrects **[decision]**.
* Actor, REINFORCE (eqs. 12–14), with ``u, μ, σ, a`` those of step ``t−1``:
  ``Δμ_ij = β_μ·δ·(u_i − μ_i)/σ_i²·a_j``, ``Δσ_ij = β_σ·δ·((u_i − μ_i)² − σ_i²)/σ_i³·a_j``.
  The paper prints ``β_μ`` in both; we use a separate ``β_σ`` and keep ``σ_j ≥ σ_min > 0``
  **[decision]**. The eligibilities are exactly ``∂ ln g(u; μ, σ)/∂μ_ij`` and ``∂/∂σ_ij``
  (tested against ``jax.grad``).
* All three go through one ``optax`` transformation (SGD by default) as gradients of the
  negated objective; each leaf's update is scaled by its traced rate (β, β_μ, β_σ).
* Resource of the unit that was bmu at ``s_{t−1}`` += ``δ²`` (the squared TD error, §3.2;
  charged to the state δ judges **[decision]**);
  Hebbian (eq. 4) and error-modulated Kohonen (eq. 15) at ``s_t``; error-driven insertion every
  ``insert_interval`` steps and distance-driven insertion at ``s_t`` (outputs continuous), up to
  ``n_max`` units.
* Divergence: non-finite values, ``|V_j|`` above ``value_bound`` or ``σ_j`` above ``sigma_max``
  flag the agent as diverged (with the step it happened); its updates stop. Under ``vmap`` other
  agents are unaffected.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import chex
import jax
import jax.numpy as jnp
import numpy as np
import optax

from dcsjax import network as net
from dcsjax.fuzzy import FuzzyRule, rules_to_network
from dcsjax.validation import ConfigError, check_choice, check_int

LEAVES = ("mu", "sigma", "value")


@chex.dataclass(frozen=True)
class ReinforceParams:
    """Traced hyper-parameters of the controller (names after the paper's symbols).

    Fields: ``dcs`` (:class:`~dcsjax.network.DCSParams`), ``beta`` (critic rate, eq. 11),
    ``beta_mu`` / ``beta_sigma`` (actor rates, eq. 14), ``gamma`` (discount, [0, 1]),
    ``lambda_`` (trace decay, [0, 1]; 1 = TD(1) as in the paper), ``sigma_min`` (> 0, floor of
    every ``σ_j``), ``sigma_max`` (divergence bound on ``σ_j``), ``value_bound`` (divergence
    bound on ``|V_j|``), ``insert_interval`` (>= 1 steps between error-driven insertions),
    ``eq14_as_printed`` (in [0, 1]; 0: σ learns at ``beta_sigma`` **[decision]**; 1: at
    ``beta_mu``, as eq. 14 prints it; values between blend the two rates: a named variant,
    sweepable without recompiling).
    """

    # [decision] the defaults are those of the paper's experiment (the Labmate controller,
    # experiments.avoidance takes them from here): one place for them
    dcs: net.DCSParams
    beta: Any = 0.02
    beta_mu: Any = 1e-4
    beta_sigma: Any = 1e-5
    gamma: Any = 0.9
    lambda_: Any = 1.0
    sigma_min: Any = 0.02
    sigma_max: Any = 5.0
    value_bound: Any = 1e4
    insert_interval: Any = 200.0
    eq14_as_printed: Any = 0.0

    _RANGES = {
        "beta": (0.0, None, False, False),
        "beta_mu": (0.0, None, False, False),
        "beta_sigma": (0.0, None, False, False),
        "gamma": (0.0, 1.0, False, False),
        "lambda_": (0.0, 1.0, False, False),
        "sigma_min": (0.0, None, True, False),
        "sigma_max": (0.0, None, True, False),
        "value_bound": (0.0, None, True, False),
        "insert_interval": (1.0, None, False, False),
        "eq14_as_printed": (0.0, 1.0, False, False),
    }

    @classmethod
    def create(cls, dcs: net.DCSParams | None = None, **values) -> ReinforceParams:
        """Validate (outside jit) and convert to float32 arrays."""
        return net.create_learner_params(cls, "ReinforceParams", dcs, values)._check_sigma()

    def validate_and_convert(self) -> ReinforceParams:
        return net.validate_learner_params(self, "ReinforceParams")._check_sigma()

    def _check_sigma(self) -> ReinforceParams:
        if np.any(np.asarray(self.sigma_max) <= np.asarray(self.sigma_min)):
            raise ConfigError("ReinforceParams.sigma_max must be > sigma_min")
        return self


@chex.dataclass(frozen=True)
class AgentState:
    """Everything one agent carries between steps.

    ``prev_*`` describe step ``t−1`` (activations, action, μ, σ, value, bmu) and are used when
    ``prev_valid`` (a previous action exists in this trial). ``trace`` is ``e(t−1)``.
    """

    net: net.DCSState
    opt_state: Any
    trace: jax.Array
    prev_act: jax.Array
    prev_u: jax.Array
    prev_mu: jax.Array
    prev_sigma: jax.Array
    prev_value: jax.Array
    prev_bmu: jax.Array
    prev_valid: jax.Array
    step: jax.Array
    diverged: jax.Array
    diverged_at: jax.Array  # step at which divergence was flagged, -1 if never


class GrowRequest(NamedTuple):
    """What the growth phase of a step needs (see :meth:`ReinforceDCS.step` with
    ``grow=False`` and :meth:`ReinforceDCS.grow_where`)."""

    obs: jax.Array  # s_t, the distance-driven candidate
    fwd: net.Forward  # the forward pass at s_t, before this step's updates
    accept: jax.Array  # the step's updates were accepted (learning, not diverged)
    try_err: jax.Array  # an error-driven insertion is due this step


class StepInfo(NamedTuple):
    td_error: jax.Array  # δ(t) (0 when there was no previous action)
    value: jax.Array  # V(s_t) as computed before the update
    mu: jax.Array
    sigma: jax.Array
    inserted: jax.Array  # a unit was inserted this step
    units: jax.Array


def eligibilities(u, mu, sigma, act):
    """Characteristic eligibilities of eq. (13): ``(u−μ)/σ²·a_j`` and
    ``((u−μ)² − σ²)/σ³·a_j`` as ``[N, A]`` arrays."""
    z = u - mu
    e_mu = (z / sigma**2)[None, :] * act[:, None]
    e_sigma = ((z**2 - sigma**2) / sigma**3)[None, :] * act[:, None]
    return e_mu, e_sigma


def prior_rule(
    dim: int, free_reading: float, v0: float, sigma_v0: float, sigma_w0: float
) -> FuzzyRule:
    """The paper's single initial rule (eq. 16): all sensors read free space → drive forward at
    ``v0`` without turning, with small certainties. The paper writes "≈ 5000" but uses a 2 m
    sonar timeout; the center is the configured free-space reading **[decision]**."""
    return FuzzyRule(
        antecedent=[float(free_reading)] * dim,
        consequent={"mu": [v0, 0.0], "sigma": [sigma_v0, sigma_w0], "value": 0.0},
    )


@dataclasses.dataclass(frozen=True)
class ReinforceDCS:
    """The integrated controller (static part).

    Args:
      n_max: capacity (rules), default 100 as in the paper.
      obs_dim: stimulus dimension (8 sonars for the Labmate).
      action_dim: action dimension (2: forward velocity and turn rate).
      optimizer: ``optax`` transformation for the output updates (default ``optax.sgd(1.0)``;
        the applied update is scaled by β, β_μ, β_σ per leaf).
      kohonen: ``"modulated"`` (default, eq. 15 as the paper) or ``"plain"``.
      lateral: ``"dense"`` (default) or ``"lists"``, and ``max_degree``: the network's lateral
        storage (:class:`~dcsjax.network.DCSConfig`); without an overflow the two give the
        same trajectories, bit for bit.
    """

    n_max: int = 100
    obs_dim: int = 8
    action_dim: int = 2
    optimizer: Any = None
    kohonen: str = "modulated"
    lateral: str = "dense"
    max_degree: int = 16

    def __post_init__(self):
        check_int("ReinforceDCS.n_max", self.n_max, lo=1, hi=100_000)
        check_int("ReinforceDCS.obs_dim", self.obs_dim, lo=1, hi=100_000)
        check_int("ReinforceDCS.action_dim", self.action_dim, lo=1, hi=1000)
        check_choice("ReinforceDCS.kohonen", self.kohonen, net.KOHONEN_MODES)
        check_choice("ReinforceDCS.lateral", self.lateral, net.LATERAL_FORMS)
        check_int("ReinforceDCS.max_degree", self.max_degree, lo=2, hi=100_000)
        if self.optimizer is None:
            object.__setattr__(self, "optimizer", optax.sgd(1.0))

    @property
    def config(self) -> net.DCSConfig:
        a = self.action_dim
        return net.DCSConfig(
            n_max=self.n_max,
            dim=self.obs_dim,
            outputs={"mu": a, "sigma": a, "value": ()},
            lateral=self.lateral,
            max_degree=self.max_degree,
        )

    # ---- construction --------------------------------------------------------------------

    def init(self, rules=None, state: net.DCSState | None = None) -> AgentState:
        """A fresh agent from fuzzy ``rules`` (a list of :class:`FuzzyRule`, records or a
        :class:`RuleTable`; prior knowledge, e.g. :func:`prior_rule`), from a network
        ``state``, or empty."""
        if rules is not None and state is not None:
            raise ConfigError("ReinforceDCS.init: give rules or state, not both")
        if rules is not None:
            state = rules_to_network(self.config, rules, connect="all")
        if state is None:
            state = net.init(self.config)
        n, a = self.n_max, self.action_dim
        zeros_a = jnp.zeros((a,), jnp.float32)
        return AgentState(
            net=state,
            opt_state=self.optimizer.init(state.outputs),
            trace=jnp.zeros((n,), jnp.float32),
            prev_act=jnp.zeros((n,), jnp.float32),
            prev_u=zeros_a,
            prev_mu=zeros_a,
            prev_sigma=jnp.ones((a,), jnp.float32),
            prev_value=jnp.zeros((), jnp.float32),
            prev_bmu=jnp.zeros((), jnp.int32),
            prev_valid=jnp.zeros((), bool),
            step=jnp.zeros((), jnp.int32),
            diverged=jnp.zeros((), bool),
            diverged_at=jnp.full((), -1, jnp.int32),
        )

    def prior(self, free_reading, v0, sigma_v0, sigma_w0) -> AgentState:
        """A fresh agent holding the paper's single initial rule (eq. 16): all sensors at the
        free-space reading → drive forward at ``v0`` without turning, certainties
        ``(σ_v⁰, σ_ω⁰)``, value 0. Traceable (the arguments may be traced scalars, e.g. a
        sweep's ``v0``); the same rule as :func:`prior_rule` (its fuzzy form). The paper writes
        "≈ 5000" but uses a 2 m sonar time-out: the center is the configured free-space
        reading **[decision]**."""
        st = net.init(self.config)
        mu0 = jnp.zeros((self.action_dim,), jnp.float32).at[0].set(v0)
        sigma0 = jnp.full((self.action_dim,), sigma_w0, jnp.float32).at[0].set(sigma_v0)
        st = st.replace(
            centers=st.centers.at[0].set(jnp.full((self.obs_dim,), free_reading)),
            active=st.active.at[0].set(True),
            outputs={
                "mu": st.outputs["mu"].at[0].set(mu0),
                "sigma": st.outputs["sigma"].at[0].set(sigma0),
                "value": st.outputs["value"],
            },
        )
        return self.init(state=st)

    # ---- forward --------------------------------------------------------------------------

    def policy(self, state: AgentState, obs: jax.Array, params: ReinforceParams):
        """``(μ, σ, V, forward)`` at ``obs`` (eqs. 8, 9); σ floored at ``sigma_min``."""
        fwd = net.forward(state.net, obs, params.dcs)
        out = net.readout(state.net, fwd.act)
        sigma = jnp.maximum(out["sigma"], params.sigma_min)
        return out["mu"], sigma, out["value"], fwd

    # ---- one step --------------------------------------------------------------------------

    def step(
        self,
        key: jax.Array,
        state: AgentState,
        obs: jax.Array,
        reward: jax.Array,
        done: jax.Array,
        terminal: jax.Array,
        params: ReinforceParams,
        learn: bool | jax.Array = True,
        grow: bool = True,
    ):
        """Observe ``s_t`` and ``r(t)``, learn from ``δ(t)``, and draw ``u_t``.

        Args:
          obs: ``s_t``.
          reward: ``r(t)``, the reinforcement for the previous action (ignored when there was
            none in this trial).
          done: ``s_t`` ends the trial (collision or time limit): no action from it is learned
            from; the next call starts a new trial.
          terminal: ``s_t`` is terminal (collision): ``V(s_t) = 0`` in the TD error.
          learn: ``False`` freezes every update (evaluation).
          grow: (static) ``False`` leaves out the growth phase and also returns the
            :class:`GrowRequest` for it, so a batch can run the growth only for the agents that
            may insert (:meth:`grow_where`); ``step(grow=False)`` followed by :meth:`grow` is
            the same computation as ``step()``.

        Returns the new state, the action ``u_t`` (unclipped) and a :class:`StepInfo` (plus the
        :class:`GrowRequest` when ``grow=False``).
        """
        p = params
        obs = jnp.asarray(obs, jnp.float32)
        mu, sigma, value, fwd = self.policy(state, obs, p)
        n0 = state.net
        ok = jnp.logical_and(learn, ~state.diverged)
        has_prev = state.prev_valid

        # ---- critic and actor from δ(t) (eqs. 11–14), judging step t−1 ----
        v_next = jnp.where(terminal, 0.0, value)
        delta = jnp.where(has_prev, reward + p.gamma * v_next - state.prev_value, 0.0)
        e_mu, e_sigma = eligibilities(state.prev_u, state.prev_mu, state.prev_sigma, state.prev_act)
        # optax minimizes: hand it the negated ascent directions of the objective.
        grads = {"mu": -delta * e_mu, "sigma": -delta * e_sigma, "value": -delta * state.trace}
        upd, opt_state = self.optimizer.update(grads, state.opt_state, n0.outputs)
        # eq. 14 prints beta_mu for sigma too; we use beta_sigma unless eq14_as_printed
        beta_sigma = (1.0 - p.eq14_as_printed) * p.beta_sigma + p.eq14_as_printed * p.beta_mu
        rates = {"mu": p.beta_mu, "sigma": beta_sigma, "value": p.beta}
        outputs = {
            k: n0.outputs[k] + rates[k] * upd[k] * net.unit_mask(n0.active, upd[k]) for k in LEAVES
        }
        n1 = _floor_sigma(n0.replace(outputs=outputs), p.sigma_min)
        # ---- resource (squared TD error) at the unit that was bmu at s_{t−1} ----
        n1 = net.accumulate_resource(n1, state.prev_bmu, jnp.where(has_prev, delta**2, 0.0), p.dcs)
        # ---- divergence check before anything else changes: a bad update is dropped whole
        # and the agent frozen from here on (O(N·A) selects, the lateral matrix untouched) ----
        bad = _diverged(n1, p)
        newly = ok & bad
        accept = ok & ~bad
        keep = lambda a, b: jnp.where(accept, a, b)  # noqa: E731
        n1 = n1.replace(  # only these changed so far; lateral and active did not
            resource=keep(n1.resource, n0.resource),
            outputs=jax.tree.map(keep, n1.outputs, n0.outputs),
        )
        opt_state = jax.tree.map(keep, opt_state, state.opt_state)
        # ---- topology and centers at s_t (gated by `accept`) ----
        n1 = net.hebbian(n1, fwd, p.dcs, do=accept)
        n1 = net.kohonen(n1, obs, fwd, p.dcs, self.kohonen, do=accept)
        # ---- growth (below, or for only the agents that may insert: grow_where) ----
        try_err = accept & net.insertion_due(state.step, p.insert_interval)
        req = GrowRequest(obs, fwd, accept, try_err)
        new_net = n1
        new_opt = opt_state

        # ---- act: u_t ~ N(μ, σ²) (eq. 10) ----
        u = mu + sigma * jax.random.normal(key, mu.shape)
        gl = p.gamma * p.lambda_
        trace = jnp.where(has_prev, gl * state.trace, 0.0) + fwd.act  # e(t)
        cont = ~jnp.asarray(done, bool)
        new = AgentState(
            net=new_net,
            opt_state=new_opt,
            trace=jnp.where(cont, trace, 0.0),
            prev_act=fwd.act,
            prev_u=u,
            prev_mu=mu,
            prev_sigma=sigma,
            prev_value=value,
            prev_bmu=fwd.bmu,
            prev_valid=cont,
            step=state.step + 1,
            diverged=state.diverged | newly,
            diverged_at=jnp.where(newly, state.step, state.diverged_at),
        )
        info = StepInfo(
            td_error=delta,
            value=value,
            mu=mu,
            sigma=sigma,
            inserted=jnp.zeros((), bool),
            units=new_net.n_units,
        )
        if not grow:
            return new, u, info, req
        new, inserted = self.grow(new, req, p)
        return new, u, info._replace(inserted=inserted, units=new.net.n_units)

    # ---- growth ----------------------------------------------------------------------------

    def grow(self, state: AgentState, req: GrowRequest, params: ReinforceParams):
        """The growth phase of a step (§2.2): error-driven insertion when due, else
        distance-driven insertion at ``s_t`` when no unit responds (output kept continuous);
        then the σ floor. Returns the new state and whether a unit was inserted."""
        p = params
        n1, ins_e = net.insert_error_driven(state.net, p.dcs, do=req.try_err)
        n1, ins_d = net.insert_distance_driven(
            n1, req.obs, req.fwd, p.dcs, do=req.accept & ~ins_e.inserted
        )
        return state.replace(net=_floor_sigma(n1, p.sigma_min)), ins_e.inserted | ins_d.inserted

    def may_grow(self, state: AgentState, req: GrowRequest, params: ReinforceParams):
        """Whether :meth:`grow` can change ``state`` (False: it is a no-op): a free slot and an
        error-driven insertion due or no unit responding to ``s_t``."""
        _, room = net.free_slot(state.net)
        return room & (req.try_err | (req.accept & net.no_unit_responds(req.fwd, params.dcs)))

    def grow_where(self, states, reqs, params, params_axis=None, pass_size: int | None = None):
        """:meth:`grow` for a batch, computed only for the agents where :meth:`may_grow` holds
        (for the others it is a no-op): their rows are compacted into passes of
        ``pass_size`` (default ``max(4, batch // 32)``) **[decision]**, as the simulator's
        orientation pass. Under ``vmap`` a masked insertion costs as much as a real one, so
        this saves the growth phase for the many agents that do not insert."""
        from dcsjax.batching import apply_where

        mask = jax.vmap(self.may_grow, in_axes=(0, 0, params_axis))(states, reqs, params)
        n = mask.shape[0]
        cap = min(pass_size or max(4, n // 32), n)
        return apply_where(
            lambda st, rq, pp: self.grow(st, rq, pp)[0],
            mask,
            states,
            (reqs, params),
            arg_axes=(0, params_axis),
            cap=cap,
        )


def _floor_sigma(n: net.DCSState, sigma_min) -> net.DCSState:
    """``σ_j ≥ σ_min`` on active units **[decision]**."""
    sig = n.outputs["sigma"]
    sig = jnp.where(n.active[:, None], jnp.maximum(sig, sigma_min), sig)
    return n.replace(outputs={**n.outputs, "sigma": sig})


def _diverged(n: net.DCSState, p: ReinforceParams) -> jax.Array:
    """Non-finite outputs, centers or resources, ``|V_j| > value_bound`` or ``σ_j > sigma_max``
    (lateral strengths are in [0, 1] by construction and are not checked).

    Finiteness is read off the largest ``|x|`` of each leaf (NaN propagates through the
    maximum, so ``max < inf`` holds exactly when every entry is finite): plain reductions
    instead of an ``isfinite`` pass and a boolean reduction, which cost about a tenth of the
    training step at 1024 seeds on CPU (a float32 sum of each leaf is as fast, but would also
    flag a sum that overflows)."""
    leaves = [n.centers, n.resource, *jax.tree.leaves(n.outputs)]
    finite = jnp.max(jnp.stack([jnp.max(jnp.abs(x)) for x in leaves])) < jnp.inf
    act = n.active
    vmax = jnp.max(jnp.where(act, jnp.abs(n.outputs["value"]), 0.0))
    smax = jnp.max(jnp.where(act[:, None], n.outputs["sigma"], 0.0))
    return ~finite | (vmax > p.value_bound) | (smax > p.sigma_max)
