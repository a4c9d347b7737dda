"""The fuzzy view (paper §2.3, docs/design.md §3): rule export/import and the Sugeno controller.

Independent truths used here: the original network's arrays (round trips), a hand-written
NumPy weighted average over *all* rules (``connect="all"``), the rules' own consequents at
their antecedents (with a tolerance derived from the overlap of the Gaussians) and the
NumPy float64 Sugeno controller :func:`dcsjax.fuzzy.sugeno` (checked against the hand-written
average first, then compared with the float32 JAX forward pass).
"""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dcsjax
from dcsjax import fuzzy
from dcsjax import network as net
from dcsjax.fuzzy import FuzzyRule, RuleTable, export_rules, rules_to_network
from dcsjax.validation import ConfigError

EPS32 = float(np.finfo(np.float32).eps)
LEAVES = {"mu": 2, "sigma": 2, "value": ()}
CFG2 = net.DCSConfig(n_max=40, dim=2, outputs={"y": 1})
CFG8 = net.DCSConfig(n_max=3, dim=8, outputs=LEAVES)


def _random_network(seed: int, k: int = 7, n_max: int = 10, dim: int = 3):
    rng = np.random.default_rng(seed)
    config = net.DCSConfig(n_max=n_max, dim=dim, outputs=LEAVES)
    centers = rng.uniform(-1.0, 1.0, (k, dim))
    outputs = {
        "mu": rng.normal(size=(k, 2)),
        "sigma": rng.uniform(0.01, 0.5, (k, 2)),
        "value": rng.normal(size=(k,)),
    }
    lateral = rng.uniform(0.05, 1.0, (k, k))
    lateral[rng.random((k, k)) < 0.5] = 0.0  # some zero, non-symmetric
    np.fill_diagonal(lateral, 0.0)
    resource = rng.uniform(0.0, 2.0, (k,))
    state = net.from_prototypes(config, centers, outputs, lateral, resource)
    return config, state, (centers, outputs, lateral, resource)


def _assert_states_equal(a: net.DCSState, b: net.DCSState):
    np.testing.assert_array_equal(np.asarray(a.active), np.asarray(b.active))
    for name in ("centers", "lateral", "resource"):
        np.testing.assert_allclose(
            np.asarray(getattr(a, name)), np.asarray(getattr(b, name)), rtol=0, atol=0
        )
    assert set(a.outputs) == set(b.outputs)
    for k in a.outputs:
        np.testing.assert_allclose(np.asarray(a.outputs[k]), np.asarray(b.outputs[k]), 0, 0)


def _hand_average(centers, consequent, x, d, members=None):
    """Weighted average of the rules' consequents with Gaussian product memberships."""
    centers = np.asarray(centers, np.float64)
    sq = np.sum((np.asarray(x, np.float64) - centers) ** 2, axis=1)
    w = np.exp(-(sq - sq.min()) / d**2)
    if members is not None:
        w = np.where(members, w, 0.0)
    return np.tensordot(w, np.asarray(consequent, np.float64), axes=1) / w.sum()


_batched = jax.jit(jax.vmap(net.predict, in_axes=(None, 0, None)))
_single = jax.jit(net.predict)


def _predict_batch(state, xs, params):
    return _batched(state, jnp.asarray(xs, jnp.float32), params)


