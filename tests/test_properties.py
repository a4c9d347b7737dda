"""Property-based tests (hypothesis): random good and bad values for every user-facing field,
random rule tables, and random worlds thrown at the validator and at the simulator.

What must hold (the issue): every entry point validates before compiling; a bad value raises
:class:`dcsjax.validation.ConfigError` whose message names the field, and never another
exception; a good value never raises. Valid random worlds keep the robot's state finite, its
footprint off the walls (checked with an independent NumPy computation) and its sonar readings
inside ``[x_min, x_max]``.

The allowed ranges come from the code's own tables (``DCSParams._RANGES``,
``ReinforceParams._RANGES``, ``avoidance.RANGES``/``INTS``) where they exist, and a few are also
stated here by hand from the issue (``HAND_*``), so that a wrong table fails a test.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import sim
from dcsjax import fuzzy
from dcsjax import network as net
from dcsjax.network import DCSParams
from dcsjax.reinforce import ReinforceDCS, ReinforceParams
from dcsjax.validation import ConfigError
from experiments import avoidance as A
from experiments.avoidance.config import parse_value
from sim.worlds import MAX_COORD, MIN_START_CLEARANCE

SETTINGS = settings(
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
    derandomize=True,  # reproducible in CI; a failing example is printed
)
F32 = dict(width=32, allow_nan=False, allow_infinity=False)
BIG = 1e30  # stand-in for "unbounded" when drawing valid values (float32-safe)

# --------------------------------------------------------------------------------------------
# Value strategies from a range (lo, hi, lo_open, hi_open); None = unbounded
# --------------------------------------------------------------------------------------------


def f32_floats(lo, hi, exclude_min=False, exclude_max=False):
    """Floats in [lo, hi] that float32 represents exactly (bounds rounded inwards)."""
    lo32, hi32 = np.float32(lo), np.float32(hi)
    if lo32 < lo:
        lo32 = np.nextafter(lo32, np.float32(np.inf))
    if hi32 > hi:
        hi32 = np.nextafter(hi32, np.float32(-np.inf))
    return st.floats(
        float(lo32), float(hi32), exclude_min=exclude_min, exclude_max=exclude_max, **F32
    )


def valid_floats(lo, hi, lo_open=False, hi_open=False):
    """Floats inside the range that float32 represents exactly (what a traced program sees)."""
    lo_ = -BIG if lo is None else lo
    hi_ = BIG if hi is None else hi
    if lo == 0.0 and lo_open:  # a tiny positive value must stay > 0 in float32
        lo_, lo_open = 1e-30, False
    return f32_floats(lo_, hi_, exclude_min=lo_open, exclude_max=hi_open)


def out_of_range(lo, hi, lo_open=False, hi_open=False):
    """Finite floats outside the range (None if the range is the whole line)."""
    parts = []
    finite = dict(allow_nan=False, allow_infinity=False)
    if lo is not None:
        below = np.nextafter(lo, -np.inf)
        parts += [
            st.floats(max_value=lo, exclude_max=not lo_open, **finite),  # anywhere
            st.floats(lo - 1.0, lo, exclude_max=not lo_open, **finite),  # just below
            st.just(lo if lo_open else float(below)),
        ]  # the first bad value
    if hi is not None:
        above = np.nextafter(hi, np.inf)
        parts += [
            st.floats(min_value=hi, exclude_min=not hi_open, **finite),
            st.floats(hi, hi + 1.0, exclude_min=not hi_open, **finite),
            st.just(hi if hi_open else float(above)),
        ]
    return st.one_of(*parts) if parts else None


NON_FINITE = st.sampled_from([math.nan, math.inf, -math.inf])
# wrong types for a number: strings (also numeric ones), None, bools, containers, ragged lists
WRONG_TYPE = st.sampled_from(
    [
        "abc",
        "0.5",
        b"0.5",
        None,
        True,
        False,
        np.bool_(True),
        {},
        {"a": 1},
        [],
        [0.1, "x"],
        [[0.1], [0.2, 0.3]],
        1 + 2j,
        object(),
    ]
)


def bad_number(lo, hi, lo_open=False, hi_open=False):
    parts = [NON_FINITE, WRONG_TYPE]
    oor = out_of_range(lo, hi, lo_open, hi_open)
    if oor is not None:
        parts.append(oor)
    return st.one_of(*parts)


def names_field(msg: str, where: str, field: str) -> bool:
    return re.search(rf"\b{re.escape(where)}\.{re.escape(field)}\b", msg) is not None


# --------------------------------------------------------------------------------------------
# Hand-stated ranges from the issue, independent of the code's tables
# --------------------------------------------------------------------------------------------

# field -> (lo, hi, lo_open, hi_open) as the issue states them (a table may be stricter)
HAND_REINFORCE = {
    "gamma": (0.0, 1.0, False, False),  # γ ∈ [0, 1]
    "lambda_": (0.0, 1.0, False, False),  # λ ∈ [0, 1]
    "sigma_min": (0.0, None, True, False),  # σ floor > 0
    "beta": (0.0, None, False, False),  # learning rates >= 0
    "beta_mu": (0.0, None, False, False),
    "beta_sigma": (0.0, None, False, False),
}
HAND_DCS = {
    "d": (0.0, None, True, False),  # widths d > 0
    "eps_b": (0.0, None, False, False),  # learning rates >= 0
    "eps_n": (0.0, None, False, False),
    "theta": (0.0, 1.0, False, True),  # thresholds in range
    "act_threshold": (0.0, 1.0, False, True),
    "err_threshold": (0.0, None, True, False),
}


@pytest.mark.parametrize(
    "cls, hand", [(ReinforceParams, HAND_REINFORCE), (DCSParams, HAND_DCS)], ids=["rl", "dcs"]
)
def test_code_tables_are_at_least_as_strict_as_the_issue(cls, hand):
    """A table entry that admits a value the issue forbids is a bug (e.g. γ = 1.5)."""
    for field, (lo, hi, lo_open, hi_open) in hand.items():
        tlo, thi, tlo_open, thi_open = cls._RANGES[field]
        if lo is not None:
            assert tlo is not None and (tlo > lo or (tlo == lo and (tlo_open or not lo_open)))
        if hi is not None:
            assert thi is not None and (thi < hi or (thi == hi and (thi_open or not hi_open)))


HAND_CASES = [("ReinforceParams", f) for f in HAND_REINFORCE] + [("DCSParams", f) for f in HAND_DCS]


@pytest.mark.parametrize(("where", "field"), HAND_CASES)
@settings(SETTINGS, max_examples=20)
@given(data=st.data())
def test_hand_stated_ranges_refused(where, field, data):
    """Values the issue forbids are refused, whatever the code's tables say."""
    hand = HAND_REINFORCE if where == "ReinforceParams" else HAND_DCS
    value = data.draw(out_of_range(*hand[field]))
    make = ReinforceParams.create if where == "ReinforceParams" else DCSParams.create
    with pytest.raises(ConfigError) as exc:
        make(**{field: value})
    assert names_field(str(exc.value), where, field), str(exc.value)
    # ... and through the command line's --set
    sec = "reinforce" if where == "ReinforceParams" else "dcs"
    with pytest.raises(ConfigError) as exc:
        A.resolve_config(None, [f"{sec}.{field}={value!r}"])
    assert names_field(str(exc.value), where, field), str(exc.value)


