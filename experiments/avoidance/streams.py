"""Every random stream of the experiment, from one table.

A run's key is ``fold_in(PRNGKey(run.root_seed), seed)`` (:func:`run_keys`): adding seeds
leaves the other runs unchanged and one run can be re-run alone (docs/design.md §2, "Keys").
Each use of randomness draws from its own **stream** of the run's key, ``fold_in(run_key,
RUN_STREAMS[name])``, and never from another stream's key:

======================  =====  ==========================================================
stream                  index  what draws from it
======================  =====  ==========================================================
``train``               0      training step ``s`` of the run: ``split(fold_in(train, s), 3)``
                               (the agent's action, the sonar noise, the orientation turn)
``init``                1      the robot's reset in the training world at the run's start
``eval``                2      the per-chunk evaluation after chunk ``c``: episode ``c``
``check``               3      periodic check ``i``, episode ``e``: episode ``(i, e)``
``final``               4      final-evaluation condition ``j``, episode ``e``: episode
                               ``(j, e)``
``trajectory``          5      the trajectories of the run's plots: episode ``(0, 0)`` for
                               the start of training, ``(1, 0)`` after it
``reeval``              6      fresh evaluations of trained controllers: ``evaluate()``
                               episode ``(0, 0)``; the study of evaluation noise
                               (``experiments.bench.eval_variance``) episodes ``(1, e)``
``rooms``               7      evaluations in other rooms (the held-out set,
                               :func:`~experiments.avoidance.rooms.evaluate_rooms`): room
                               ``m`` of the list, episode ``e``: episode ``(m, e)``
``worlds``              8      training across rooms (``run.train_family``): segment
                               ``j`` of the run (its trials ``j·room_trials`` onwards)
                               draws its room from ``fold_in(fold_in(worlds, j), 0)`` and,
                               when the room changes, its reset from ``fold_in(…, 1)``
``baseline``            9      a baseline learner's own randomness (network init, env
                               resets, actions, minibatches: :mod:`experiments.baselines`)
``start_check``         10     the check at trial 0 (``evaluation.check_at_start``), episode
                               ``e``: episode ``(0, e)``
``prior``               11     the pre-trained network a run starts from when there are
                               several (``controller.pretrain_networks`` = N > 1):
                               :func:`prior_index`, uniform over ``0 … N − 1``
======================  =====  ==========================================================

An **episode** key (:func:`episode_keys`) splits once more: its reset draws from
``fold_in(ep, 0)`` and its step ``t`` from ``fold_in(fold_in(ep, 1), t)``
(:func:`reset_key`, :func:`step_base`), so no reset shares a key with a step.

Experiment-wide streams, the same for every run (integer seeds of NumPy or of one JAX key):

* ``evaluation.pose_seed`` (a configuration key, default 0): the final evaluation's and the
  checks' start poses (:func:`sim.free_poses`, the training world at ``pose_seed``, the test
  world at ``pose_seed + 1``);
* :data:`SEEDS` ``["pretrain"]``: the supervised pre-training's demonstrations (their poses,
  the sonar noise, the shuffling), so every run of every grid point starts from the same
  pre-trained network; with ``controller.pretrain_networks`` = N, network ``j`` is fitted at
  seed ``SEEDS["pretrain"] + j``;
* :data:`SEEDS` ``["bootstrap"]``: the resamplings of every bootstrap interval the experiment
  reports.

[decision] Before this table, streams were salts folded into the run's key directly (7, 11,
13, 3, 977 + i, 1999), the same keys as training steps 7, 11, …: the first three episodes of
each final-evaluation condition drew from the keys of training step 977 + i. The test
``tests/test_experiments/test_streams.py`` checks that no stream's key equals a training step's key.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

RUN_STREAMS = {
    "train": 0,
    "init": 1,
    "eval": 2,
    "check": 3,
    "final": 4,
    "trajectory": 5,
    "reeval": 6,
    "rooms": 7,
    "worlds": 8,
    "baseline": 9,
    "start_check": 10,
    "prior": 11,
}
SEEDS = {
    "pretrain": 0,
    "bootstrap": 20261215,
}


def run_keys(root_seed: int, n: int):
    """Per-run keys ``fold_in(PRNGKey(root_seed), seed)`` for seeds ``0 … n − 1`` (``[n, 2]``)."""
    root = jax.random.PRNGKey(root_seed)
    return jax.vmap(lambda i: jax.random.fold_in(root, i))(np.arange(n))


def stream(keys, name: str):
    """The stream ``name`` of every run key in ``keys`` (``[..., 2]``)."""
    salt = RUN_STREAMS[name]
    flat = jnp.reshape(keys, (-1, 2))
    out = jax.vmap(lambda k: jax.random.fold_in(k, salt))(flat)
    return jnp.reshape(out, jnp.shape(keys))


def prior_index(run_key, n_networks: int):
    """Which of ``n_networks`` pre-trained networks a run starts from: uniform from its
    ``prior`` stream, ``randint(fold_in(fold_in(run_key, 11), 0), 0, n_networks)`` (one run's
    key ``[2]``; ``vmap`` it over runs). [decision] drawn per run, not ``seed mod N``: a run's
    start depends on its key alone, as everything else of a run does."""
    k = jax.random.fold_in(jax.random.fold_in(run_key, RUN_STREAMS["prior"]), 0)
    return jax.random.randint(k, (), 0, n_networks)


def step_keys(base, steps):
    """Training-step keys: ``split(fold_in(base, s), 3)`` per run (``base[R, 2]``, ``steps[R]``),
    ``[R, 3, 2]``: the agent's, the simulator's and the orientation behaviour's."""
    return jax.vmap(lambda k, s: jax.random.split(jax.random.fold_in(k, s), 3))(base, steps)


def episode_keys(stream_keys, index, n_episodes: int):
    """Episode keys ``fold_in(fold_in(stream, index), e)`` for ``e < n_episodes``, per run:
    ``[R, n_episodes, 2]`` (``index``: the chunk, the check, the condition, …)."""

    def one(k):
        ki = jax.random.fold_in(k, index)
        return jax.vmap(lambda e: jax.random.fold_in(ki, e))(jnp.arange(n_episodes))

    return jax.vmap(one)(stream_keys)


def segment_keys(worlds_key, segment):
    """The room draw's and the reset's keys of one run's training segment ``segment``
    (``worlds_key``: the run's ``worlds`` stream); ``vmap`` it over runs."""
    k = jax.random.fold_in(worlds_key, segment)
    return jax.random.fold_in(k, 0), jax.random.fold_in(k, 1)


def reset_key(episode_key):
    """The key of an episode's reset (the start heading's jitter, the first readings' noise)."""
    return jax.random.fold_in(episode_key, 0)


def step_base(episode_key):
    """The base of an episode's step keys: step ``t`` draws from ``fold_in(base, t)``."""
    return jax.random.fold_in(episode_key, 1)
