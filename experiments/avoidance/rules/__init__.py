"""Prior knowledge as fuzzy rule files (paper §2.3): the controller's first rules from JSON.

A DCS unit *is* a zero-order Sugeno rule (§2.3), so a rule base written by hand is a network:
``controller.init = "rules"`` with ``controller.rules = FILE`` (or ``--rules FILE``) starts
REINFORCE from the rules in ``FILE`` instead of eq. (16)'s single rule. The file holds a JSON
list of records in the fuzzy export format of :meth:`dcsjax.fuzzy.RuleTable.to_records`, one
per rule, with the controller's three output leaves (eq. 9)::

    {"description": "free ahead -> forward",
     "if": [2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0],             # sonars 0-7 (m)
     "then": {"mu": [0.3, 0.0],                                 # (v m/s, omega rad/s)
              "sigma": [0.1, 0.3],                              # certainties (eq. 10)
              "value": 0.0}}                                    # the critic's V

``neighbours``/``links``, ``resource``, ``rule`` and ``unit`` are read as the export writes them
(an exported controller round-trips with its lateral connections); a file without any
``neighbours`` connects every rule with every other (the unrestricted Sugeno controller,
:func:`dcsjax.fuzzy.rules_to_network`'s ``connect="all"``; the Hebbian rule then prunes it).
``description`` (text) is this module's addition to the format **[decision]**: it documents a
hand-written rule and is dropped before the import.

Sonar order (``sim.DEFAULT_MOUNTS``): 0-3 on the front edge at +30, +10, -10, -30 degrees (0 is
front-left, 3 front-right), 4 right side, 5 rear right, 6 rear left, 7 left side. Readings are
distances in ``[x_min, x_max]`` = ``[0.2, 2.0]`` m; ``x_max`` is also the free-space (time-out)
reading. ``omega > 0`` turns left (counter-clockwise).

Shipped rule bases (:func:`rules_path`): ``labmate`` — nine rules for the simulated Labmate,
documented rule by rule in the file's ``description`` fields and in ``rules/README.md``.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from dcsjax.fuzzy import RuleTable, rules_to_network
from dcsjax.network import DCSConfig, DCSState
from dcsjax.validation import ConfigError, check_keys

RULES_DIR = Path(__file__).resolve().parent
# the keys of RuleTable.to_records, plus the description of a hand-written rule
RECORD_KEYS = ("rule", "unit", "if", "then", "neighbours", "links", "resource", "description")
LEAVES = ("mu", "sigma", "value")


def available() -> list[str]:
    """The names of the shipped rule bases (``rules/*.json``)."""
    return sorted(p.stem for p in RULES_DIR.glob("*.json"))


def rules_path(name: str) -> Path:
    """The file of a shipped rule base, e.g. ``rules_path("labmate")`` (installed as package
    data, so it works outside the checkout)."""
    names = available()
    if name not in names:
        raise ConfigError(f"no shipped rule base {name!r}: choose one of {names}")
    return RULES_DIR / f"{name}.json"


@dataclasses.dataclass(frozen=True)
class RuleBase:
    """A validated rules file: the :class:`~dcsjax.fuzzy.RuleTable`, how its rules are
    connected (``"given"``: the file's links; ``"all"``: every pair) and each rule's
    description ("" where the file gives none)."""

    path: str
    table: RuleTable
    connect: str
    descriptions: tuple[str, ...]

    def __len__(self) -> int:
        return len(self.table)

    def network(self, config: DCSConfig) -> DCSState:
        """The rules as the first units of a network of shape ``config`` (outside jit)."""
        try:
            return rules_to_network(config, self.table, connect=self.connect)
        except ConfigError as e:
            raise ConfigError(f"{self.path}: {e}") from None


def load_rules(
    path,
    *,
    n_inputs: int,
    n_max: int,
    sigma_max: float | None = None,
    value_bound: float | None = None,
    action_dim: int = 2,
) -> RuleBase:
    """Read and validate a rules file for a controller with ``n_inputs`` sonars, room for
    ``n_max`` rules and actions of ``action_dim`` components (outside jit, before anything
    compiles).

    Every problem is one :class:`ConfigError` naming the file, the rule (its index in the
    list) and the field: a missing or unreadable file, bad JSON, not a list, an empty list,
    more rules than ``n_max``, an unknown key (with a "did you mean"), an antecedent that is not
    ``n_inputs`` finite readings ``>= 0``, a consequent that is not exactly ``mu``, ``sigma``,
    ``value`` of the right shapes, a non-finite value, ``sigma <= 0`` or above ``sigma_max``
    (the agent would be flagged diverged at its first step), ``|value|`` above
    ``value_bound`` (likewise), and whatever :meth:`RuleTable.from_records` refuses
    (neighbours, links, resource, unit).
    """
    where = str(path)
    records = _read_json(Path(path))
    if not isinstance(records, list):
        raise ConfigError(
            f"{where}: a rules file holds a JSON list of rules "
            "[{'if': [...], 'then': {'mu': ..., 'sigma': ..., 'value': ...}}, ...], got "
            f"{type(records).__name__}"
        )
    if not records:
        raise ConfigError(f"{where}: the rules file holds no rule")
    if len(records) > n_max:
        raise ConfigError(
            f"{where}: {len(records)} rules do not fit the controller: controller.n_max = {n_max}"
        )
    descriptions, stripped = [], []
    for r, rec in enumerate(records):
        head = f"{where}: rule {r}"
        if not isinstance(rec, Mapping):
            raise ConfigError(f"{head} must be a record {{'if': [...], 'then': {{...}}}}")
        check_keys(head, rec.keys(), RECORD_KEYS)
        desc = rec.get("description", "")
        if not isinstance(desc, str):
            raise ConfigError(f"{head} 'description' must be text, got {desc!r}")
        descriptions.append(desc)
        for need in ("if", "then"):
            if need not in rec:
                raise ConfigError(f"{head}: missing key {need!r}")
        _numbers(f"{head} 'if'", rec["if"], (n_inputs,), "sonar readings (m)", lo=0.0)
        then = rec["then"]
        if not isinstance(then, Mapping):
            raise ConfigError(f"{head} 'then' must map {list(LEAVES)} to values, got {then!r}")
        check_keys(f"{head} 'then'", then.keys(), LEAVES)
        for leaf in LEAVES:
            if leaf not in then:
                raise ConfigError(f"{head} 'then': missing {leaf!r} (needed: {list(LEAVES)})")
        name = f"{head} 'then'['mu']"
        _numbers(name, then["mu"], (action_dim,), "(v m/s, omega rad/s)")
        name = f"{head} 'then'['sigma']"
        sig = _numbers(name, then["sigma"], (action_dim,), "certainties (sigma_v, sigma_omega)")
        if np.any(sig <= 0):
            raise ConfigError(f"{name} = {sig.tolist()} is out of range: must be > 0")
        if sigma_max is not None and np.any(sig > sigma_max):
            raise ConfigError(
                f"{name} = {sig.tolist()} is out of range: must be <= reinforce.sigma_max = "
                f"{sigma_max} (above it the agent is flagged diverged)"
            )
        name = f"{head} 'then'['value']"
        val = _numbers(name, then["value"], (), "the critic's value V")
        if value_bound is not None and abs(float(val)) > value_bound:
            raise ConfigError(
                f"{name} = {float(val)} is out of range: |value| must be <= "
                f"reinforce.value_bound = {value_bound} (above it the agent is flagged diverged)"
            )
        stripped.append({k: v for k, v in rec.items() if k != "description"})
    try:
        table = RuleTable.from_records(stripped)
    except ConfigError as e:
        raise ConfigError(f"{where}: {e}") from None
    # [decision] hand-written rules (no neighbours anywhere) are connected all to all, as
    # ReinforceDCS.init(rules=...) does; a file with links (an export) keeps them
    connect = "given" if any("neighbours" in rec for rec in records) else "all"
    return RuleBase(where, table, connect, tuple(descriptions))


def _read_json(path: Path):
    if not path.exists():
        raise ConfigError(f"{path}: no such rules file")
    try:
        # NaN/Infinity literals parse, so that validation names them
        return json.loads(path.read_bytes().decode("utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ConfigError(f"{path}: not valid JSON: {e}") from None
    except OSError as e:  # a directory, unreadable
        raise ConfigError(f"{path}: cannot read the rules file: {e.strerror or e}") from None


def _numbers(name: str, value, shape: tuple, what: str, lo: float | None = None) -> np.ndarray:
    """``value`` as finite float64 numbers of ``shape`` (``lo``: a lower bound)."""
    want = f"{shape[0]} numbers" if shape else "one number"
    wrong = f"{name} must be {want} ({what}), got {json.dumps(value)[:80]}"
    flat = value if shape else [value]
    if not isinstance(flat, list) or not all(
        isinstance(x, int | float) and not isinstance(x, bool) for x in flat
    ):
        raise ConfigError(wrong)
    if len(flat) != (shape[0] if shape else 1):
        raise ConfigError(f"{name} has {len(flat)} entries: must be {want} ({what})")
    arr = np.asarray(flat, np.float64)
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{name} = {_show(arr)} is not finite")
    big = float(np.finfo(np.float32).max)
    if np.any(np.abs(arr) > big):
        raise ConfigError(f"{name} = {_show(arr)} overflows float32 (|x| <= {big:.3g})")
    if lo is not None and np.any(arr < lo):
        raise ConfigError(f"{name} = {_show(arr)} is out of range: must be >= {lo}")
    return arr.reshape(shape)


def _show(arr: np.ndarray) -> str:
    return json.dumps(arr.tolist())  # NaN and Infinity as JSON writes them


__all__ = ["RECORD_KEYS", "RULES_DIR", "RuleBase", "available", "load_rules", "rules_path"]
