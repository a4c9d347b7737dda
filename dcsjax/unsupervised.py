"""Unsupervised DCS: growing vector quantization that learns a topology preserving map.

Per stimulus ``x`` (paper §2.1–2.2, Fig. 2, after topology representing networks and growing cell
structures):

1. forward pass: bmu and second (eq. 3);
2. resource of the bmu += the quantization error ``‖x − e_bmu‖²`` (§2.4: "quantization error
   as a resource for incremental category learning");
3. competitive Hebbian update with forgetting (eq. 4, §2.2) — the lateral structure converges
   to the induced Delaunay graph of the centers on the data manifold (a PTPM);
4. Kohonen rule on the bmu and its neighbours (eq. 15; plain by default);
5. growth: error-driven insertion every ``insert_interval`` steps; distance-driven insertion of
   ``x`` itself when ``rbf_bmu(x) < act_threshold`` (this also seeds an empty network).

See :mod:`dcsjax.topology` for the checks against the induced Delaunay graph.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import chex
import jax
import jax.numpy as jnp

from dcsjax import network as net
from dcsjax.validation import check_choice


@chex.dataclass(frozen=True)
class VQParams:
    """Traced hyper-parameters of :class:`VectorQuantizer`: ``dcs`` and ``insert_interval``
    (>= 1, error-driven insertion is tried every that many steps)."""

    dcs: net.DCSParams
    insert_interval: Any = 100.0

    _RANGES = {"insert_interval": (1.0, None, False, False)}

    @classmethod
    def create(cls, dcs: net.DCSParams | None = None, **values) -> VQParams:
        """Validate (outside jit) and convert to float32 arrays."""
        return net.create_learner_params(cls, "VQParams", dcs, values)


@chex.dataclass(frozen=True)
class VQState:
    net: net.DCSState
    step: jax.Array


@dataclasses.dataclass(frozen=True)
class VectorQuantizer:
    """Growing DCS vector quantizer (static part). ``config.outputs`` may be ``{}``."""

    config: net.DCSConfig
    kohonen: str = "plain"

    def __post_init__(self):
        check_choice("VectorQuantizer.kohonen", self.kohonen, net.KOHONEN_MODES)

    def init(self, state: net.DCSState | None = None) -> VQState:
        state = net.init(self.config) if state is None else state
        return VQState(net=state, step=jnp.zeros((), jnp.int32))

    def step(self, state: VQState, x: jax.Array, params: VQParams) -> tuple[VQState, jax.Array]:
        """One step; returns the new state and the quantization error before the update."""
        p = params.dcs
        n = state.net
        x = jnp.asarray(x, jnp.float32)
        fwd = net.forward(n, x, p)
        qe = jnp.where(fwd.any_active, fwd.sqdist[fwd.bmu], 0.0)
        n = net.accumulate_resource(n, fwd.bmu, qe, p)
        n = net.hebbian(n, fwd, p)
        n = net.kohonen(n, x, fwd, p, self.kohonen)
        n, ins = net.insert_error_driven(
            n, p, do=net.insertion_due(state.step, params.insert_interval)
        )
        n, _ = net.insert_distance_driven(n, x, net.forward(n, x, p), p, do=~ins.inserted)
        return VQState(net=n, step=state.step + 1), qe

    def fit(self, state: VQState, xs: jax.Array, params: VQParams) -> tuple[VQState, jax.Array]:
        """``lax.scan`` of :meth:`step` over ``xs[T, D]``; returns the state and errors ``[T]``."""
        return jax.lax.scan(lambda s, x: self.step(s, x, params), state, xs)