@settings(SETTINGS, max_examples=20)
@given(n=st.integers(max_value=0))
def test_hand_stated_n_max_at_least_one(n):
    with pytest.raises(ConfigError, match=r"ReinforceDCS\.n_max"):
        ReinforceDCS(n_max=n, obs_dim=8, action_dim=2)
    with pytest.raises(ConfigError, match=r"DCSConfig\.n_max"):
        net.DCSConfig(n_max=n, dim=2)
    with pytest.raises(ConfigError, match=r"controller\.n_max"):
        A.resolve_config(None, [f"n_max={n}"])


@SETTINGS
@given(
    gamma=f32_floats(0.0, 1.0),
    lam=f32_floats(0.0, 1.0),
    sigma_min=f32_floats(1e-6, 1.0),
    rate=f32_floats(0.0, 10.0),
    d=f32_floats(1e-3, 1e3),
    n_max=st.integers(1, 50),
)
def test_hand_stated_valid_values_accepted(gamma, lam, sigma_min, rate, d, n_max):
    p = ReinforceParams.create(
        gamma=gamma,
        lambda_=lam,
        sigma_min=sigma_min,
        beta=rate,
        beta_mu=rate,
        beta_sigma=rate,
        dcs=DCSParams.create(d=d, eps_b=min(rate, 1.0)),
    )
    assert float(p.gamma) == gamma and float(p.sigma_min) == sigma_min and float(p.dcs.d) == d
    assert ReinforceDCS(n_max=n_max, obs_dim=8, action_dim=2).n_max == n_max


# --------------------------------------------------------------------------------------------
# DCSParams / ReinforceParams: every field, random mixtures of good and bad values
# --------------------------------------------------------------------------------------------