# --------------------------------------------------------------------------------------------
# Round trips
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1])
def test_round_trip_prototypes_through_json(seed):
    config, state, (centers, outputs, lateral, resource) = _random_network(seed)
    # the original is what we gave from_prototypes (independent truth for the export)
    k = len(centers)
    np.testing.assert_allclose(np.asarray(state.centers[:k]), centers, rtol=1e-6, atol=1e-7)
    table = export_rules(state)
    assert len(table) == k
    np.testing.assert_array_equal(table.units, np.arange(k))
    np.testing.assert_allclose(table.links, lateral.astype(np.float32))
    recs = json.loads(json.dumps(table.to_records()))
    # neighbours of rule r are exactly the non-zero entries of row r
    for r, rec in enumerate(recs):
        assert rec["neighbours"] == np.flatnonzero(lateral[r]).tolist()
        assert len(rec["links"]) == len(rec["neighbours"])
    back = rules_to_network(config, RuleTable.from_records(recs), connect="given")
    _assert_states_equal(state, back)
    # also through to_json
    back2 = rules_to_network(config, RuleTable.from_records(json.loads(table.to_json())))
    _assert_states_equal(state, back2)

    params = net.DCSParams.create(d=0.4)
    xs = np.random.default_rng(seed + 100).uniform(-1.5, 1.5, (64, config.dim))
    p0 = _predict_batch(state, xs, params)
    p1 = _predict_batch(back, xs, params)
    for leaf in LEAVES:
        np.testing.assert_array_equal(np.asarray(p0[leaf]), np.asarray(p1[leaf]))


@pytest.fixture(scope="module")
def trained():
    """A Supervised DCS trained briefly on y = sin(3 x0) cos(2 x1)."""
    config = CFG2
    learner = dcsjax.Supervised(config)
    params = dcsjax.SupervisedParams.create(
        learning_rate=0.3,
        insert_interval=20.0,
        dcs=net.DCSParams.create(d=0.25, act_threshold=0.3, err_threshold=0.5),
    )
    rng = np.random.default_rng(3)
    xs = rng.uniform(-1.0, 1.0, (600, 2)).astype(np.float32)
    ys = (np.sin(3 * xs[:, 0]) * np.cos(2 * xs[:, 1]))[:, None].astype(np.float32)
    state, _ = jax.jit(learner.fit)(learner.init(), jnp.asarray(xs), jnp.asarray(ys), params)
    return config, learner, params, state


def test_trained_network_has_structure(trained):
    _, _, _, st = trained
    n = int(st.net.n_units)
    assert 5 <= n <= 40
    lat = np.asarray(st.net.lateral)[:n, :n]
    assert np.count_nonzero(lat) >= n  # real lateral structure
    assert not np.allclose(lat, lat.T)  # non-symmetric after decay (eq. 4 with forgetting)


def test_round_trip_trained_network(trained):
    config, learner, params, st = trained
    table = export_rules(st.net)
    assert len(table) == int(st.net.n_units)
    recs = json.loads(json.dumps(table.to_records()))
    back = rules_to_network(config, RuleTable.from_records(recs), connect="given")
    _assert_states_equal(st.net, back)
    xs = np.random.default_rng(7).uniform(-1.2, 1.2, (200, 2)).astype(np.float32)
    p0 = np.asarray(jax.jit(learner.predict)(st, jnp.asarray(xs), params))
    p1 = np.asarray(_predict_batch(back, xs, params.dcs)["y"])
    assert p0.shape == (200, 1)
    np.testing.assert_array_equal(p0, p1)


# --------------------------------------------------------------------------------------------
# The DCS forward pass is the Sugeno controller
# --------------------------------------------------------------------------------------------


def test_sugeno_matches_hand_average():
    """sugeno() itself against an independent NumPy average over Nh(best rule)."""
    _, state, (centers, outputs, lateral, _) = _random_network(5)
    table = export_rules(state)
    rng = np.random.default_rng(11)
    d = 0.5
    c32 = np.asarray(state.centers, np.float64)[: len(centers)]
    for x in rng.uniform(-1.5, 1.5, (30, 3)):
        sq = np.sum((x - c32) ** 2, axis=1)
        best = int(np.argmin(sq))
        members = (lateral[best] > 0) | (np.arange(len(c32)) == best)
        got = fuzzy.sugeno(table, x, d)
        for leaf in LEAVES:
            want = _hand_average(c32, table.consequents[leaf], x, d, members)
            np.testing.assert_allclose(got[leaf], want, rtol=1e-12, atol=1e-12)


def _far_inputs(rng, centers, n, dist):
    """Points ``dist`` away from the centroid in random directions (far from every center)."""
    u = rng.normal(size=(n, centers.shape[1]))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return centers.mean(0) + dist * u


