"""The dynamic cell structure (DCS) as padded, masked JAX arrays (paper §2, docs/design.md §2–3).

A DCS with capacity ``n_max`` is a pytree of fixed-size arrays (:class:`DCSState`): unit
centers, an ``active`` mask, the non-symmetric lateral connection matrix ``C`` (row *i* holds
the connections *emerging* from unit *i*), the units' resources (error variables) and an
``outputs`` pytree whose leaves have a leading unit axis. Inactive slots are masked everywhere,
growth writes into the first free slot, and a full network turns every insertion into a no-op
that reports ``inserted=False`` — never a Python branch on a traced value or a shape change.

Every function here is pure and works under ``jax.jit`` and ``jax.vmap`` (over networks and
over hyper-parameters). Shapes live in the static :class:`DCSConfig`; everything a user may
sweep lives in the traced :class:`DCSParams`.

Paper equations implemented here: (1) normalized RBF readout, (2) neighbourhood, (3) best
matching unit, (4) competitive Hebbian rule (with the decay of §2.2), (8) activations, (9)
readout of several output leaves, (15) error-modulated Kohonen rule; insertion of §2.1–2.2
and footnote 2.

The package, by concern (every name is re-exported here, so ``from dcsjax.network import X``
and ``net.X`` work for all of them):

* :mod:`dcsjax.network.state` — :class:`DCSConfig`, :class:`DCSParams` and the parameter
  helpers, :class:`DCSState`, :func:`init`, :func:`from_prototypes`, :func:`lateral_matrix`,
  :func:`unit_mask`, :func:`undirected_edges`;
* :mod:`dcsjax.network.forward_pass` — :class:`Forward`, :func:`forward`, :func:`readout`,
  :func:`predict` (eqs. 1, 2, 3, 8, 9);
* :mod:`dcsjax.network.learning` — :func:`hebbian` (eq. 4), :func:`kohonen` and
  :func:`modulation` (eq. 15), :func:`accumulate_resource`;
* :mod:`dcsjax.network.growth` — the insertions (§2.1–2.2, footnote 2).
"""

from __future__ import annotations

from dcsjax.network.forward_pass import (
    Forward,
    best_two,
    forward,
    neighbourhood,
    predict,
    readout,
    sq_distances,
)
from dcsjax.network.growth import (
    Insertion,
    free_slot,
    insert_distance_driven,
    insert_error_driven,
    insert_linked,
    insert_prototype,
    insert_unit,
    insertion_due,
    no_unit_responds,
)
from dcsjax.network.learning import (
    KOHONEN_MODES,
    accumulate_resource,
    hebbian,
    kohonen,
    modulation,
)
from dcsjax.network.state import (
    LATERAL_FORMS,
    Array,
    DCSConfig,
    DCSParams,
    DCSState,
    check_batch_shapes,
    create_learner_params,
    from_prototypes,
    has_lists,
    init,
    lateral_matrix,
    to_float32,
    undirected_edges,
    unit_mask,
    validate_fields,
    validate_learner_params,
)

__all__ = [
    "Array",
    "DCSConfig",
    "DCSParams",
    "DCSState",
    "Forward",
    "Insertion",
    "KOHONEN_MODES",
    "LATERAL_FORMS",
    "accumulate_resource",
    "best_two",
    "check_batch_shapes",
    "create_learner_params",
    "forward",
    "free_slot",
    "from_prototypes",
    "has_lists",
    "hebbian",
    "init",
    "insert_distance_driven",
    "insert_error_driven",
    "insert_linked",
    "insert_prototype",
    "insert_unit",
    "insertion_due",
    "kohonen",
    "lateral_matrix",
    "modulation",
    "neighbourhood",
    "no_unit_responds",
    "predict",
    "readout",
    "sq_distances",
    "to_float32",
    "undirected_edges",
    "unit_mask",
    "validate_fields",
    "validate_learner_params",
]