@st.composite
def params_case(draw, ranges, skip=(), batch=3):
    """A dict of 1-4 fields, each good or bad; returns (values, set of bad fields)."""
    fields = draw(
        st.lists(
            st.sampled_from(sorted(set(ranges) - set(skip))), min_size=1, max_size=4, unique=True
        )
    )
    values, bad = {}, set()
    for f in fields:
        rng = ranges[f]
        if draw(st.booleans()):
            v = draw(valid_floats(*rng))
            form = draw(st.sampled_from(["float", "np32", "batch", "array"]))
            if form == "np32":
                v = np.float32(v)
            elif form == "batch":  # a list: one batch of hyper-parameters for vmap
                v = [v] * batch
            elif form == "array":
                v = np.full(batch, v)
            values[f] = v
        else:
            values[f] = draw(bad_number(*rng))
            bad.add(f)
    return values, bad


def _check(make, where, values, bad):
    if bad:
        with pytest.raises(ConfigError) as exc:
            make(values)
        msg = str(exc.value)
        assert any(names_field(msg, where, f) for f in bad), msg
        assert "\n" not in msg  # one readable line
    else:
        p = make(values)
        for f, v in values.items():
            got = np.asarray(getattr(p, f))
            assert got.dtype == np.float32 and got.shape == np.shape(v), (f, got, v)
            np.testing.assert_array_equal(got, np.asarray(v, np.float64).astype(np.float32))


@SETTINGS
@given(case=params_case(DCSParams._RANGES))
def test_dcs_params_random(case):
    values, bad = case
    _check(lambda v: DCSParams.create(**v), "DCSParams", values, bad)


@SETTINGS
@given(case=params_case(ReinforceParams._RANGES, skip=("sigma_max",)))
def test_reinforce_params_random(case):
    values, bad = case
    if "sigma_min" in values and "sigma_min" not in bad:
        assume(np.all(np.asarray(values["sigma_min"]) < 10.0))  # < default sigma_max
    _check(lambda v: ReinforceParams.create(**v), "ReinforceParams", values, bad)


@SETTINGS
@given(v=st.floats(1e39, 1e300), field=st.sampled_from(["d", "err_threshold"]))
def test_values_that_overflow_float32_are_refused(v, field):
    """1e39 passes a float64 check but is ``inf`` in the float32 program."""
    with pytest.raises(ConfigError, match=rf"DCSParams\.{field} = .*float32"):
        DCSParams.create(**{field: v})
    with pytest.raises(ConfigError, match=r"ReinforceParams\.value_bound = .*float32"):
        ReinforceParams.create(value_bound=v)


def test_batches_of_different_shapes_are_refused():
    with pytest.raises(ConfigError, match=r"DCSParams: batched fields .*d \(2,\), alpha \(3,\)"):
        DCSParams.create(d=[0.1, 0.2], alpha=[0.5, 0.6, 0.7])
    with pytest.raises(ConfigError, match=r"ReinforceParams: batched .*dcs\.d \(3,\).*gamma"):
        ReinforceParams.create(gamma=[0.5, 0.6], dcs=DCSParams.create(d=[0.1, 0.2, 0.3]))
    with pytest.raises(ConfigError, match=r"ReinforceParams\.dcs must be a DCSParams"):
        ReinforceParams.create(dcs={"d": 0.2})
    # a list is one (2,) array, not a pytree of two scalars
    p = ReinforceParams.create(gamma=[0.5, 0.6], dcs=DCSParams(d=[0.1, 0.2]))
    assert p.gamma.shape == (2,) and p.dcs.d.shape == (2,)
    assert jax.tree.structure(p) == jax.tree.structure(ReinforceParams.create())


# --------------------------------------------------------------------------------------------
# sim.make_params overrides
# --------------------------------------------------------------------------------------------

# field -> (the documented range, a sub-range that also keeps the cross-field constraints of
# the default robot: x_min < x_max, trigger_dist <= x_max, no tunnelling with 4 sub-steps)
SIM_RANGES = {
    "dt": ((0.0, 10.0, True, False), (0.01, 1.0)),
    "v_max": ((0.0, 5.0, False, False), (0.0, 5.0)),
    "v_min": ((-5.0, 0.0, False, False), (-5.0, 0.0)),
    "omega_max": ((0.0, 20.0, False, False), (0.0, 10.0)),
    "acc_v": ((0.0, None, True, False), (1e-3, 1e3)),
    "acc_omega": ((0.0, None, True, False), (1e-3, 1e3)),
    "half_length": ((0.0, 5.0, False, False), (0.1, 5.0)),
    "half_width": ((0.0, 5.0, False, False), (0.1, 5.0)),
    "radius": ((0.0, 5.0, False, False), (0.0, 5.0)),
    "cone_width": ((0.0, 2.0944, False, False), (0.0, 2.09)),
    "noise": ((0.0, 1.0, False, False), (0.0, 1.0)),
    "x_min": ((0.0, None, False, False), (0.0, 0.19)),
    "x_max": ((0.0, 100.0, True, False), (0.25, 100.0)),
    "trigger_dist": ((0.0, None, False, False), (0.0, 2.0)),
    "free_dist": ((0.0, None, False, False), (0.0, 1e6)),
    "orient_margin": ((0.0, 1.0, False, False), (0.0, 1.0)),
    "heading_jitter": ((0.0, 3.1416, False, False), (0.0, 3.14)),
}
SIM_CONFIG = sim.SimConfig()
SIM_WORLD = sim.training_world()


