"""``python -m experiments.baselines.heldout RUN``: a baseline run's trained policies in the
held-out rooms (or a training family's validation rooms), as
``python -m experiments.avoidance.rooms`` evaluates a DCS run.

The protocol is the DCS one (:func:`experiments.avoidance.rooms.drive_rooms`): the mean action,
``--episodes`` episodes per room from the same start poses with the same keys (the run keys'
``rooms`` stream, so a baseline run and a DCS run of one root seed drive the same episodes and
share the wanderer's numbers), the wanderer beside it, and the same usefulness rule. ``--save``
stores the seed × room dataset in the run directory, which ``python -m experiments.report``
then reports per least gap, ``--versus`` a DCS run included. The options are the DCS command's
but ``--initial``, ``--plot`` and ``--cpu-devices`` (one device: rejax's train is vmapped over
the seeds).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from experiments.avoidance.program import Program
from experiments.avoidance.rooms import (
    COVERAGE_RATIO,
    check_protocol,
    drive_rooms,
    protocol_steps,
)
from experiments.avoidance.rooms import main as rooms_main
from experiments.baselines.run import load_trained

PROG = "python -m experiments.baselines.heldout"


def evaluate_rooms(
    run_dir,
    rooms=None,
    *,
    gap: float | None = None,
    episodes: int = 8,
    steps: int | None = None,
    coverage_ratio=COVERAGE_RATIO,
):
    """The seed × room dataset of the baseline run ``run_dir`` in ``rooms`` (dicts of
    :func:`sim.family.sample_room`; default the held-out set at ``gap``, or all of it), as
    :func:`experiments.avoidance.rooms.evaluate_rooms` gives a DCS run's."""
    rooms = check_protocol(rooms, gap, episodes, coverage_ratio)
    cfg, settings, progs, ts = load_trained(run_dir)
    n_steps = protocol_steps(cfg, steps)

    def drive(policy, p, poses, keys):
        which = jnp.asarray(Program.POLICIES.index(policy), jnp.int32)
        return jax.device_get(progs.episodes(ts, p, poses, keys, which, n_steps, True))

    n = cfg["run"]["seeds"]
    return drive_rooms(
        progs.t.setup,
        drive,
        n,
        rooms,
        episodes,
        n_steps,
        coverage_ratio,
        source=str(run_dir),
        learner=settings["algo"],
    )


def main(argv=None) -> int:
    return rooms_main(argv, prog=PROG, evaluate=evaluate_rooms)


if __name__ == "__main__":
    raise SystemExit(main())