@pytest.mark.parametrize("source", ["random", "trained"])
def test_sugeno_equals_network_predict(source, trained):
    if source == "random":
        _, state, _ = _random_network(9)
        d = 0.45
        leaves = list(LEAVES)
    else:
        _, _, sparams, st = trained
        state, d, leaves = st.net, float(sparams.dcs.d), ["y"]
    params = net.DCSParams.create(d=d)
    table = export_rules(state)
    rng = np.random.default_rng(21)
    dim = table.antecedents.shape[1]
    near = rng.uniform(-1.5, 1.5, (200, dim))
    far = _far_inputs(rng, table.antecedents, 40, 50.0)
    xs = np.concatenate([near, far]).astype(np.float32)
    # naive exp(-||x-e||²/d²) underflows to exactly 0 for every rule at the far inputs
    sq_far = ((xs[200:, None, :].astype(np.float64) - table.antecedents) ** 2).sum(-1)
    assert np.all(np.exp(-sq_far / d**2) == 0.0)

    pred = _predict_batch(state, xs, params)
    for leaf in leaves:
        cons = table.consequents[leaf]
        spread = float(cons.max() - cons.min())
        for i, x in enumerate(xs.astype(np.float64)):
            want = fuzzy.sugeno(table, x, d)[leaf]
            got = np.asarray(pred[leaf][i], np.float64)
            assert np.all(np.isfinite(got))
            # float32 error of ||x-e||² (≈ (D+2)·eps·max sq) enters the logits divided by d²;
            # a logit error δ moves a weighted average by at most δ·(max θ − min θ).
            max_sq = float(np.max(np.sum((x - table.antecedents) ** 2, axis=1)))
            delta = 2 * (dim + 2) * EPS32 * max_sq / d**2
            tol = delta * spread + 8 * EPS32 * max(1.0, float(np.abs(cons).max()))
            np.testing.assert_allclose(got, want, rtol=0, atol=tol, err_msg=f"{leaf} at {x}")


def test_far_input_gives_bmu_consequent():
    """50 units away along an axis the bmu dominates: output is the bmu's consequent, finite."""
    config = CFG2  # same shapes as the trained network: no extra compilation
    centers = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    ys = np.array([[1.0], [2.0], [3.0]])
    lat = np.ones((3, 3))
    state = net.from_prototypes(config, centers, {"y": ys}, lat)
    params = net.DCSParams.create(d=0.2)
    out = _single(state, jnp.array([51.0, 0.0]), params)["y"]
    # weights: unit 1 → 1, unit 0 → exp(-(51²-50²)/0.04) = exp(-2525) = 0, unit 2 likewise
    np.testing.assert_allclose(np.asarray(out), [2.0], rtol=0, atol=0)
    out = _single(state, jnp.array([-0.5, 60.0]), params)["y"]
    np.testing.assert_allclose(np.asarray(out), [3.0], rtol=0, atol=0)


# --------------------------------------------------------------------------------------------
# Prior knowledge: rules → network
# --------------------------------------------------------------------------------------------


def _prior_rules():
    ante = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [2.0, 0.5]])
    mu = np.array([[0.3, 0.0], [0.1, -0.4], [0.2, 0.4], [-0.3, 0.0], [0.5, 0.5]])
    val = np.array([1.0, -2.0, 0.5, 3.0, 0.0])
    rules = [
        FuzzyRule(antecedent=list(a), consequent={"mu": list(m), "value": float(v)})
        for a, m, v in zip(ante, mu, val)
    ]
    config = net.DCSConfig(n_max=8, dim=2, outputs={"mu": 2, "value": ()})
    return config, rules, ante, {"mu": mu, "value": val}