@SETTINGS
@given(data=st.data())
def test_make_params_overrides_random(data):
    field = data.draw(st.sampled_from(sorted(SIM_RANGES)))
    rng, (safe_lo, safe_hi) = SIM_RANGES[field]
    if data.draw(st.booleans()):
        v = data.draw(f32_floats(safe_lo, safe_hi))
        if field == "v_max" and data.draw(st.booleans()):
            v = [v, v]  # a batch (sweep under vmap) is allowed
        p = sim.make_params(SIM_WORLD, config=SIM_CONFIG, **{field: v})
        np.testing.assert_array_equal(np.asarray(getattr(p, field)), np.float32(v))
        return
    if field == "trigger_dist":  # the range's upper end is x_max (2 m by default)
        rng = (0.0, 2.0, False, False)
    v = data.draw(bad_number(*rng))
    with pytest.raises(ConfigError) as exc:
        sim.make_params(SIM_WORLD, config=SIM_CONFIG, **{field: v})
    assert names_field(str(exc.value), "SimParams", field), str(exc.value)


@pytest.mark.parametrize(
    "kw, pattern",
    [
        (dict(world=5), r"world must be a sim\.World"),
        (dict(world={"walls": []}), r"world must be a sim\.World"),
        (dict(trigger_mask="xxxxxxxx"), r"SimParams\.trigger_mask"),
        (dict(mounts="x"), r"SimParams\.mounts = 'x' has the wrong type"),
        (dict(mounts=[[0.0, 0.0, "a"]] * 8), r"SimParams\.mounts .*wrong type"),
    ],
)
def test_make_params_wrong_objects(kw, pattern):
    with pytest.raises(ConfigError, match=pattern):
        sim.make_params(**kw)


# --------------------------------------------------------------------------------------------
# avoidance.resolve_config(sets=[...]): every key of every section
# --------------------------------------------------------------------------------------------


def _config_ranges():
    """key "section.name" -> ("real", range, safe valid range) | ("int", lo, hi) | choices."""
    out = {}
    for k, rng in ReinforceParams._RANGES.items():
        out[f"reinforce.{k}"] = ("real", rng, None)
    out["reinforce.sigma_min"] = ("real", ReinforceParams._RANGES["sigma_min"], (1e-6, 4.9))
    out["reinforce.sigma_max"] = ("real", ReinforceParams._RANGES["sigma_max"], (5.0, BIG))
    for k, rng in DCSParams._RANGES.items():
        out[f"dcs.{k}"] = ("real", rng, None)
    # the experiment's own keys, as its schema declares them
    for sec in ("controller", "reward", "criterion", "evaluation", "run"):
        for k, key in A.SCHEMA[sec].items():
            if key.kind == "real":
                out[f"{sec}.{k}"] = ("real", key.range, None)
            elif key.kind == "int":
                out[f"{sec}.{k}"] = ("int", *key.range)
    out["run.max_segments"] = ("int", 4, 100_000)  # valid only from the worlds' size, below
    for k in ("noise", "cone_width", "v_min", "v_max", "omega_max", "x_min", "x_max"):
        rng, safe = SIM_RANGES[k]
        out[f"sim.{k}"] = ("real", rng, safe)
    out["sim.sonar"] = ("choice", ["realistic", "ideal"])
    out["controller.kohonen"] = ("choice", ["modulated", "plain"])
    out["controller.lateral"] = ("choice", ["dense", "lists"])
    # keys valid only together with others (tested where they are defined): early stopping
    # needs evaluation.check_episodes (tests/test_experiments/test_early_stop.py),
    # controller.init's choices need a rules file or pretrain_units <= n_max
    # (tests/test_experiments/test_prior_knowledge.py); wall
    # culling's slots must hold the segments near a robot in both worlds, which the sonar
    # range and the footprint set (tests/test_sim/test_wall_culling.py)
    del out["criterion.early_stop"]
    del out["run.cull_slots"]
    return out


CONFIG_RANGES = _config_ranges()
SECTION_OWNER = {"reinforce": "ReinforceParams", "dcs": "DCSParams", "sim": "SimParams"}


