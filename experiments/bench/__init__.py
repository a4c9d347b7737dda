"""Benchmarks and profiles: how fast the DCS library, the simulator and the experiment run, and
how far their results depend on the batch and the evaluation length. They use the libraries
(:mod:`dcsjax`, :mod:`sim`, :mod:`experiments.avoidance`); the experiment library does not
import them. Run from the repository root:

* :mod:`~experiments.bench.train` — the training step's throughput, JAX against NumPy:
  ``python -m experiments.bench.train`` (``--profile``, ``--ab``, ``--n-max``, ``--end-to-end``);
* :mod:`~experiments.bench.gpu` — the training step's scaling curve on one accelerator, up to
  its memory limit: ``python -m experiments.bench.gpu --out runs/bench/gpu.json``;
* :mod:`~experiments.bench.learners` — the learners' throughput with learning, DCS against
  PPO and SAC (rejax) one after the other on one machine:
  ``python -m experiments.bench.learners --seeds 32``;
* :mod:`~experiments.bench.simulator` — the simulator's throughput, JAX against NumPy:
  ``python -m experiments.bench.simulator``;
* :mod:`~experiments.bench.gymnax` — the gymnax client against the simulator's own step:
  ``python -m experiments.bench.gymnax``;
* :mod:`~experiments.bench.batch_invariance` — how far a seed's run depends on its batch:
  ``python -m experiments.bench.batch_invariance``;
* :mod:`~experiments.bench.eval_variance` — how many evaluation episodes can rank a seed:
  ``python -m experiments.bench.eval_variance --run runs/x``;
* :mod:`~experiments.bench.measure` — the training-step benchmark's measurements (a library,
  used by ``train``);
* :mod:`~experiments.bench.profile` — where a training step's time goes (a library, used by
  ``train --profile``);
* :mod:`~experiments.bench.reference` — the whole training loop, one seed, in plain NumPy
  (:func:`~experiments.bench.reference.numpy_training_loop`, the benchmark's baseline).
"""