def test_prior_rules_all_at_antecedents():
    config, rules, ante, cons = _prior_rules()
    state = rules_to_network(config, rules, connect="all")
    assert int(state.n_units) == len(rules)
    lat = np.asarray(state.lateral)[:5, :5]
    np.testing.assert_array_equal(lat, 1.0 - np.eye(5))
    d = 0.25
    params = net.DCSParams.create(d=d)
    # minimum separation between antecedents bounds every other rule's weight at a rule's
    # antecedent: w_j ≤ exp(-s²/d²); the output moves from θ_i by ≤ Σ_j w_j |θ_j − θ_i|.
    sep = min(np.linalg.norm(a - b) for i, a in enumerate(ante) for b in ante[i + 1 :])
    w_max = np.exp(-(sep**2) / d**2)
    pred = _predict_batch(state, ante, params)
    for i, a in enumerate(ante):
        out = {k: v[i] for k, v in pred.items()}
        for leaf, c in cons.items():
            tol = (len(ante) - 1) * w_max * np.max(np.abs(c - c[i])) + 8 * EPS32 * np.abs(c).max()
            np.testing.assert_allclose(np.asarray(out[leaf]), c[i], rtol=0, atol=tol)
            # and exact weighted average over ALL rules (float32 tolerance)
            want = _hand_average(ante, c, a, d)
            np.testing.assert_allclose(np.asarray(out[leaf]), want, rtol=1e-5, atol=1e-6)


def test_prior_rules_all_is_unrestricted_average():
    """connect="all": at any input, the output is the weighted average of ALL rules."""
    config, rules, ante, cons = _prior_rules()
    state = rules_to_network(config, rules, connect="all")
    d = 0.6  # strong overlap so every rule matters
    params = net.DCSParams.create(d=d)
    xs = np.random.default_rng(4).uniform(-0.5, 2.5, (50, 2)).astype(np.float32)
    pred = _predict_batch(state, xs, params)
    some_far_rule_matters = False
    for i, x in enumerate(xs):
        for leaf, c in cons.items():
            want = _hand_average(ante, c, x, d)
            np.testing.assert_allclose(np.asarray(pred[leaf][i]), want, rtol=1e-5, atol=2e-6)
        # the restricted-to-neighbours average would differ if connections were missing
        best = int(np.argmin(((x - ante) ** 2).sum(1)))
        alone = cons["value"][best]
        some_far_rule_matters |= abs(float(pred["value"][i]) - alone) > 1e-2
    assert some_far_rule_matters


def test_prior_rules_none_exact_consequent():
    config, rules, ante, cons = _prior_rules()
    state = rules_to_network(config, rules, connect="none")
    np.testing.assert_array_equal(np.asarray(state.lateral), 0.0)
    params = net.DCSParams.create(d=2.0)  # wide Gaussians: still no mixing without links
    pred = _predict_batch(state, ante, params)
    for i in range(len(ante)):
        out = {k: v[i] for k, v in pred.items()}
        for leaf, c in cons.items():
            np.testing.assert_array_equal(np.asarray(out[leaf]), c[i].astype(np.float32))
    # between rules: piecewise constant, the nearest rule's consequent exactly
    x = np.array([0.4, 0.1])
    out = _single(state, jnp.asarray(x), params)
    np.testing.assert_array_equal(np.asarray(out["value"]), np.float32(cons["value"][0]))


def test_rules_from_records_and_given_links():
    """Hand-written records with explicit neighbours: neighbourhood restricts the average."""
    config = CFG2
    recs = [
        {"if": [0.0, 0.0], "then": {"y": [0.0]}, "neighbours": [1]},
        {"if": [1.0, 0.0], "then": {"y": [1.0]}},
        {"if": [0.5, 0.0], "then": {"y": [10.0]}},
    ]
    state = rules_to_network(config, recs, connect="given")
    d = 0.5
    params = net.DCSParams.create(d=d)
    # at x = 0.1 the best rule is 0, its neighbourhood {0, 1}: rule 2 (y=10) is excluded
    out = float(_single(state, jnp.array([0.1, 0.0]), params)["y"][0])
    want = _hand_average(np.array([[0.0], [1.0]]), np.array([0.0, 1.0]), np.array([0.1]), d)
    np.testing.assert_allclose(out, want, rtol=1e-5)
    # at x = 0.9 the best rule is 1, alone (links are directed: emerging from rule 0 only)
    out = float(_single(state, jnp.array([0.9, 0.0]), params)["y"][0])
    assert out == 1.0