def test_config_ranges_cover_every_key():
    keys = {f"{s}.{k}" for s, d in A.DEFAULTS.items() for k in d}
    dependent = {"criterion.early_stop", "controller.init", "controller.rules", "run.cull_slots"}
    # run.curriculum's "least_gap" needs run.train_family (test_experiments/test_train_rooms.py)
    dependent |= {"run.curriculum"}
    paths = {"run.world", "run.test_world", "run.train_family"}  # files (tested where read)
    assert keys - set(CONFIG_RANGES) == paths | dependent  # see above


def _owner(key: str) -> tuple[str, str]:
    sec, k = key.split(".")
    if key in ("reward.collision", "reward.progress"):
        return "SimParams", "reward_" + key.split(".")[1]
    if key in ("sim.sonar",) or sec not in SECTION_OWNER:
        return sec, k
    return SECTION_OWNER[sec], k


def names_key(msg: str, key: str) -> bool:
    """The message names the config key, as ``section.key`` or as the library's field."""
    return names_field(msg, *key.split(".")) or names_field(msg, *_owner(key))


@st.composite
def config_case(draw):
    keys = draw(
        st.lists(st.sampled_from(sorted(CONFIG_RANGES)), min_size=1, max_size=3, unique=True)
    )
    sets, bad = [], set()
    for key in keys:
        spec = CONFIG_RANGES[key]
        good = draw(st.booleans())
        if spec[0] == "choice":
            if good:
                text = draw(st.sampled_from(spec[1]))
            else:
                text = draw(
                    st.one_of(
                        st.text("abcdefghijklmnopqrstuvwxyz_", min_size=1, max_size=12).filter(
                            lambda s, c=spec[1]: s not in c
                        ),
                        st.sampled_from(["5", "null", "[1]", "true", "{}"]),
                    )
                )
        elif spec[0] == "int":
            _, lo, hi = spec
            if key == "run.max_segments":
                lo = 40  # the built-in worlds have up to 33 segments
            if good:
                text = json.dumps(draw(st.integers(lo, min(hi, lo + 10**6))))
            else:
                text = draw(
                    st.one_of(
                        st.integers(max_value=lo - 1).map(json.dumps),
                        st.integers(min_value=hi + 1).map(json.dumps),
                        st.sampled_from(["3.0", '"3"', "true", "null", "[3]", "abc", "NaN", "{}"]),
                    )
                )
        else:
            _, rng, safe = spec
            if good:
                v = draw(f32_floats(*safe) if safe else valid_floats(*rng))
                text = json.dumps(v)
            else:
                oor = out_of_range(*rng)
                v = draw(NON_FINITE if oor is None else st.one_of(NON_FINITE, oor))
                text = draw(
                    st.sampled_from(
                        [json.dumps(v), "abc", '"0.5"', "true", "{}", '[0.5, "x"]', "[]"]
                    )
                )
        sets.append(f"{key}={text}")
        if not good:
            bad.add(key)
    return sets, bad


@SETTINGS
@given(case=config_case())
def test_resolve_config_random_sets(case):
    sets, bad = case
    if bad:
        with pytest.raises(ConfigError) as exc:
            A.resolve_config(None, sets)
        msg = str(exc.value)
        assert "\n" not in msg
        assert any(names_key(msg, k) for k in bad), (sets, msg)
    else:
        cfg = A.resolve_config(None, sets)
        for s in sets:
            key, text = s.split("=", 1)
            sec, k = key.split(".")
            assert cfg[sec][k] == parse_value(text)


def _a_valid_value(spec) -> float:
    if spec[2] is not None:
        return float(spec[2][0])
    lo, hi, _, _ = spec[1]
    if lo is not None and hi is not None:
        return (lo + hi) / 2
    return 1.0 if lo is None else lo + 1.0


def test_resolve_config_refuses_lists_for_scalar_keys():
    accepted = []
    for key, spec in sorted(CONFIG_RANGES.items()):
        if spec[0] != "real":
            continue
        v = _a_valid_value(spec)
        A.resolve_config(None, [f"{key}={json.dumps(v)}"])  # the scalar is fine
        try:
            A.resolve_config(None, [f"{key}={json.dumps([v, v])}"])
            accepted.append(key)
        except ConfigError as e:
            assert names_key(str(e), key), str(e)
    assert not accepted, f"a list was accepted for the scalar keys {accepted}"


@pytest.mark.parametrize("value", ["5", "[1]", "true", "{}"])
def test_resolve_config_world_must_be_a_path(value):
    with pytest.raises(ConfigError, match=r"run\.world"):
        A.resolve_config(None, [f"run.world={value}"])


