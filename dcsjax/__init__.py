"""dcsjax: dynamic cell structures in JAX.

The network (:mod:`dcsjax.network`) is a pytree of fixed-size masked arrays; every operation is
a pure function that works under ``jax.jit`` and ``jax.vmap``. Learning rules built on it:
:mod:`dcsjax.supervised` (on-line regression) and :mod:`dcsjax.unsupervised` (growing vector
quantization with a topology preserving lateral structure). :mod:`dcsjax.fuzzy` reads a network
as Sugeno rules and builds one from rules; :mod:`dcsjax.topology` checks the learned topology.
"""

from dcsjax import fuzzy, network, probes, topology
from dcsjax.batching import broadcast, stack
from dcsjax.fuzzy import FuzzyRule, RuleTable, export_rules, rules_to_network
from dcsjax.network import (
    DCSConfig,
    DCSParams,
    DCSState,
    Forward,
    forward,
    from_prototypes,
    hebbian,
    init,
    insert_distance_driven,
    insert_error_driven,
    insert_prototype,
    kohonen,
    predict,
    readout,
)
from dcsjax.supervised import Supervised, SupervisedParams, SupervisedState
from dcsjax.unsupervised import VectorQuantizer, VQParams, VQState
from dcsjax.validation import ConfigError

__version__ = "0.1.0"

__all__ = [
    "ConfigError",
    "DCSConfig",
    "DCSParams",
    "DCSState",
    "Forward",
    "FuzzyRule",
    "RuleTable",
    "Supervised",
    "SupervisedParams",
    "SupervisedState",
    "VQParams",
    "VQState",
    "VectorQuantizer",
    "broadcast",
    "export_rules",
    "forward",
    "from_prototypes",
    "fuzzy",
    "hebbian",
    "init",
    "insert_distance_driven",
    "insert_error_driven",
    "insert_prototype",
    "kohonen",
    "network",
    "predict",
    "probes",
    "readout",
    "rules_to_network",
    "stack",
    "topology",
]