# --------------------------------------------------------------------------------------------
# Text form
# --------------------------------------------------------------------------------------------


def test_to_text_eq16_rule():
    config = CFG8
    rules = [
        FuzzyRule([2.0] * 8, {"mu": [0.3, 0.0], "sigma": [0.05, 0.05], "value": 0.0}),
        FuzzyRule([0.5] * 8, {"mu": [0.0, 0.7], "sigma": [0.2, 0.1], "value": -1.0}),
    ]
    table = export_rules(rules_to_network(config, rules, connect="all"))
    text = table.to_text(certainty={"mu": "sigma"}, output_names={"mu": ["v", "ω"]})
    lines = text.splitlines()
    assert len(lines) == 2
    first = lines[0]
    assert first.startswith("R0: IF ")
    for k in range(8):
        assert f"s{k}≈2.000" in first
    assert "s8" not in first
    assert "v≈0.300 (σ=0.050)" in first
    assert "ω≈0.000 (σ=0.050)" in first
    assert "value≈0.000" in first
    assert "sigma" not in text  # certainty leaf is not a consequent
    assert "[neighbours: R1]" in first
    assert "v≈0.000 (σ=0.200)" in lines[1] and "ω≈0.700 (σ=0.100)" in lines[1]
    assert "[neighbours: R0]" in lines[1]
    # the antecedent precedes THEN, consequents follow it
    assert first.index("s7≈2.000") < first.index("THEN") < first.index("v≈0.300")

    # single rule, no neighbours; custom names and digits
    alone = export_rules(rules_to_network(config, rules[:1], connect="none"))
    t = alone.to_text(input_names=[f"d{k}" for k in range(8)], digits=1)
    assert "neighbours" not in t
    assert "d0≈2.0" in t and "mu0≈0.3" in t and "mu1≈0.0" in t and "sigma0≈0.1" in t
    with pytest.raises(ConfigError, match="7 input names for 8 inputs"):
        alone.to_text(input_names=["a"] * 7)
    with pytest.raises(ConfigError, match="did you mean 'sigma'"):
        alone.to_text(certainty={"mu": "sigmaa"})


# --------------------------------------------------------------------------------------------
# Errors
# --------------------------------------------------------------------------------------------

GOOD = {"mu": [0.3, 0.0], "sigma": [0.05, 0.05], "value": 0.0}


def test_error_wrong_input_count():
    with pytest.raises(ConfigError, match=r"7 inputs but the network has dim=8"):
        rules_to_network(CFG8, [FuzzyRule([2.0] * 7, GOOD)])


def test_error_missing_consequent():
    cons = {"mu": [0.3, 0.0], "value": 0.0}
    with pytest.raises(ConfigError, match=r"lack consequent 'sigma'"):
        rules_to_network(CFG8, [FuzzyRule([2.0] * 8, cons)])
    # missing in only one of two rules
    recs = [{"if": [0.0] * 8, "then": GOOD}, {"if": [1.0] * 8, "then": cons}]
    with pytest.raises(ConfigError, match=r"consequent 'sigma' is missing"):
        rules_to_network(CFG8, recs)


def test_error_unknown_consequent_and_shape():
    with pytest.raises(ConfigError, match=r"unknown key 'vale'; did you mean 'value'"):
        rules_to_network(CFG8, [FuzzyRule([2.0] * 8, {**GOOD, "vale": 1.0})])
    with pytest.raises(ConfigError, match=r"rule consequent 'mu' has shape \(1, 3\)"):
        rules_to_network(CFG8, [FuzzyRule([2.0] * 8, {**GOOD, "mu": [0.0, 0.0, 0.0]})])


