"""The fuzzy view of a DCS (paper §2.3): units are zero-order Sugeno rules.

Unit ``j`` reads as the rule

    IF s₁ ≈ e_j1 ∧ … ∧ s_D ≈ e_jD THEN y = θ_j

with Gaussian memberships ``μ_jk(s_k) = exp(−(s_k − e_jk)²/d²)`` of the uniform width ``d``,
the product t-norm (so the rule's firing strength is ``rbf_j(s)`` of eq. 8) and weighted-average
defuzzification (eq. 1) — *restricted* to the rules in the best matching rule's neighbourhood.

* **Import** (prior knowledge, e.g. eq. 16): :func:`rules_to_network` turns a :class:`RuleTable`
  (or a list of :class:`FuzzyRule`) into a network.
* **Export** (interpretation): :func:`export_rules` turns a trained network into a
  :class:`RuleTable` with a text form (:meth:`RuleTable.to_text`) and a structured, JSON-ready
  form (:meth:`RuleTable.to_records`); a leaf such as the controller's ``sigma`` can be shown as
  each rule's *certainty* (paper §3.2).
* :func:`sugeno` evaluates a rule table directly in NumPy, as a fuzzy controller would — an
  independent check that the DCS forward pass *is* that controller.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from dcsjax import network as net
from dcsjax.validation import ConfigError, check_choice, check_keys, check_real, check_shape


@dataclasses.dataclass(frozen=True)
class FuzzyRule:
    """One zero-order Sugeno rule: antecedent centers and consequent values per output leaf."""

    antecedent: Sequence[float]
    consequent: Mapping[str, Any]


@dataclasses.dataclass
class RuleTable:
    """A rule base in structured form.

    Fields: ``antecedents f64[R, D]``, ``consequents {leaf: f64[R, *shape]}``, ``links
    f64[R, R]`` (``links[i, j]``: strength of the lateral connection from rule *i* to rule *j*;
    the neighbourhood of rule *i* is ``{i} ∪ {j : links[i, j] > 0}``), ``resource f64[R]``, and
    ``units`` (the network slot each rule came from, for export).
    """

    antecedents: np.ndarray
    consequents: dict
    links: np.ndarray
    resource: np.ndarray
    units: np.ndarray

    def __len__(self) -> int:
        return len(self.antecedents)

    def to_records(self) -> list[dict]:
        """One JSON-ready dict per rule: ``rule``, ``unit``, ``if``, ``then``, ``neighbours``,
        ``links`` and ``resource``."""
        recs = []
        for r in range(len(self)):
            nb = np.flatnonzero(self.links[r] > 0)
            recs.append(
                {
                    "rule": r,
                    "unit": int(self.units[r]),
                    "if": self.antecedents[r].tolist(),
                    "then": {k: np.asarray(v[r]).tolist() for k, v in self.consequents.items()},
                    "neighbours": nb.tolist(),
                    "links": self.links[r, nb].tolist(),
                    "resource": float(self.resource[r]),
                }
            )
        return recs

    def to_json(self) -> str:
        return json.dumps(self.to_records(), indent=1)

    @classmethod
    def from_records(cls, records: Sequence[Mapping]) -> RuleTable:
        """Inverse of :meth:`to_records` (``unit``, ``neighbours``/``links``, ``resource``
        optional). Validates keys, shapes and finiteness."""
        if isinstance(records, str | bytes | Mapping) or not isinstance(records, Sequence):
            raise ConfigError(
                f"rules must be a list of records {{'if': [...], 'then': {{...}}}}, got "
                f"{type(records).__name__}"
            )
        if len(records) == 0:
            raise ConfigError("rule table is empty")
        allowed = ["rule", "unit", "if", "then", "neighbours", "links", "resource"]
        ante, cons, res, units = [], {}, [], []
        n = len(records)
        links = np.zeros((n, n))
        for r, rec in enumerate(records):
            if not isinstance(rec, Mapping):
                raise ConfigError(f"rule {r} must be a record {{'if': [...], 'then': {{...}}}}")
            check_keys(f"rule {r}", rec.keys(), allowed)
            for need in ("if", "then"):
                if need not in rec:
                    raise ConfigError(f"rule {r}: missing key {need!r}")
            if not isinstance(rec["then"], Mapping):
                raise ConfigError(f"rule {r}: 'then' must map output leaves to values")
            ante.append(check_shape(f"rule {r} 'if'", rec["if"], (None,)))
            for k, v in rec["then"].items():
                cons.setdefault(k, []).append(_finite(f"rule {r} 'then'[{k!r}]", v))
            nb = rec.get("neighbours", [])
            if not isinstance(nb, Sequence) or isinstance(nb, str | bytes):
                raise ConfigError(f"rule {r}: 'neighbours' must be a list of rule indices")
            st = rec.get("links", [1.0] * len(nb))
            if not isinstance(st, Sequence) or isinstance(st, str | bytes):
                raise ConfigError(f"rule {r}: 'links' must be a list of strengths")
            if len(st) != len(nb):
                raise ConfigError(f"rule {r}: 'links' and 'neighbours' differ in length")
            for j, w in zip(nb, st):
                ok = isinstance(j, int | np.integer) and not isinstance(j, bool | np.bool_)
                if not (ok and 0 <= j < n and j != r):
                    raise ConfigError(f"rule {r}: neighbour {j!r} is not another rule's index")
                check_real(f"rule {r} 'links' (to rule {j})", w)  # >= 0: from_prototypes
                links[r, j] = w
            resource = rec.get("resource", 0.0)
            check_real(f"rule {r} 'resource'", resource, lo=0.0)
            if np.ndim(resource):
                raise ConfigError(f"rule {r} 'resource' = {resource!r} must be one number")
            res.append(float(resource))
            unit = rec.get("unit", r)
            if not isinstance(unit, int | np.integer) or isinstance(unit, bool | np.bool_):
                raise ConfigError(f"rule {r} 'unit' = {unit!r} must be an integer")
            units.append(int(unit))
        dims = {a.shape for a in ante}
        if len(dims) != 1 or len(next(iter(dims))) != 1:
            raise ConfigError(f"rule antecedents have inconsistent shapes {sorted(dims)}")
        for k, v in cons.items():
            if len(v) != n or len({a.shape for a in v}) != 1:
                raise ConfigError(f"consequent {k!r} is missing or has inconsistent shapes")
        return cls(
            antecedents=np.stack(ante),
            consequents={k: np.stack(v) for k, v in cons.items()},
            links=links,
            resource=np.asarray(res),
            units=np.asarray(units),
        )

    @classmethod
    def from_rules(cls, rules: Sequence[FuzzyRule]) -> RuleTable:
        """A table from :class:`FuzzyRule` objects (no links: see :func:`rules_to_network`)."""
        return cls.from_records([{"if": r.antecedent, "then": r.consequent} for r in rules])

    def to_text(
        self,
        input_names: Sequence[str] | None = None,
        output_names: Mapping[str, Sequence[str]] | None = None,
        certainty: Mapping[str, str] | None = None,
        digits: int = 3,
    ) -> str:
        """A readable rule table, one rule per line::

            R0: IF s0≈2.000 ∧ s1≈2.000 THEN v≈0.300 (σ=0.050) ∧ ω≈0.000 (σ=0.050) ; V=0.00

        ``certainty`` maps a consequent leaf to the leaf holding its certainty, e.g.
        ``{"mu": "sigma"}``; certainty leaves are then shown in brackets, not as consequents.
        ``output_names`` names the components of vector leaves, e.g. ``{"mu": ["v", "ω"]}``.
        """
        dim = self.antecedents.shape[1]
        names = list(input_names) if input_names is not None else [f"s{k}" for k in range(dim)]
        if len(names) != dim:
            raise ConfigError(f"to_text: {len(names)} input names for {dim} inputs")
        certainty = dict(certainty or {})
        check_keys("to_text certainty", certainty.keys(), self.consequents.keys())
        check_keys("to_text certainty values", certainty.values(), self.consequents.keys())
        output_names = dict(output_names or {})
        f = f"{{:.{digits}f}}"
        lines = []
        for r in range(len(self)):
            ante = " ∧ ".join(f"{n}≈{f.format(v)}" for n, v in zip(names, self.antecedents[r]))
            parts = []
            for leaf, vals in self.consequents.items():
                if leaf in certainty.values():
                    continue
                v = np.atleast_1d(vals[r])
                comp = output_names.get(
                    leaf, [leaf] if v.size == 1 else [f"{leaf}{k}" for k in range(v.size)]
                )
                cert = (
                    np.atleast_1d(self.consequents[certainty[leaf]][r])
                    if leaf in certainty
                    else None
                )
                for k, (cn, cv) in enumerate(zip(comp, v)):
                    s = f"{cn}≈{f.format(cv)}"
                    if cert is not None:
                        s += f" (σ={f.format(cert[k])})"
                    parts.append(s)
            nb = np.flatnonzero(self.links[r] > 0)
            tail = f"   [neighbours: {', '.join(f'R{j}' for j in nb)}]" if nb.size else ""
            lines.append(f"R{r}: IF {ante} THEN {' ∧ '.join(parts)}{tail}")
        return "\n".join(lines)


def _finite(name: str, value) -> np.ndarray:
    """Finite numbers of any shape (validated flat, returned in the given shape)."""
    try:
        raw = np.asarray(value)
    except ValueError:
        raise ConfigError(f"{name} is not a regular array of numbers") from None
    return check_shape(name, raw.reshape(-1), (None,)).reshape(raw.shape)


def export_rules(state: net.DCSState) -> RuleTable:
    """The active units of a (trained) network as a :class:`RuleTable` (host-side)."""
    idx = np.flatnonzero(np.asarray(state.active))
    lat = np.asarray(state.lateral, np.float64)[np.ix_(idx, idx)]
    return RuleTable(
        antecedents=np.asarray(state.centers, np.float64)[idx],
        consequents={k: np.asarray(v, np.float64)[idx] for k, v in state.outputs.items()},
        links=lat,
        resource=np.asarray(state.resource, np.float64)[idx],
        units=idx,
    )


CONNECT = ("given", "all", "none")


def rules_to_network(
    config: net.DCSConfig,
    rules: RuleTable | Sequence[FuzzyRule] | Sequence[Mapping],
    connect: str = "given",
) -> net.DCSState:
    """Build a network from a rule base (prior knowledge; validated, outside jit).

    ``connect``: ``"given"`` uses the table's links (an exported table round-trips exactly);
    ``"all"`` connects every pair of rules, so each rule's neighbourhood is the whole rule base
    and the network starts as the *unrestricted* Sugeno controller (the Hebbian rule then
    prunes it) **[decision: default for hand-written rules without links]**; ``"none"`` leaves
    every rule alone in its neighbourhood.
    """
    check_choice("rules_to_network connect", connect, CONNECT)
    if not isinstance(config, net.DCSConfig):
        raise ConfigError(f"rules_to_network: config must be a DCSConfig, got {config!r}")
    if isinstance(rules, RuleTable):
        table = rules
    elif isinstance(rules, Sequence) and len(rules) and isinstance(rules[0], FuzzyRule):
        table = RuleTable.from_rules(rules)
    else:
        table = RuleTable.from_records(rules)
    r = len(table)
    if table.antecedents.shape[1] != config.dim:
        raise ConfigError(
            f"rules have {table.antecedents.shape[1]} inputs but the network has dim={config.dim}"
        )
    check_keys("rule consequents", table.consequents.keys(), config.output_shapes.keys())
    for leaf, shape in config.outputs:
        if leaf not in table.consequents:
            raise ConfigError(
                f"rules lack consequent {leaf!r} (needed: {list(config.output_shapes)})"
            )
        check_shape(f"rule consequent {leaf!r}", table.consequents[leaf], (r, *shape))
    links = {"given": table.links, "all": np.ones((r, r)), "none": np.zeros((r, r))}[connect]
    return net.from_prototypes(config, table.antecedents, table.consequents, links, table.resource)


def sugeno(table: RuleTable, x: np.ndarray, d: float) -> dict:
    """Evaluate the rule base as a zero-order Sugeno controller restricted to the best matching
    rule's neighbourhood (NumPy, float64): product of Gaussian memberships, weighted average."""
    x = np.asarray(x, np.float64)
    log_memb = -((x[None, :] - table.antecedents) ** 2) / d**2  # [R, D] log memberships
    log_strength = log_memb.sum(axis=1)  # product t-norm, in logs
    best = int(np.argmax(log_strength))  # the best matching rule
    fire = np.zeros(len(table), bool)
    fire[best] = True
    fire |= table.links[best] > 0
    # weights relative to the best rule's strength (a common factor cancels in the average)
    w = np.where(fire, np.exp(log_strength - log_strength[best]), 0.0)
    return {k: np.tensordot(w, v, axes=1) / w.sum() for k, v in table.consequents.items()}
