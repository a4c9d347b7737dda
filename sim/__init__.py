"""A pure-JAX TRC Labmate simulator with cone sonars (paper §4.1-4.2); see docs/simulator.md."""

from . import reward
from .labmate import (
    LabmateEnv,
    SimState,
    arc_step,
    clearance,
    drive,
    in_contact,
    orient,
    orient_pose,
    orient_where,
    reset,
    sonar_distances,
    sonar_readings,
    step,
)
from .params import DEFAULT_MOUNTS, SimConfig, SimParams, make_params, validate_params
from .reward import from_potentials, paper_reward, psi, reinforcement, zero_reward
from .worlds import (
    World,
    fit_world,
    free_poses,
    load_world,
    make_world,
    random_world,
    stack_worlds,
    test_world,
    training_world,
    world_from_dict,
    world_to_dict,
)

__all__ = [
    "DEFAULT_MOUNTS", "LabmateEnv", "SimConfig", "SimParams", "SimState", "World", "arc_step",
    "clearance", "drive", "fit_world", "free_poses", "from_potentials", "in_contact", "load_world",
    "make_params", "make_world", "orient", "orient_pose", "orient_where", "paper_reward", "psi",
    "random_world", "reinforcement", "reset", "reward", "sonar_distances", "sonar_readings",
    "stack_worlds", "step", "test_world", "training_world", "validate_params",
    "world_from_dict", "world_to_dict", "zero_reward",
]
