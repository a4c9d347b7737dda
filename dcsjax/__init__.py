"""dcsjax: dynamic cell structures in JAX.

The network (:mod:`dcsjax.network`) is a pytree of fixed-size masked arrays; every operation is
a pure function that works under ``jax.jit`` and ``jax.vmap``. Learning rules built on it:
:mod:`dcsjax.supervised` (on-line regression), :mod:`dcsjax.unsupervised` (growing vector
quantization with a topology preserving lateral structure) and :mod:`dcsjax.reinforce` (the
paper's REINFORCE controller and critic in one DCS). :mod:`dcsjax.fuzzy` reads a network as
Sugeno rules and builds one from rules; :mod:`dcsjax.topology` checks the learned topology.
:mod:`dcsjax.stats`, :mod:`dcsjax.results` and :mod:`dcsjax.plots` (statistics over seeds,
results on disk, figures) load on first use.

This package is the bottom layer: it imports neither the simulator (:mod:`sim`) nor the
experiment (:mod:`experiments.avoidance`).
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
from dcsjax.reinforce import AgentState, ReinforceDCS, ReinforceParams, prior_rule
from dcsjax.supervised import Supervised, SupervisedParams, SupervisedState
from dcsjax.unsupervised import VectorQuantizer, VQParams, VQState
from dcsjax.validation import ConfigError

__version__ = "0.1.0"

# [decision] submodules with heavier dependencies (scipy, xarray, matplotlib) load on first
# attribute access, so `import dcsjax` stays light. reference_numpy (the loop-based NumPy
# reference of the tests and benchmarks) is importable but not part of the public API
_LAZY = ("plots", "reference_numpy", "results", "stats")


def __getattr__(name):
    if name in _LAZY:
        import importlib

        return importlib.import_module(f"dcsjax.{name}")
    raise AttributeError(f"module 'dcsjax' has no attribute {name!r}")


__all__ = [
    "AgentState",
    "ConfigError",
    "DCSConfig",
    "DCSParams",
    "DCSState",
    "Forward",
    "FuzzyRule",
    "ReinforceDCS",
    "ReinforceParams",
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
    "plots",
    "predict",
    "prior_rule",
    "probes",
    "readout",
    "results",
    "rules_to_network",
    "stack",
    "stats",
    "topology",
]
