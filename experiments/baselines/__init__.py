"""Baselines: the paper's learner against PPO and SAC (rejax) on the same robot, budget and
evaluation (optional extra ``dcsjax[baselines]``).

::

    python -m experiments.baselines --algo ppo --like runs/best128r --seeds 32 --out runs/ppo32

From Python::

    from experiments import baselines as B

    cfg = ...                                        # an experiments.avoidance configuration
    settings = B.make_settings("ppo", env_steps=2_000_000, checks=50, learning_rate=3e-4)
    ds = B.train(cfg, settings, "runs/ppo")          # the DCS run's dataset variables

* :mod:`experiments.baselines.adapters`: rejax's view of the simulator (a five-value step,
  ``done = terminated | truncated``, counters of training collisions that survive the
  auto-reset, the env's ``batch_step``) and the policies' mean action.
* :mod:`experiments.baselines.run`: the task, budget and evaluations of a DCS configuration
  (the same env, reward, discount, sonar, trial protocol, episodes and keys), the training
  loop (chunks of rejax's ``train``, vmapped over seeds, a periodic check between chunks) and
  the results.

See docs/baselines.md.
"""

from experiments.baselines.adapters import ALGOS, RejaxLabmate, mean_action
from experiments.baselines.run import PRESETS, budget_of, make_settings, task, train

__all__ = [
    "ALGOS",
    "PRESETS",
    "RejaxLabmate",
    "budget_of",
    "make_settings",
    "mean_action",
    "task",
    "train",
]