# --------------------------------------------------------------------------------------------
# Fuzzy rules import: random tables, wrong input dimension, junk
# --------------------------------------------------------------------------------------------

CFG8 = net.DCSConfig(n_max=6, dim=8, outputs={"mu": 2, "sigma": 2, "value": ()})
JUNK = st.sampled_from([None, 5, "x", [1], {}, [None], [[1, 2]], {"a": 1}, math.nan, -1.0, True])


@st.composite
def rule_records(draw):
    n = draw(st.integers(1, 4))
    dim = draw(st.sampled_from([8, 8, 8, 7, 9, 1]))
    finite = f32_floats(-10, 10)
    recs = [
        {
            "if": draw(st.lists(finite, min_size=dim, max_size=dim)),
            "then": {
                "mu": [draw(finite), draw(finite)],
                "sigma": [draw(f32_floats(0.01, 1))] * 2,
                "value": draw(finite),
            },
        }
        for _ in range(n)
    ]
    broken = draw(st.booleans())
    if broken:
        r = draw(st.integers(0, n - 1))
        key = draw(
            st.sampled_from(
                ["if", "then", "neighbours", "links", "resource", "unit", "iff", "record"]
            )
        )
        if key == "record":
            recs[r] = draw(JUNK)
        else:
            recs[r][key] = draw(JUNK)
    return recs, dim, broken


@SETTINGS
@given(case=rule_records(), connect=st.sampled_from(["given", "all", "none"]))
def test_rules_to_network_random(case, connect):
    recs, dim, broken = case
    try:
        state = fuzzy.rules_to_network(CFG8, recs, connect=connect)
    except ConfigError as e:
        assert "\n" not in str(e)
        if dim != 8 and not broken:
            assert f"rules have {dim} inputs but the network has dim=8" in str(e)
        return
    assert dim == 8, "a rule base of the wrong input dimension was accepted"
    assert int(state.n_units) == len(recs)
    for leaf in jax.tree.leaves(state):
        assert np.all(np.isfinite(np.asarray(leaf)))


# --------------------------------------------------------------------------------------------
# Random worlds: the validator ...
# --------------------------------------------------------------------------------------------

MAX_SEG = 32


@pytest.fixture(scope="module")
def world_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("worlds")


def _rot(pts, ang):
    c, s = math.cos(ang), math.sin(ang)
    return pts @ np.array([[c, s], [-s, c]])


@st.composite
def valid_world_spec(draw):
    """A closed rectangular room (random size, rotation and position) with short wall pieces
    that keep clear of the start: valid by construction (start clearance >= 0.8 m)."""
    w = draw(st.floats(3.0, 20.0))
    h = draw(st.floats(3.0, 20.0))
    ang = draw(st.floats(-math.pi, math.pi))
    far = MAX_COORD - 40.0  # room (<= 14.2 m) + wall pieces (<= 20.7 m from the start)
    cx = draw(st.one_of(st.floats(-50, 50), st.floats(-far, far)))
    cy = draw(st.one_of(st.floats(-50, 50), st.floats(-far, far)))
    corners = np.array([[-w / 2, -h / 2], [w / 2, -h / 2], [w / 2, h / 2], [-w / 2, h / 2]])
    # start: somewhere at least 0.8 m inside the room
    sx = draw(st.floats(-w / 2 + 0.8, w / 2 - 0.8))
    sy = draw(st.floats(-h / 2 + 0.8, h / 2 - 0.8))
    walls = []
    for _ in range(draw(st.integers(0, MAX_SEG - 4))):
        r = draw(st.floats(1.5, max(w, h)))
        phi = draw(st.floats(-math.pi, math.pi))
        half = draw(st.floats(0.05, 0.7))
        psi = draw(st.floats(-math.pi, math.pi))
        c = np.array([sx + r * math.cos(phi), sy + r * math.sin(phi)])
        d = half * np.array([math.cos(psi), math.sin(psi)])
        walls.append(np.concatenate([c - d, c + d]))
    off = np.array([cx, cy])
    room = _rot(corners, ang) + off
    start = _rot(np.array([[sx, sy]]), ang)[0] + off
    walls = [
        np.concatenate([_rot(wl[:2][None], ang)[0] + off, _rot(wl[2:][None], ang)[0] + off])
        for wl in walls
    ]
    return {
        "name": "random",
        "polygons": [room.tolist()],
        "walls": [wl.tolist() for wl in walls],
        "start": [float(start[0]), float(start[1]), draw(st.floats(-math.pi, math.pi))],
    }


BAD_COORD = st.sampled_from([math.nan, math.inf, -math.inf, 1e5, -3e7, 1e30, 1e39, 1e308])


