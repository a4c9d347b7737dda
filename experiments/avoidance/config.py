"""The experiment's configuration: one schema for every key.

A configuration is a JSON-friendly ``{section: {key: value}}`` dict (what ``config.json`` holds
and ``--set section.key=value`` edits). Every key is declared once, in :data:`SCHEMA`, as a
:class:`Key` that says

* whether it is **static** (fixes a shape or the compiled program: a new value recompiles, a
  sweep cannot vary it) or **traced** (a value in the traced parameters: sweepable, never
  recompiles) — docs/design.md §2;
* its default, and where that default comes from: the traced sections ``reinforce`` and ``dcs``
  are the fields of :class:`dcsjax.ReinforceParams` and :class:`dcsjax.DCSParams`, and the
  ``sim`` section the scalar fields of :class:`sim.SimParams`, so their defaults and ranges are
  the libraries' own (``_RANGES`` tables), not copies;
* its allowed range (the validators' ranges) and a one-line help.

The CLI's ``--set`` keys, the ``--help`` listing and the "did you mean" hints are generated from
the schema (:func:`describe_keys`, :func:`resolve_key`).
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import json
from pathlib import Path
from typing import Any

from dcsjax.network import DCSParams
from dcsjax.reinforce import ReinforceParams
from dcsjax.validation import ConfigError, check_choice, check_int, check_real
from sim.params import PARAM_RANGES as SIM_RANGES


@dataclasses.dataclass(frozen=True)
class Key:
    """One configuration key. ``kind``: ``"real"``, ``"int"``, ``"choice"`` or ``"path"``;
    ``range``: ``(lo, hi, lo_open, hi_open)`` (``None``: unbounded); ``checked_by``: the
    library that validates the value (its name then prefixes errors, e.g.
    ``ReinforceParams.beta``), or ``None`` when this module checks it."""

    section: str
    name: str
    default: Any
    static: bool
    kind: str = "real"
    range: tuple | None = None
    choices: tuple[str, ...] = ()
    help: str = ""
    checked_by: str | None = None
    optional: bool = False  # None allowed (a preset's value)

    @property
    def dotted(self) -> str:
        return f"{self.section}.{self.name}"

    def describe(self) -> str:
        if self.kind == "choice":
            allowed = "|".join(self.choices)
        elif self.range is not None:
            lo, hi, lo_open, hi_open = (*self.range, False, False)[:4]
            allowed = (
                f"{'(' if lo_open else '['}{'-inf' if lo is None else lo}, "
                f"{'inf' if hi is None else hi}{')' if hi_open else ']'}"
            )
        else:
            allowed = self.kind
        default = "preset" if self.default is None and self.optional else json.dumps(self.default)
        tag = "static" if self.static else "traced"
        return (
            f"{self.dotted} = {default} ({tag}; {allowed}){': ' + self.help if self.help else ''}"
        )


def _library_keys(section: str, cls, where: str, helps: dict, overrides: dict) -> list[Key]:
    """The traced fields of a library's parameter type (its defaults and ``_RANGES``)."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    return [
        Key(
            section,
            name,
            overrides.get(name, fields[name].default),
            static=False,
            range=rng,
            help=helps.get(name, ""),
            checked_by=where,
        )
        for name, rng in cls._RANGES.items()
    ]


