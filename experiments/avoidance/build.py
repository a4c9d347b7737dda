"""From a configuration to the pieces of the program: the worlds, the controller and the
environment (static), and the traced parameters.

The traced parameters of a run are the pytree ``{"agent", "sim_train", "sim_test",
"criterion", "prior"}``: the controller's :class:`dcsjax.ReinforceParams`, the simulator's
:class:`sim.SimParams` in the training and the test world (the reward's weights, eqs. 17-18
and ``r_final``, are fields of these: the environment owns its reward), the learned
criterion's thresholds and the eq. 16 prior rule's values. With ``controller.init`` =
``"rules"`` or ``"pretrained"`` the prior also holds ``"net"``, the initial network built once
on the host (from a rules file, :mod:`experiments.avoidance.rules`, or by supervised
pre-training, :mod:`experiments.avoidance.pretrain`) and handed to every seed as a traced
value: a new rules file or pre-training changes values only, never the compiled program.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

import sim
from dcsjax.network import DCSParams
from dcsjax.reinforce import ReinforceDCS, ReinforceParams
from dcsjax.validation import ConfigError
from experiments.avoidance import streams
from experiments.avoidance.rules import RuleBase, load_rules
from sim.culling import CullSlotsError

PRIOR_KEYS = ("v0", "sigma_v0", "sigma_w0")


def load_worlds(cfg: dict):
    """The training and test worlds of ``cfg`` (built-in unless ``run.world`` /
    ``run.test_world`` name a JSON file)."""
    ms = cfg["run"]["max_segments"]
    r = cfg["run"]
    train = sim.load_world(r["world"], max_segments=ms) if r["world"] else sim.training_world(ms)
    test = (
        sim.load_world(r["test_world"], max_segments=ms) if r["test_world"] else sim.test_world(ms)
    )
    # [decision] run.max_segments is the capacity a world may use; each world is stored in
    # the fewest slots (a multiple of 8) that hold it, which only makes the simulator faster
    # (bit-identical results, see sim.fit_world)
    return sim.fit_world(train), sim.fit_world(test)


def load_rooms(cfg: dict):
    """The training stack of ``run.train_family`` (``run.train_rooms`` rooms, stacked with a
    leading room axis, :func:`sim.family.room_stack`), or ``None`` when it is off. Errors name
    the key."""
    r = cfg["run"]
    if r["train_family"] is None:
        return None
    from sim import family

    try:
        fam = family.load_family(r["train_family"])
        fam = fam.replace(max_segments=r["max_segments"])
        rooms = family.training_rooms(fam, r["train_rooms"])
        if r["curriculum"] == "least_gap":
            rooms = family.by_least_gap(rooms)
        return family.room_stack(rooms, r["max_segments"])
    except ConfigError as e:
        raise ConfigError(f"run.train_family = {r['train_family']!r}: {e}") from None


def sim_config(max_segments: int, cull_slots: int = 0) -> sim.SimConfig:
    """The simulator's static configuration of the experiment (``cull_slots``:
    ``run.cull_slots``, per-robot wall culling, :mod:`sim.culling`)."""
    return sim.SimConfig(max_segments=max_segments, cull_slots=cull_slots)


def controller(
    n_max: int,
    kohonen: str,
    config: sim.SimConfig | None = None,
    lateral: str = "dense",
    max_degree: int = 16,
) -> ReinforceDCS:
    """The controller: one input per sonar of the simulator, (v, ω) out; ``lateral`` and
    ``max_degree``: its lateral storage (``controller.lateral``, ``controller.max_degree``)."""
    n_sonars = (config or sim.SimConfig()).n_sonars
    return ReinforceDCS(
        n_max=n_max,
        obs_dim=n_sonars,
        action_dim=2,
        kohonen=kohonen,
        lateral=lateral,
        max_degree=max_degree,
    )


def build_params(cfg: dict, check_only: bool = False, worlds: tuple | None = None):
    """Traced parameters (validated by the libraries, which name their fields); ``worlds``:
    the (training, test) worlds of :func:`load_worlds`, when they are loaded already."""
    agent = ReinforceParams.create(dcs=DCSParams.create(**cfg["dcs"]), **cfg["reinforce"])
    s = {k: v for k, v in cfg["sim"].items() if k != "sonar" and v is not None}
    s["reward_collision"] = cfg["reward"]["collision"]
    s["reward_progress"] = cfg["reward"]["progress"]
    s["reward_final_adds"] = cfg["reward"]["final_adds"]
    train, test = load_worlds(cfg) if worlds is None else worlds
    cull = cfg["run"]["cull_slots"]

    def make(w, which):
        try:
            return sim.make_params(
                w, sonar=cfg["sim"]["sonar"], config=sim_config(w.max_segments, cull), **s
            )
        except CullSlotsError as e:  # the world-dependent bound of sim.culling
            raise ConfigError(f"run.cull_slots ({which} world): {e}") from None

    sim_train, sim_test = make(train, "training"), make(test, "test")
    rooms = load_rooms(cfg)
    if rooms is not None and cull:
        from sim.culling import check_cull_slots

        for i in range(rooms.walls.shape[0]):
            one = sim_train.replace(world=rooms.select(i))
            try:
                check_cull_slots(one, sim_config(rooms.max_segments, cull))
            except CullSlotsError as e:
                raise ConfigError(f"run.cull_slots (training room {i}): {e}") from None
    c = cfg["controller"]
    rules = prior_rules(cfg) if c["init"] == "rules" else None  # validated here, before jit
    if check_only:
        return None
    f32 = lambda v: jnp.asarray(v, jnp.float32)  # noqa: E731
    prior = {k: f32(c[k]) for k in PRIOR_KEYS}
    if c["init"] != "eq16":
        prior["net"] = initial_network(cfg, sim_train, agent, rules)
    return {
        "agent": agent,
        "sim_train": sim_train,
        "sim_test": sim_test,
        "criterion": {k: f32(v) for k, v in cfg["criterion"].items()},
        "prior": prior,
        # the training rooms (run.train_family): present only when on, so that off the
        # parameters, and the program, are those of one training world
        **({} if rooms is None else {"rooms": rooms}),
        # the curriculum's ramp (run.curriculum), traced: a sweep may vary it
        **(
            {}
            if rooms is None or cfg["run"]["curriculum"] == "off"
            else {
                "curriculum": {
                    "trials": f32(cfg["run"]["curriculum_trials"]),
                    "start": f32(cfg["run"]["curriculum_start"]),
                }
            }
        ),
    }


def prior_rules(cfg: dict) -> RuleBase:
    """The validated rules file of ``controller.rules`` (errors name the key, the file, the
    rule and the field)."""
    c, r = cfg["controller"], cfg["reinforce"]
    try:
        return load_rules(
            c["rules"],
            n_inputs=sim_config(cfg["run"]["max_segments"]).n_sonars,
            n_max=c["n_max"],
            sigma_max=r["sigma_max"],
            value_bound=r["value_bound"],
        )
    except ConfigError as e:  # "FILE: rule R 'field' ..."
        raise ConfigError(f"controller.rules = {e}") from None


def initial_network(cfg: dict, sim_train, agent_params, rules: RuleBase | None = None):
    """The initial network of ``controller.init`` = ``"rules"`` (the rules file's rules in the
    first units) or ``"pretrained"`` (:func:`experiments.avoidance.pretrain.pretrained_network`
    in the training world), on the host."""
    c = cfg["controller"]
    # the slots of the (fitted) training world
    sc = sim_config(sim_train.world.max_segments, cfg["run"]["cull_slots"])
    ctl = controller(c["n_max"], c["kohonen"], sc, c["lateral"], c["max_degree"])
    if c["init"] == "rules":
        return (rules or prior_rules(cfg)).network(ctl.config)
    from experiments.avoidance.pretrain import pretrained_network

    env = sim.LabmateEnv(sc)
    nets = [
        pretrained_network(
            ctl,
            env,
            sim_train,
            agent_params.dcs,
            c["sigma_v0"],
            c["sigma_w0"],
            n_samples=c["pretrain_samples"],
            n_units=c["pretrain_units"],
            seed=streams.SEEDS["pretrain"] + j,
        )
        for j in range(c["pretrain_networks"])
    ]
    # several networks: stacked on a leading axis, each run picks its own (initial_agent)
    return nets[0] if len(nets) == 1 else jax.tree.map(lambda *x: np.stack(x), *nets)


def initial_agent(ctl: ReinforceDCS, params, run_key=None):
    """The controller at the start of a run: eq. 16's single rule at the free-space (time-out)
    reading of the training world (:meth:`ReinforceDCS.prior`), or the network that
    ``params["prior"]["net"]`` holds (``controller.init`` = ``"rules"`` or ``"pretrained"``).
    With several pre-trained networks (``controller.pretrain_networks`` > 1, a leading axis on
    every leaf) the run's ``prior`` stream picks one (:func:`streams.prior_index` of
    ``run_key``)."""
    pr = params["prior"]
    if "net" in pr:  # the pytree's structure is static: one branch is traced
        net_ = pr["net"]
        if net_.centers.ndim == 3:  # [N, n_max, obs_dim]: several networks
            j = streams.prior_index(run_key, net_.centers.shape[0])
            net_ = jax.tree.map(lambda x: x[j], net_)
        return ctl.init(state=net_)
    return ctl.prior(params["sim_train"].x_max, pr["v0"], pr["sigma_v0"], pr["sigma_w0"])
