"""Supervised on-line regression with a DCS (the DCS's original use, paper §2.1–2.2, Fig. 2).

Per sample ``(x, t)``:

1. forward pass (eqs. 2, 3, 8) and readout ``y`` (eq. 1);
2. the output weights of the bmu's neighbourhood follow the gradient of
   ``E = ½‖y − t‖²`` (``∂E/∂θ_j = a_j (y − t)``), through an ``optax`` transformation (SGD by
   default) whose update is scaled by the traced ``learning_rate``;
3. resource of the bmu += ``‖y − t‖²`` (the approximation error, §2.4 / Fig. 2);
4. competitive Hebbian update (eq. 4) and Kohonen rule on the centers (eq. 15);
5. growth: error-driven insertion every ``insert_interval`` steps when a resource exceeds
   ``err_threshold``; otherwise distance-driven insertion of the sample itself as a one-shot
   prototype (§2.1, exact with overlap, footnote 2) when ``rbf_bmu(x) < act_threshold``.

Usage::

    learner = Supervised(DCSConfig(n_max=64, dim=2, outputs={"y": 1}))
    params = SupervisedParams.create(learning_rate=0.2, dcs=DCSParams.create(d=0.15))
    state = learner.init()
    state, sq_err = jax.jit(learner.fit)(state, xs, ys, params)     # lax.scan over samples
"""

from __future__ import annotations

import dataclasses
from typing import Any

import chex
import jax
import jax.numpy as jnp
import optax

from dcsjax import network as net
from dcsjax.validation import ConfigError, check_choice


@chex.dataclass(frozen=True)
class SupervisedParams:
    """Traced hyper-parameters of :class:`Supervised`.

    Fields: ``dcs`` (:class:`~dcsjax.network.DCSParams`), ``learning_rate`` (> 0, scales the
    optax update of the output weights), ``insert_interval`` (>= 1, error-driven insertion is
    tried every that many steps, as the λ of growing cell structures).
    """

    dcs: net.DCSParams
    learning_rate: Any = 0.1
    insert_interval: Any = 1.0

    _RANGES = {
        "learning_rate": (0.0, None, True, False),
        "insert_interval": (1.0, None, False, False),
    }

    @classmethod
    def create(cls, dcs: net.DCSParams | None = None, **values) -> SupervisedParams:
        """Validate (outside jit) and convert to float32 arrays."""
        return net.create_learner_params(cls, "SupervisedParams", dcs, values)


@chex.dataclass(frozen=True)
class SupervisedState:
    net: net.DCSState
    opt_state: Any
    step: jax.Array


@dataclasses.dataclass(frozen=True)
class Supervised:
    """On-line supervised DCS regression (static part: shapes, optimizer, rule choices).

    Args:
      config: the network's static shape; it must have exactly one output leaf.
      optimizer: an ``optax.GradientTransformation`` producing the update *direction*; the
        update applied is ``learning_rate * direction``. Default ``optax.sgd(1.0)``;
        e.g. ``optax.adam(1.0)`` gives Adam with the traced learning rate.
      kohonen: ``"plain"`` (default) or ``"modulated"`` (eq. 15).
    """

    config: net.DCSConfig
    optimizer: Any = None
    kohonen: str = "plain"

    def __post_init__(self):
        if len(self.config.outputs) != 1:
            raise ConfigError("Supervised: DCSConfig.outputs must have exactly one leaf")
        check_choice("Supervised.kohonen", self.kohonen, net.KOHONEN_MODES)
        if self.optimizer is None:
            object.__setattr__(self, "optimizer", optax.sgd(1.0))

    @property
    def output(self) -> str:
        return self.config.outputs[0][0]

    def init(self, state: net.DCSState | None = None) -> SupervisedState:
        """Start from ``state`` (e.g. prototypes or fuzzy rules) or an empty network."""
        state = net.init(self.config) if state is None else state
        return SupervisedState(
            net=state,
            opt_state=self.optimizer.init(state.outputs),
            step=jnp.zeros((), jnp.int32),
        )

    def step(
        self, state: SupervisedState, x: jax.Array, target: jax.Array, params: SupervisedParams
    ) -> tuple[SupervisedState, jax.Array]:
        """One on-line step; returns the new state and the squared error *before* the update."""
        p = params.dcs
        n = state.net
        x = jnp.asarray(x, jnp.float32)
        target = jnp.asarray(target, jnp.float32).reshape(self.config.outputs[0][1])
        fwd = net.forward(n, x, p)

        def loss(outputs):
            y = net.readout(n.replace(outputs=outputs), fwd.act)[self.output]
            return 0.5 * jnp.sum((y - target) ** 2)

        half_sq, grads = jax.value_and_grad(loss)(n.outputs)
        sq_err = 2.0 * half_sq
        direction, opt_state = self.optimizer.update(grads, state.opt_state, n.outputs)
        outputs = jax.tree.map(
            lambda o, u: o + params.learning_rate * u * net.unit_mask(n.active, o),
            n.outputs,
            direction,
        )
        n = n.replace(outputs=outputs)
        n = net.accumulate_resource(n, fwd.bmu, jnp.where(fwd.any_active, sq_err, 0.0), p)
        n = net.hebbian(n, fwd, p)
        n = net.kohonen(n, x, fwd, p, self.kohonen)

        n, ins = net.insert_error_driven(
            n, p, do=net.insertion_due(state.step, params.insert_interval)
        )
        fwd2 = net.forward(n, x, p)
        far = (fwd2.rbf_bmu < p.act_threshold) | ~fwd2.any_active
        # [decision] supervised distance-driven insertion stores the sample itself (one-shot).
        n, _ = net.insert_prototype(n, x, {self.output: target}, p, do=far & ~ins.inserted)
        return SupervisedState(net=n, opt_state=opt_state, step=state.step + 1), sq_err

    def fit(
        self, state: SupervisedState, xs: jax.Array, ys: jax.Array, params: SupervisedParams
    ) -> tuple[SupervisedState, jax.Array]:
        """``lax.scan`` of :meth:`step` over samples ``xs[T, D]``, ``ys[T, ...]``; returns the
        final state and the per-step squared errors ``[T]``."""

        def body(s, xy):
            return self.step(s, xy[0], xy[1], params)

        return jax.lax.scan(body, state, (xs, ys))

    def predict(self, state: SupervisedState, xs: jax.Array, params: SupervisedParams):
        """Network outputs at a batch of inputs ``xs[B, D]`` → ``[B, *shape]``."""
        return jax.vmap(lambda x: net.predict(state.net, x, params.dcs)[self.output])(xs)