_REINFORCE_HELP = {
    "beta": "critic rate (eq. 11)",
    "beta_mu": "actor rate of mu (eq. 14)",
    "beta_sigma": "actor rate of sigma (eq. 14 prints beta_mu) [decision]",
    "gamma": "discount",
    "lambda_": "trace decay (1: the paper's TD(1))",
    "sigma_min": "floor of every sigma_j",
    "sigma_max": "divergence bound on sigma_j",
    "value_bound": "divergence bound on |V_j|",
    "insert_interval": "steps between error-driven insertions",
    "eq14_as_printed": "variant: 1 = sigma learns at beta_mu, as eq. 14 prints (0: beta_sigma)",
}
_DCS_HELP = {
    "d": "RBF width (eq. 8), m of sonar reading",
    "alpha": "lateral forgetting (eq. 4)",
    "theta": "lateral deletion threshold (eq. 4)",
    "eps_b": "Kohonen rate of the bmu (eq. 15)",
    "eps_n": "Kohonen rate of its neighbours (eq. 15)",
    "resource_decay": "resource forgetting per step [decision]",
    "err_threshold": "error-driven insertion threshold",
    "act_threshold": "distance-driven insertion threshold",
}
# [decision] DCS widths and rates calibrated to the 8-D sonar space (readings 0.2-2 m,
# docs/design.md §9); DCSParams' own defaults suit inputs of unit scale
_DCS_FOR_SONAR = {"d": 1.0, "eps_b": 0.01, "eps_n": 0.001, "err_threshold": 5e4}
# the simulator fields a user may set from the experiment (None: the sonar preset's value)
_SIM_KEYS = {
    "noise": "relative sonar noise",
    "cone_width": "sonar cone opening (rad; 0: one ray)",
    "v_min": "reverse velocity limit (m/s, <= 0; the preset 0 drives forward only)",
    "v_max": "forward velocity limit (m/s)",
    "omega_max": "turn-rate limit (rad/s)",
    "x_min": "sonar range minimum (m)",
    "x_max": "sonar range / time-out reading (m)",
}