@st.composite
def mutated_world_text(draw):
    """JSON text of a valid world with one random defect (or none)."""
    spec = draw(valid_world_spec())
    kind = draw(
        st.sampled_from(
            [
                "none",
                "coord",
                "zero_length",
                "too_many",
                "walls_points",
                "walls_flat",
                "walls_deep",
                "walls_type",
                "polygons_type",
                "polygon_flat",
                "start_nested",
                "start_type",
                "start_short",
                "no_start",
                "unknown_key",
                "top_level",
                "truncated",
                "empty",
                "start_outside",
            ]
        )
    )
    if kind == "coord":
        where = draw(st.sampled_from(["polygons", "walls", "start"]))
        if where == "polygons":
            spec["polygons"][0][draw(st.integers(0, 3))][draw(st.integers(0, 1))] = draw(BAD_COORD)
        elif where == "walls" and spec["walls"]:
            spec["walls"][0][draw(st.integers(0, 3))] = draw(BAD_COORD)
        else:
            spec["start"][draw(st.integers(0, 1))] = draw(BAD_COORD)
    elif kind == "zero_length":
        x, y = spec["polygons"][0][0]
        spec["walls"].append([x, y, x, y])
    elif kind == "too_many":
        x, y = spec["polygons"][0][0]
        spec["walls"] += [[x, y, x + 0.1, y]] * (MAX_SEG + 1)
    elif kind == "walls_points":  # a polygon's points put under "walls"
        spec["walls"] = spec["polygons"][0]
    elif kind == "walls_flat":
        spec["walls"] = [c for wl in spec["walls"] for c in wl] or [1.0, 2.0, 3.0, 4.0]
    elif kind == "walls_deep":
        spec["walls"] = [[wl] for wl in spec["walls"]] or [[[1.0, 2.0, 3.0, 4.0]]]
    elif kind == "walls_type":
        spec["walls"] = draw(st.sampled_from([5, "walls", {"a": 1}, None, True]))
    elif kind == "polygons_type":
        spec["polygons"] = draw(
            st.sampled_from([5, "p", None, {"a": [1]}, [5], [[5]], [[[0, 0], [1, 1]]]])
        )
    elif kind == "polygon_flat":
        spec["polygons"] = [[c for p in spec["polygons"][0] for c in p]]
    elif kind == "start_nested":
        spec["start"] = [spec["start"]]
    elif kind == "start_type":
        spec["start"] = draw(st.sampled_from(["abc", None, 5, {"x": 1}, [1, "a", 2]]))
    elif kind == "start_short":
        spec["start"] = spec["start"][:2]
    elif kind == "no_start":
        del spec["start"]
    elif kind == "unknown_key":
        spec["wals"] = []
    elif kind == "top_level":
        spec = draw(st.sampled_from([[spec], "world", 5, None]))
    elif kind == "empty":
        spec["walls"], spec["polygons"] = [], []
    elif kind == "start_outside":
        cx, cy = np.mean(spec["polygons"][0], axis=0)
        spec["start"] = [float(cx) + 30.0, float(cy), 0.0]
    text = json.dumps(spec)
    if kind == "truncated":
        text = text[: draw(st.integers(0, len(text) - 1))]
    return text, kind


def _np_point_segment(p, a, b):
    ab = b - a
    t = np.clip(np.sum((p - a) * ab, -1) / np.maximum(np.sum(ab * ab, -1), 1e-300), 0, 1)
    return np.linalg.norm(p - a - t[..., None] * ab, axis=-1)


@SETTINGS
@given(case=mutated_world_text())
def test_load_world_returns_a_valid_world_or_config_error(world_dir, case):
    text, kind = case
    path = world_dir / "w.json"
    path.write_text(text)
    try:
        w = sim.load_world(path, max_segments=MAX_SEG)
    except ConfigError as e:
        assert "\n" not in str(e), str(e)
        assert kind != "none", f"a valid world was refused: {e}"
        return
    assert kind == "none", f"defect {kind!r} was accepted: {text[:300]}"
    walls, valid, start = (np.asarray(x) for x in (w.walls, w.valid, w.start))
    assert walls.shape == (MAX_SEG, 2, 2) and walls.dtype == np.float32
    assert valid.shape == (MAX_SEG,) and valid.any()
    assert np.all(np.isfinite(walls)) and np.all(np.isfinite(start))
    assert np.all(np.abs(walls) <= MAX_COORD) and np.all(np.abs(start) <= MAX_COORD)
    seg = walls[valid].astype(np.float64)
    assert np.all(np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1) > 1e-6)
    clear = _np_point_segment(start[:2].astype(np.float64), seg[:, 0], seg[:, 1]).min()
    assert clear >= MIN_START_CLEARANCE - 1e-3


