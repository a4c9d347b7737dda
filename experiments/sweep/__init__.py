"""Hyper-parameter sweeps of the avoidance experiment: a grid × seeds as ONE vmapped program
(``python -m experiments.sweep``; from Python :func:`sweep`, :func:`sweep_or_load`).

    python -m experiments.sweep --grid reinforce.beta_mu=1e-3,3e-3,1e-2 \\
        --grid reinforce.beta_sigma=logspace:-4:-2:5 --seeds 64 --trials 5000 --out runs/lr

Every grid point × seed is one *run*. The runs are flattened into one batch (run ``r = g·S +
s`` for grid point ``g`` and seed ``s``); every leaf of the traced parameters gets that leading
axis, so the whole grid compiles once and a new grid value never recompiles (docs/design.md §2).
**Common random numbers:** seed ``s`` uses the key ``fold_in(root, s)`` at every grid point,
so grid points are compared on the same noise and the same start poses.

Grid axes may be any *traced* value of the configuration: every ``reinforce.*`` and ``dcs.*``
key, the eq. 16 prior (``controller.v0``, ``sigma_v0``, ``sigma_w0``), the simulator
(``sim.sonar``, ``sim.noise``, ``sim.cone_width``, ``sim.v_max``, …), ``reward.collision`` and
``criterion.*``. Keys that fix shapes or the compiled program (``controller.n_max``,
``controller.kohonen``, ``run.*``) are refused: run one sweep per value.

Grid specs: ``key=v1,v2,…`` (JSON values, or bare strings such as ``sonar=realistic,ideal``),
``key=logspace:a:b:n`` (``n`` values ``10**a … 10**b``), ``key=linspace:a:b:n``.

**Scale-out.**

* *Local devices*: the run axis is split over all local devices with ``jax.shard_map`` (each
  device runs its own slice; runs never communicate). On a CPU, try it with
  ``XLA_FLAGS=--xla_force_host_platform_device_count=4``.
* *Memory*: when the batch's estimated memory exceeds ``--max-memory`` the runs are split into
  several programs of equal size, run one after the other (the program says so).
* *A cluster's job array*: ``--part i/n`` runs the ``i``-th of ``n`` contiguous slices of the
  grid points and writes ``OUT/part-i-of-n/``. ``experiments.avoidance.load(OUT)`` merges
  the parts.
* *Several hosts with* ``jax.distributed``: ``--distributed`` calls
  ``jax.distributed.initialize`` (cluster auto-detection, or ``--coordinator``,
  ``--num-processes``, ``--process-id``); process ``i`` of ``n`` then runs part ``i/n`` on its
  own local devices and writes ``OUT/part-i-of-n/`` — the same merge.

Modules: :mod:`~experiments.sweep.plan` (validate and size, before compiling),
:mod:`~experiments.sweep.runner` (run, combine, tabulate, plot) and
:mod:`~experiments.sweep.cli` (the command line).
"""

from experiments.avoidance.grid import parse_grid
from experiments.sweep.plan import Plan, make_plan, setups, sweep_record
from experiments.sweep.runner import (
    run_sweep,
    sweep,
    sweep_or_load,
    sweep_table,
    write_sweep_plots,
)

__all__ = [
    "Plan",
    "make_plan",
    "parse_grid",
    "run_sweep",
    "setups",
    "sweep",
    "sweep_or_load",
    "sweep_record",
    "sweep_table",
    "write_sweep_plots",
]