_KEYS: list[Key] = [
    *_library_keys("reinforce", ReinforceParams, "ReinforceParams", _REINFORCE_HELP, {}),
    *_library_keys("dcs", DCSParams, "DCSParams", _DCS_HELP, _DCS_FOR_SONAR),
    Key("controller", "n_max", 100, True, "int", (1, 100_000), help="capacity (rules)"),
    Key(
        "controller",
        "lateral",
        "dense",
        True,
        "choice",
        choices=("dense", "lists"),
        help="lateral storage: N x N matrix, or K neighbour slots per unit (dcsjax.neighbours)",
    ),
    Key(
        "controller",
        "max_degree",
        16,
        True,
        "int",
        (2, 100_000),
        help="K, neighbour slots per unit with controller.lateral = lists",
    ),
    Key(
        "controller",
        "kohonen",
        "modulated",
        True,
        "choice",
        choices=("modulated", "plain"),
        help="center rule (eq. 15)",
    ),
    Key("controller", "v0", 0.3, False, range=(0.0, 5.0, False, False), help="eq. 16 speed"),
    Key(
        "controller",
        "sigma_v0",
        0.1,
        False,
        range=(0.0, 10.0, True, False),
        help="eq. 16 (and every pre-trained unit's sigma_v)",
    ),
    Key(
        "controller",
        "sigma_w0",
        0.3,
        False,
        range=(0.0, 10.0, True, False),
        help="eq. 16 (and every pre-trained unit's sigma_w)",
    ),
    # [decision] prior knowledge beyond eq. 16 (paper §2.3, §4: "reinforcement learning must be
    # augmented by incorporation of prior knowledge and/or additional self-supervised
    # learning"), off by default: the paper's experiment starts from eq. 16's single rule
    Key(
        "controller",
        "init",
        "eq16",
        True,
        "choice",
        choices=("eq16", "rules", "pretrained"),
        help="the first rules: eq. 16's single rule (the paper), a rules file "
        "(controller.rules), or pre-trained on the simulator's wanderer (controller.pretrain_*)",
    ),
    Key(
        "controller",
        "rules",
        None,
        True,
        "path",
        optional=True,
        help="fuzzy rules JSON for controller.init = rules (null: none; shipped: "
        "experiments.avoidance.rules_path('labmate'))",
    ),
    Key(
        "controller",
        "pretrain_samples",
        32_000,
        True,
        "int",
        (100, 10_000_000),
        help="controller.init = pretrained: wanderer demonstrations (readings -> action) fitted",
    ),
    # [decision] half the default capacity: REINFORCE keeps room to insert rules of its own
    Key(
        "controller",
        "pretrain_units",
        50,
        True,
        "int",
        (1, 100_000),
        help="controller.init = pretrained: units the fit may grow (<= n_max; the rest are "
        "left for REINFORCE's insertions)",
    ),
    # [decision] one pre-trained network by default (every seed starts from the same one, as
    # before this key); with N > 1 each run draws its network from its own "prior" stream, so
    # "before learning" is measured over N networks, not one
    Key(
        "controller",
        "pretrain_networks",
        1,
        True,
        "int",
        (1, 1024),
        help="controller.init = pretrained: distinct pre-trained networks (demonstration seeds "
        "0 ... N-1); each run starts from one, drawn from its 'prior' key stream",
    ),
    Key(
        "sim",
        "sonar",
        "realistic",
        False,
        "choice",
        choices=("realistic", "ideal"),
        help="sonar preset (20 deg cone + 5 percent noise, or one ray)",
    ),
    *[
        Key(
            "sim",
            k,
            None,
            False,
            range=SIM_RANGES[k],
            help=h,
            checked_by="SimParams",
            optional=True,
        )
        for k, h in _SIM_KEYS.items()
    ],
    Key(
        "reward",
        "collision",
        -100.0,
        False,
        range=SIM_RANGES["reward_collision"],
        help="r_final at a collision (SimParams.reward_collision)",
        checked_by="SimParams",
    ),
    Key(
        "reward",
        "progress",
        0.0,
        False,
        range=SIM_RANGES["reward_progress"],
        help="variant (not the paper's): reinforcement per metre driven; 0 = paper mode",
        checked_by="SimParams",
    ),
    Key(
        "reward",
        "final_adds",
        0.0,
        False,
        range=SIM_RANGES["reward_final_adds"],
        help="variant: on a collision r_final + this x dPsi (0 = r_final replaces dPsi, our "
        "reading of the paper; 1 = added)",
        checked_by="SimParams",
    ),
    # [decision] calibrated against the hand-coded wanderer of sim.render (0.41-0.46 m/s and
    # 0-6.4 collisions per 100 m in the training world; 1.7-57 in the test world, 8 seeds)
    Key("criterion", "speed", 0.1, False, range=(0.0, 10.0, False, False), help="m/s"),
    Key("criterion", "collisions_per_100m", 5.0, False, range=(0.0, 1e6, False, False)),
    # [decision] the paper's "end of training" (§4) as a per-seed rule: a seed stops learning
    # (its controller is frozen; it keeps driving to its trial count) at the first periodic
    # check that meets the criterion. The check, not the single-episode evaluation, decides:
    # one 150 s episode is a coin toss (docs/design.md §10)
    Key(
        "criterion",
        "early_stop",
        0.0,
        False,
        range=(0.0, 1.0, False, False),
        help="variant: 1 = a seed stops learning at the first check that meets the criterion "
        "(needs evaluation.check_episodes > 0); 0 = paper mode",
    ),
    # [decision] the final evaluation (experiments.avoidance.evaluation): K episodes per seed
    # and condition, of run.eval_steps steps each, from K start poses (sim.free_poses). K = 32
    # from the split-half study of python -m experiments.bench.eval_variance (docs/results.md):
    # with 150 s episodes two disjoint sets of K episodes agree on a seed's verdict 65 % of the
    # time at K = 1, 82 % at K = 16 and 85 % at K = 32; longer episodes buy about as much per
    # step
    Key("evaluation", "episodes", 32, True, "int", (0, 10_000), help="episodes per seed (0: none)"),
    Key("evaluation", "pose_seed", 0, True, "int", (0, 2**31 - 1), help="seed of the start poses"),
    # [decision] the periodic check: the final evaluation's headline condition (mean action,
    # test world, pooled episodes from fixed start poses) on fewer episodes, every few chunks;
    # off by default (paper mode pays nothing for it)
    Key(
        "evaluation",
        "check_episodes",
        0,
        True,
        "int",
        (0, 10_000),
        help="episodes of the periodic check (mean action, test world; 0: no check)",
    ),
    Key(
        "evaluation",
        "check_every",
        10,
        True,
        "int",
        (1, 1_000_000),
        help="chunks between periodic checks",
    ),
    # [decision] off by default (paper mode and the archived runs have no such check): one more
    # check before any learning, at trial 0, from its own key stream ("start_check"), so that
    # "before learning" is measured by the checks' protocol, a prior that already meets the
    # criterion can stop at once (criterion.early_stop), and the training collisions until the
    # first passing check can be 0. It changes no training record.
    Key(
        "evaluation",
        "check_at_start",
        0,
        True,
        "int",
        (0, 1),
        help="1: a periodic check at trial 0, before any learning (needs "
        "evaluation.check_episodes > 0)",
    ),
    Key("run", "seeds", 16, True, "int", (1, 1_000_000)),
    Key("run", "trials", 1000, True, "int", (1, 10_000_000), help="training trials per seed"),
    Key("run", "root_seed", 0, True, "int", (0, 2**31 - 1)),
    Key("run", "chunk_steps", 10_000, True, "int", (10, 10_000_000), help="steps per chunk"),
    Key("run", "eval_steps", 1500, True, "int", (0, 10_000_000), help="steps per evaluation"),
    Key("run", "max_steps", 0, True, "int", (0, 2**31 - 1), help="0: trials * 201 + 1"),
    Key("run", "world", None, True, "path", optional=True, help="training world JSON"),
    Key("run", "test_world", None, True, "path", optional=True, help="test world JSON"),
    Key("run", "max_segments", 64, True, "int", (4, 100_000), help="wall capacity of a world"),
    # [decision] off by default (the paper trains in one world); on, each run trains in rooms
    # of a family (sim.family), drawn per segment of run.room_trials trials
    Key(
        "run",
        "train_family",
        None,
        True,
        "path",
        optional=True,
        help="train across rooms: a shipped family (train-v1) or a family JSON file "
        "(sim.family.load_family); null: the training world alone",
    ),
    Key(
        "run",
        "train_rooms",
        64,
        True,
        "int",
        (1, 100_000),
        help="rooms of run.train_family in the stack (its seeds 0 ... N-1)",
    ),
    Key(
        "run",
        "room_trials",
        1,
        True,
        "int",
        (1, 10_000_000),
        help="trials per room: after each run.room_trials trials a run draws its next room",
    ),
    # [decision] off by default (every segment draws uniformly from the whole stack, as
    # before); "least_gap" orders the stack from the widest least gap (sim.family.least_gap)
    # to the narrowest and opens it to the runs a share at a time: segment j (its first trial
    # t = j * run.room_trials) draws uniformly from the first ceil(N * share) rooms, share =
    # min(1, start + (1 - start) * t / run.curriculum_trials)
    Key(
        "run",
        "curriculum",
        "off",
        True,
        "choice",
        choices=("off", "least_gap"),
        help="training across rooms: 'least_gap' opens the stack from open rooms to tight ones "
        "over run.curriculum_trials trials",
    ),
    Key(
        "run",
        "curriculum_trials",
        5000,
        False,
        "int",
        (1, 10_000_000),
        help="run.curriculum = least_gap: trials until every room of the stack is open",
    ),
    Key(
        "run",
        "curriculum_start",
        0.25,
        False,
        "real",
        (0.0, 1.0, True, False),
        help="run.curriculum = least_gap: the share of the stack (its most open rooms) open "
        "at trial 0",
    ),
    # [decision] off by default: the same results, but not faster in the shipped worlds
    # (sim.culling)
    Key(
        "run",
        "cull_slots",
        0,
        True,
        "int",
        (0, 100_000),
        help="per-robot wall culling (SimConfig.cull_slots): each step casts against the K "
        "nearest wall segments, with the full cast's results (sim.culling); >= 17 for the "
        "built-in worlds; 0 = off",
    ),
]