# --------------------------------------------------------------------------------------------
# ... and the simulator in valid random worlds (compiled once for all examples)
# --------------------------------------------------------------------------------------------

N_STEPS = 50
ENV = sim.LabmateEnv(sim.SimConfig(max_segments=MAX_SEG))


@jax.jit
def _rollout(params, key):
    """Reset and drive N_STEPS random commands (some beyond the limits, so they are clipped);
    returns every pose (before and after the orientation behaviour), velocity and reading."""
    k0, k1 = jax.random.split(key)
    _, s = ENV.reset(k0, params)

    def body(s, k):
        ka, ks = jax.random.split(k)
        u = jax.random.uniform(
            ka, (2,), jnp.float32, jnp.array([-0.3, -2.0]), jnp.array([0.9, 2.0])
        )
        _, s2, _, done, info = ENV.step(ks, s, u, params)
        return s2, (info["pose"], s2.pose, s2.vel, s2.readings, done)

    _, out = jax.lax.scan(body, s, jax.random.split(k1, N_STEPS))
    return s.pose, out


def _np_box_overlaps(pose, seg, hx, hy):
    """Does any segment enter the box |x| <= hx, |y| <= hy of ``pose``? (Liang-Barsky clip in
    float64, independent of the simulator's geometry.)"""
    x, y, th = (float(v) for v in pose)
    c, s = math.cos(th), math.sin(th)
    rot = np.array([[c, -s], [s, c]])
    a = (seg[:, 0] - [x, y]) @ rot  # world -> robot frame
    b = (seg[:, 1] - [x, y]) @ rot
    d = b - a
    t0, t1 = np.zeros(len(seg)), np.ones(len(seg))
    ok = np.ones(len(seg), bool)
    for p, q in (
        (-d[:, 0], a[:, 0] + hx),
        (d[:, 0], hx - a[:, 0]),
        (-d[:, 1], a[:, 1] + hy),
        (d[:, 1], hy - a[:, 1]),
    ):
        par = np.abs(p) < 1e-15
        ok &= ~(par & (q < 0))
        r = np.where(par, 0.0, q / np.where(par, 1.0, p))
        t0 = np.where(~par & (p < 0), np.maximum(t0, r), t0)
        t1 = np.where(~par & (p > 0), np.minimum(t1, r), t1)
    return bool(np.any(ok & (t0 <= t1)))


def test_np_box_overlap_check_itself():
    seg = np.array([[[0.5, -1.0], [0.5, 1.0]]])
    assert not _np_box_overlaps((0.0, 0.0, 0.0), seg, 0.375, 0.375)
    assert _np_box_overlaps((0.2, 0.0, 0.0), seg, 0.375, 0.375)
    assert not _np_box_overlaps((0.0, 0.0, math.pi / 2), seg, 0.375, 0.375)
    assert _np_box_overlaps((0.0, 0.0, math.pi / 4), seg, 0.375, 0.375)  # corner 0.53 m out
    assert _np_box_overlaps((0.0, 0.0, 0.0), np.array([[[-0.1, 0.0], [0.1, 0.0]]]), 0.3, 0.3)


TOL = 5e-3  # m: allowed overlap of the footprint with a wall (float32 at 1e4 m is ~1 mm)


@SETTINGS
@given(
    spec=valid_world_spec(),
    seed=st.integers(0, 2**31 - 1),
    sonar=st.sampled_from(["realistic", "ideal"]),
)
def test_robot_in_random_world_stays_finite_free_and_in_range(spec, seed, sonar):
    world = sim.world_from_dict(spec, max_segments=MAX_SEG)  # valid by construction
    p = sim.make_params(world, sonar=sonar, config=ENV.config)
    start, (term_pose, pose, vel, readings, done) = jax.device_get(
        _rollout(p, jax.random.PRNGKey(seed))
    )
    for a in (start, term_pose, pose, vel, readings):
        assert np.all(np.isfinite(a))
    x_min, x_max = float(p.x_min), float(p.x_max)
    assert np.all(readings >= x_min) and np.all(readings <= x_max)
    assert np.all(np.abs(vel[:, 0]) <= float(p.v_max) + 1e-6)
    assert np.all(np.abs(vel[:, 1]) <= float(p.omega_max) + 1e-6)
    seg = np.asarray(world.walls, np.float64)[np.asarray(world.valid)]
    hx, hy = float(p.half_length) - TOL, float(p.half_width) - TOL
    for q in [start, *term_pose, *pose]:
        assert not _np_box_overlaps(q, seg, hx, hy), f"footprint overlaps a wall at {q}"