def test_error_unknown_record_key():
    recs = [{"if": [0.0] * 8, "then": GOOD, "neigbours": []}]
    with pytest.raises(ConfigError, match=r"rule 0: unknown key 'neigbours'; did you mean"):
        RuleTable.from_records(recs)
    with pytest.raises(ConfigError, match=r"rule 0: missing key 'then'"):
        RuleTable.from_records([{"if": [0.0] * 8}])
    with pytest.raises(ConfigError, match="empty"):
        RuleTable.from_records([])


@pytest.mark.parametrize("nb", [2, -1, 0, 7])
def test_error_neighbour_index(nb):
    recs = [{"if": [0.0] * 8, "then": GOOD, "neighbours": [1]}]
    recs.append({"if": [1.0] * 8, "then": GOOD, "neighbours": [nb]})
    if nb == 0:  # valid: sanity that the error is about the index, not the record
        table = RuleTable.from_records(recs)
        np.testing.assert_array_equal(table.links, [[0.0, 1.0], [1.0, 0.0]])
        return
    with pytest.raises(ConfigError, match=rf"rule 1: neighbour {nb} is not another rule"):
        RuleTable.from_records(recs)


def test_error_self_neighbour_and_links_length():
    recs = [{"if": [0.0] * 8, "then": GOOD, "neighbours": [0]}]
    with pytest.raises(ConfigError, match="neighbour 0 is not another rule"):
        RuleTable.from_records(recs)
    recs = [
        {"if": [0.0] * 8, "then": GOOD, "neighbours": [1], "links": [0.5, 0.5]},
        {"if": [1.0] * 8, "then": GOOD},
    ]
    with pytest.raises(ConfigError, match="'links' and 'neighbours' differ in length"):
        RuleTable.from_records(recs)


def test_error_inconsistent_antecedents():
    recs = [{"if": [0.0] * 8, "then": GOOD}, {"if": [0.0] * 7, "then": GOOD}]
    with pytest.raises(ConfigError, match="antecedents have inconsistent shapes"):
        RuleTable.from_records(recs)
    with pytest.raises(ConfigError, match="antecedents have inconsistent shapes"):
        rules_to_network(CFG8, [FuzzyRule([0.0] * 8, GOOD), FuzzyRule([0.0] * 9, GOOD)])


def test_error_too_many_rules():
    rules = [FuzzyRule([float(i)] * 8, GOOD) for i in range(4)]
    with pytest.raises(ConfigError, match=r"4 prototypes exceed capacity n_max=3"):
        rules_to_network(CFG8, rules)
    assert int(rules_to_network(CFG8, rules[:3]).n_units) == 3  # exactly n_max is fine


def test_error_nonfinite_and_bad_connect():
    with pytest.raises(ConfigError, match="non-finite"):
        rules_to_network(CFG8, [FuzzyRule([0.0] * 7 + [np.nan], GOOD)])
    with pytest.raises(ConfigError, match="non-finite"):
        rules_to_network(CFG8, [FuzzyRule([0.0] * 8, {**GOOD, "value": np.inf})])
    with pytest.raises(ConfigError, match=r"connect = 'al' is not allowed.*did you mean 'all'"):
        rules_to_network(CFG8, [FuzzyRule([0.0] * 8, GOOD)], connect="al")
    recs = [
        {"if": [0.0] * 8, "then": GOOD, "neighbours": [1], "links": [-0.5]},
        {"if": [1.0] * 8, "then": GOOD},
    ]
    with pytest.raises(ConfigError, match="strengths must be >= 0"):
        rules_to_network(CFG8, recs)


def test_error_then_not_mapping():
    with pytest.raises(ConfigError, match="rule 0"):
        RuleTable.from_records([{"if": [0.0] * 8, "then": [0.3, 0.0]}])


def test_error_non_numeric_antecedent():
    with pytest.raises(ConfigError, match="rule 0"):
        RuleTable.from_records([{"if": ["a"] * 8, "then": GOOD}])