SCHEMA: dict[str, dict[str, Key]] = {}
for _k in _KEYS:
    SCHEMA.setdefault(_k.section, {})[_k.name] = _k

DEFAULTS: dict[str, dict[str, Any]] = {
    sec: {name: k.default for name, k in keys.items()} for sec, keys in SCHEMA.items()
}
STATIC_KEYS = frozenset((k.section, k.name) for k in _KEYS if k.static)


def describe_keys() -> str:
    """One line per key: default, static/traced, allowed values, meaning (for ``--help``)."""
    return "\n".join(k.describe() for k in _KEYS)


def _bare_keys() -> dict[str, tuple[str, str]]:
    """Bare key -> (section, key) for keys that are unique across sections."""
    out: dict[str, list] = {}
    for k in _KEYS:
        out.setdefault(k.name, []).append((k.section, k.name))
    return {k: v[0] for k, v in out.items() if len(v) == 1}


def parse_value(text: str):
    """A ``--set``/``--grid`` value: JSON (``5e-4``, ``true``, ``null``) or a bare string."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text  # a bare string, e.g. sonar=ideal


def _suggest(key: str) -> str:
    """A "did you mean" for an unknown key: the same key in another section first (``dcs.n_max``
    -> ``controller.n_max``), then the closest dotted or bare key."""
    name = key.rsplit(".", 1)[-1]
    same = [k.dotted for k in _KEYS if k.name == name]
    if same:
        return f"; did you mean {' or '.join(repr(s) for s in same)}?"
    names = [k.dotted for k in _KEYS] + list(_bare_keys())
    hint = difflib.get_close_matches(key, names, n=1)
    return f"; did you mean {hint[0]!r}?" if hint else ""


def resolve_key(key: str) -> tuple[str, str]:
    """``section.key`` or a bare paper-symbol key (``beta_mu``) → ``(section, key)``; an unknown
    key raises :class:`ConfigError` with a "did you mean"."""
    if "." in key:
        sec, k = key.split(".", 1)
        if sec not in SCHEMA:
            hint = difflib.get_close_matches(sec, list(SCHEMA), n=1)
            if hint:
                raise ConfigError(
                    f"unknown config section {sec!r} in {key!r}; did you mean {hint[0]!r}?"
                )
            raise ConfigError(f"unknown config key {key!r}{_suggest(key)}")
        if k not in SCHEMA[sec]:
            hint = difflib.get_close_matches(k, list(SCHEMA[sec]), n=1)
            extra = f"; did you mean '{sec}.{hint[0]}'?" if hint else _suggest(key)
            raise ConfigError(f"unknown config key {key!r}{extra}")
        return sec, k
    keys = _bare_keys()
    if key not in keys:
        raise ConfigError(f"unknown config key {key!r}{_suggest(key)}")
    return keys[key]


def apply_setting(cfg: dict, key: str, value) -> None:
    """Set ``section.key`` or a bare paper-symbol key (``beta_mu``) to ``value``."""
    sec, k = resolve_key(key)
    cfg[sec][k] = value


def resolve_config(
    config_file: str | Path | None = None, sets=(), base: dict | None = None, **cli
) -> dict:
    """Defaults (or ``base``) ← config file (JSON, sections or bare keys) ← keyword options
    (bare or ``section__key`` names, ``None`` skipped) ← ``--set key=value`` strings.
    Validated; raises :class:`ConfigError` naming the key and the allowed range."""
    cfg = copy.deepcopy(DEFAULTS if base is None else base)
    if config_file:
        from dcsjax.results import read_json_object

        p = Path(config_file)
        if not p.exists():
            raise ConfigError(f"--config {p}: no such file")
        try:
            data = read_json_object(p, "a config file ({section: {key: value}} or {key: value})")
        except OSError as e:  # a directory, unreadable
            raise ConfigError(f"--config {p}: cannot read: {e.strerror or e}") from None
        update_config(cfg, data)
    for k, v in cli.items():
        if v is not None:
            apply_setting(cfg, k.replace("__", "."), v)
    for s in sets:
        if "=" not in s:
            raise ConfigError(f"--set {s!r}: expected key=value")
        k, v = s.split("=", 1)
        apply_setting(cfg, k.strip(), parse_value(v.strip()))
    validate_config(cfg)
    return cfg


def update_config(cfg: dict, data: dict) -> dict:
    """Apply ``{section: {key: value}}`` and/or ``{key: value}`` entries to ``cfg`` (in place)."""
    if not isinstance(data, dict):
        raise ConfigError(f"a configuration must be a dict of sections, got {data!r}")
    for k, v in data.items():
        if isinstance(v, dict) and k in SCHEMA:
            for kk, vv in v.items():
                apply_setting(cfg, f"{k}.{kk}", vv)
        else:
            apply_setting(cfg, k, v)
    return cfg


def with_defaults(cfg):
    """A saved configuration with the keys added since it was written set to their defaults.
    [decision] A key added to the schema defaults to the behaviour before it (a variant off,
    no check), so an older run's configuration means the same with it; resuming and comparing
    an older results directory therefore works. Anything but a dict of sections is returned
    unchanged (the callers' checks then name it)."""
    if not isinstance(cfg, dict) or not all(isinstance(cfg.get(s), dict) for s in SCHEMA):
        return cfg
    out = copy.deepcopy(cfg)
    for sec, keys in DEFAULTS.items():
        for name, v in keys.items():
            out[sec].setdefault(name, v)
    return out


def validate_config(cfg: dict) -> None:
    """Check every key against the schema; the libraries then check their own fields (names
    prefixed like ``ReinforceParams.beta``) when the parameters are built."""
    if not isinstance(cfg, dict) or set(cfg) != set(SCHEMA):
        raise ConfigError(f"a configuration needs the sections {sorted(SCHEMA)}")
    for sec, keys in SCHEMA.items():
        unknown = set(cfg[sec]) - set(keys)
        if unknown:
            raise ConfigError(f"unknown config key {sec}.{sorted(unknown)[0]}")
        for name, key in keys.items():
            if name not in cfg[sec]:
                raise ConfigError(f"{key.dotted} is missing")
            _check(key, cfg[sec][name])
    _check_init(cfg["controller"])
    if cfg["run"]["curriculum"] != "off" and cfg["run"]["train_family"] is None:
        raise ConfigError(
            f"run.curriculum = {cfg['run']['curriculum']!r} orders the rooms of a training "
            "family: set run.train_family (e.g. train-v1) or run.curriculum = 'off'"
        )
    if cfg["criterion"]["early_stop"] > 0 and cfg["evaluation"]["check_episodes"] == 0:
        raise ConfigError(
            f"criterion.early_stop = {cfg['criterion']['early_stop']} needs periodic checks: "
            "set evaluation.check_episodes to a value in [1, 10000] (e.g. 8)"
        )
    if cfg["evaluation"]["check_at_start"] and cfg["evaluation"]["check_episodes"] == 0:
        raise ConfigError(
            "evaluation.check_at_start = 1 needs periodic checks: set "
            "evaluation.check_episodes to a value in [1, 10000] (e.g. 8)"
        )
    from experiments.avoidance.build import build_params

    build_params(cfg, check_only=True)


def _check_init(c: dict) -> None:
    """The keys of ``controller.init`` that only make sense together."""
    init, rules = c["init"], c["rules"]
    if init == "rules" and rules is None:
        raise ConfigError(
            "controller.init = 'rules' needs controller.rules: a rules JSON file (--rules FILE; "
            "shipped: experiments.avoidance.rules_path('labmate'))"
        )
    if init != "rules" and rules is not None:
        raise ConfigError(
            f"controller.rules = {rules!r} is only read with controller.init = 'rules', not "
            f"{init!r}: set controller.init = 'rules' (--rules FILE does both) or "
            "controller.rules = null"
        )
    if init != "pretrained" and c["pretrain_networks"] != 1:
        raise ConfigError(
            f"controller.pretrain_networks = {c['pretrain_networks']} is only read with "
            f"controller.init = 'pretrained', not {init!r}: set controller.init = 'pretrained' "
            "or controller.pretrain_networks = 1"
        )
    if init == "pretrained" and c["pretrain_units"] > c["n_max"]:
        raise ConfigError(
            f"controller.pretrain_units = {c['pretrain_units']} is out of range: must be <= "
            f"controller.n_max = {c['n_max']}"
        )


def _check(key: Key, v) -> None:
    # every key holds one value: a list would reach the libraries as a batch of
    # hyper-parameters and fail at trace time (or broadcast silently); sweeps are
    # experiments.sweep's job (--grid)
    if isinstance(v, list | tuple | dict):
        raise ConfigError(
            f"{key.dotted} = {json.dumps(v)} must be a single value, not a "
            f"{type(v).__name__} (sweep values with python -m experiments.sweep --grid)"
        )
    if v is None and key.optional:
        return
    if key.kind == "int":
        lo, hi = key.range[:2]
        check_int(key.dotted, v, lo=lo, hi=hi)
    elif key.kind == "choice":
        check_choice(key.dotted, v, key.choices)
    elif key.kind == "path":
        if not isinstance(v, str):
            what = {"controller.rules": "rules", "run.train_family": "family"}.get(
                key.dotted, "world"
            )
            raise ConfigError(f"{key.dotted} must be a path to a {what} JSON file, got {v!r}")
    elif key.checked_by is None:
        lo, hi, lo_open, hi_open = key.range
        check_real(key.dotted, v, lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open)


@dataclasses.dataclass(frozen=True)
class Static:
    """Everything that fixes shapes or the compiled program (the static keys, plus how the
    runs are batched)."""

    n_seeds: int
    trials: int
    chunk_steps: int
    eval_steps: int
    n_max: int
    kohonen: str
    max_segments: int
    cull_slots: int = 0  # per-robot wall culling (run.cull_slots, SimConfig.cull_slots)
    check_episodes: int = 0  # > 0: the carry holds a per-run "frozen" flag (early stopping)
    lateral: str = "dense"  # the controller's lateral storage (controller.lateral)
    max_degree: int = 16  # K of controller.lateral = "lists"
    # > 0: training across a stack of this many rooms (run.train_family): the carry holds each
    # run's room index and the parameters the stack (``params["rooms"]``); 0: one world
    train_rooms: int = 0
    room_trials: int = 1  # trials per room (run.room_trials)
    # [decision] False: one set of hyper-parameters shared by every seed (broadcast, in_axes
    # None). True: every leaf of the traced parameters has a leading run axis (a sweep: grid
    # points x seeds flattened into one batch), vmapped with in_axes 0.
    batched: bool = False
    # [decision] With ``batched``: the leaves of the traced parameters that every run shares
    # (key paths as ``jax.tree_util.keystr`` writes them from the root, e.g. "['sim_train']
    # .world.walls"); they have no run axis and are broadcast (in_axes None), as in a single
    # run. A sweep shares every leaf that no grid point (of its part) changes: with per-run
    # copies of the worlds and of the fixed hyper-parameters a training chunk of a sonar
    # sweep took 12 % and its evaluation 38 % longer than a plain run of the same batch;
    # shared, 3 % and 19 % (192 runs, one device; `python -m experiments.bench.train --grid
    # ... --ab`).
    shared_params: tuple[str, ...] = ()
    # > 1: the run axis is split over this many local devices with ``jax.shard_map``; each
    # device runs its own slice (no communication: runs are independent).
    n_devices: int = 1


def static_of(cfg: dict) -> Static:
    r, c = cfg["run"], cfg["controller"]
    return Static(
        n_seeds=r["seeds"],
        trials=r["trials"],
        chunk_steps=r["chunk_steps"],
        eval_steps=r["eval_steps"],
        n_max=c["n_max"],
        kohonen=c["kohonen"],
        lateral=c["lateral"],
        max_degree=c["max_degree"],
        max_segments=r["max_segments"],
        cull_slots=r["cull_slots"],
        check_episodes=cfg["evaluation"]["check_episodes"],
        train_rooms=r["train_rooms"] if r["train_family"] is not None else 0,
        room_trials=r["room_trials"],
    )
