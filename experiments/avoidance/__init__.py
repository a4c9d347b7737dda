"""The paper's experiment as a library: REINFORCE + adaptive critic in one DCS learns collision
avoidance for a simulated TRC Labmate — hundreds of seeds in one vmapped, jit-compiled program.

Paper §4: eight sonar readings in, forward velocity and turn rate out; the environment's
reinforcement ``r(t) = Ψ(s_t) − Ψ(s_{t−1})`` from the four front sonars (eqs. 17–18,
:mod:`sim.reward`), ``−100`` when a collision ends the trial; trials of at most 200 steps in the
training world; the controller starts from the single rule of eq. (16). Every seed trains until
it has completed ``run.trials`` trials; after each chunk all seeds are evaluated in the *test*
world with learning frozen (the "learned" criterion: :mod:`experiments.avoidance.summary`).

From Python::

    from experiments.avoidance import train, evaluate, load, load_agent
    from experiments.sweep import sweep_or_load
    ds = train(seeds=8, trials=300)            # the results as an xarray.Dataset
    sw = sweep_or_load("runs/lr", {"reinforce.beta_mu": [1e-4, 3e-4]}, seeds=8, trials=300)

From the shell: ``python -m experiments.avoidance --seeds 8 --trials 300 --out runs/x`` (or the
installed ``dcsjax-avoidance``). One concern per module:

* :mod:`~experiments.avoidance.config` — the schema of every key (static vs traced, defaults,
  ranges), resolving and validating a configuration;
* :mod:`~experiments.avoidance.build` — worlds, controller, traced parameters, the initial
  controller (eq. 16, a rules file or pre-trained: ``controller.init``);
* :mod:`~experiments.avoidance.rules` — prior knowledge as fuzzy rule files (§2.3), the shipped
  ``rules_path("labmate")``;
* :mod:`~experiments.avoidance.pretrain` — supervised pre-training on the simulator's wanderer
  (combining learning paradigms, §2);
* :mod:`~experiments.avoidance.program` — the compiled program (training steps, evaluation);
* :mod:`~experiments.avoidance.streams` — every random stream, from one table;
* :mod:`~experiments.avoidance.setup` — a run resolved once (:func:`resolve` →
  :class:`Setup`: configuration, static part, program, parameters, worlds, keys by stream);
* :mod:`~experiments.avoidance.driver` — chunks, checkpoints, resume, progress;
* :mod:`~experiments.avoidance.summary` — the results arrays, the summary, provenance;
* :mod:`~experiments.avoidance.figures` — the run's plots;
* :mod:`~experiments.avoidance.datasets` — loading results as datasets (sweep parts merged),
  agents, rules;
* :mod:`~experiments.avoidance.outdir` — the results directory and its lock;
* :mod:`~experiments.avoidance.grid` — the axes and points of a grid (the sweeps of
  :mod:`experiments.sweep` and the reports use them);
* :mod:`~experiments.avoidance.api` — ``train``, ``evaluate``;
* :mod:`~experiments.avoidance.cli` — the command line.

The benchmarks and profiles of this library (the training step's throughput, where a step's
time goes, the plain-NumPy training loop they compare with) are a package of their own,
:mod:`experiments.bench`, which uses this library; this library does not import it.
"""

from experiments.avoidance.api import (
    evaluate,
    evaluate_initial,
    load,
    make_config,
    train,
    train_or_load,
)
from experiments.avoidance.config import (
    DEFAULTS,
    SCHEMA,
    describe_keys,
    resolve_config,
    validate_config,
)
from experiments.avoidance.datasets import explain, load_agent, load_agents
from experiments.avoidance.driver import Stop
from experiments.avoidance.pretrain import demonstrations, pretrained_network
from experiments.avoidance.rules import load_rules, rules_path
from experiments.avoidance.setup import Setup, resolve
from experiments.avoidance.summary import (
    final_collision_rate,
    met_criterion,
    trials_to_criterion,
)

# What a user calls: train, evaluate and load runs; configure them; the prior knowledge; the
# run's resolved setup; the experiment's metrics for dcsjax.plots. The program's pieces
# (build_params, static_of, get_program, run_keys, summarize, ...) stay in their modules.
__all__ = [
    "DEFAULTS",
    "SCHEMA",
    "Setup",
    "Stop",
    "demonstrations",
    "describe_keys",
    "evaluate",
    "evaluate_initial",
    "explain",
    "final_collision_rate",
    "load",
    "load_agent",
    "load_agents",
    "load_rules",
    "make_config",
    "met_criterion",
    "pretrained_network",
    "resolve",
    "resolve_config",
    "rules_path",
    "train",
    "train_or_load",
    "trials_to_criterion",
    "validate_config",
]
