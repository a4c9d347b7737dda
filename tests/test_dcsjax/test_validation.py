"""Validation of user-supplied values happens outside jit, with messages that name the field
and the allowed range (dcsjax.validation, DCSParams, DCSConfig, SupervisedParams)."""

from __future__ import annotations

import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dcsjax import network as net
from dcsjax.network import DCSConfig, DCSParams
from dcsjax.supervised import SupervisedParams
from dcsjax.validation import (
    ConfigError,
    check_choice,
    check_int,
    check_keys,
    check_real,
    check_shape,
)

# --------------------------------------------------------------------------------------------
# DCSParams.create
# --------------------------------------------------------------------------------------------

# (field, bad value, text of the allowed range that must appear in the message)
BAD_PARAMS = [
    ("d", 0.0, "> 0"),
    ("d", -1.0, "> 0"),
    ("alpha", 0.0, "(0.0, 1.0]"),
    ("alpha", -0.5, "(0.0, 1.0]"),
    ("alpha", 1.0001, "(0.0, 1.0]"),
    ("theta", -1e-6, "[0.0, 1.0)"),
    ("theta", 1.0, "[0.0, 1.0)"),
    ("eps_b", -0.1, "[0.0, 1.0]"),
    ("eps_b", 1.1, "[0.0, 1.0]"),
    ("eps_n", -0.1, "[0.0, 1.0]"),
    ("eps_n", 2.0, "[0.0, 1.0]"),
    ("resource_decay", 0.0, "(0.0, 1.0]"),
    ("resource_decay", -1.0, "(0.0, 1.0]"),
    ("resource_decay", 1.5, "(0.0, 1.0]"),
    ("err_threshold", 0.0, "> 0"),
    ("err_threshold", -3.0, "> 0"),
    ("act_threshold", 1.0, "[0.0, 1.0)"),
    ("act_threshold", -0.2, "[0.0, 1.0)"),
]


@pytest.mark.parametrize(("field", "value", "rng"), BAD_PARAMS)
def test_dcs_params_out_of_range(field, value, rng):
    with pytest.raises(ConfigError) as exc:
        DCSParams.create(**{field: value})
    msg = str(exc.value)
    assert f"DCSParams.{field} = " in msg
    assert "out of range" in msg
    assert rng in msg


@pytest.mark.parametrize("field", ["d", "alpha", "theta", "eps_b", "act_threshold"])
@pytest.mark.parametrize("value", [float("nan"), float("inf"), -float("inf")])
def test_dcs_params_non_finite(field, value):
    with pytest.raises(ConfigError, match=rf"DCSParams\.{field} = .* is not finite"):
        DCSParams.create(**{field: value})


@pytest.mark.parametrize("value", ["abc", True, False, np.bool_(True), [0.1, "x"], 1 + 2j, {}])
def test_dcs_params_wrong_type(value):
    with pytest.raises(ConfigError, match=r"DCSParams\.d = .* (wrong type|empty)"):
        DCSParams.create(d=value)


@pytest.mark.parametrize("value", ["0.5", b"0.5"])
def test_dcs_params_numeric_string_rejected(value):
    with pytest.raises(ConfigError, match=r"DCSParams\.d = .* wrong type"):
        DCSParams.create(d=value)


def test_dcs_params_bool_array_rejected():
    with pytest.raises(ConfigError, match=r"DCSParams\.alpha"):
        DCSParams.create(alpha=np.array([True, True]))


def test_dcs_params_none_rejected():
    with pytest.raises(ConfigError, match=r"DCSParams\.d"):
        DCSParams.create(d=None)


def test_dcs_params_unknown_key():
    with pytest.raises(ConfigError, match=r"DCSParams: unknown key 'alpah'; did you mean 'alpha'"):
        DCSParams.create(alpah=0.5)
    with pytest.raises(ConfigError, match=r"unknown key 'eps'; did you mean 'eps_[bn]'"):
        DCSParams.create(eps=0.5)
    with pytest.raises(ConfigError, match=r"unknown key 'zzz' \(allowed: act_threshold, alpha"):
        DCSParams.create(zzz=0.5)


def test_dcs_params_boundaries_accepted():
    p = DCSParams.create(
        d=1e-6,
        alpha=1.0,
        theta=0.0,
        eps_b=0.0,
        eps_n=1.0,
        resource_decay=1.0,
        err_threshold=1e-9,
        act_threshold=0.0,
    )
    assert float(p.alpha) == 1.0 and float(p.theta) == 0.0 and float(p.eps_n) == 1.0


def test_dcs_params_values_are_float32_arrays():
    p = DCSParams.create(d=1, alpha=0.5)
    for name in ("d", "alpha", "theta", "eps_b", "eps_n"):
        v = getattr(p, name)
        assert isinstance(v, jax.Array)
        assert v.dtype == jnp.float32
        assert v.shape == ()
    assert float(p.d) == 1.0 and float(p.alpha) == 0.5
    # defaults are the documented ones
    assert float(p.theta) == pytest.approx(0.05) and float(p.act_threshold) == pytest.approx(0.1)


def test_dcs_params_batch():
    ds = np.array([0.1, 0.2, 0.4])
    p = DCSParams.create(d=ds, alpha=np.full(3, 0.9))
    assert p.d.dtype == jnp.float32 and p.d.shape == (3,)
    np.testing.assert_allclose(np.asarray(p.d), ds.astype(np.float32))
    with pytest.raises(ConfigError, match=r"DCSParams\.d = .*out of range: must be > 0"):
        DCSParams.create(d=np.array([0.1, -0.2, 0.4]))
    with pytest.raises(ConfigError, match=r"DCSParams\.theta = .*not finite"):
        DCSParams.create(theta=[0.1, np.nan])
    with pytest.raises(ConfigError, match=r"(?s)DCSParams\.alpha = .*out of range"):
        DCSParams.create(alpha=np.array([[1.0, 0.5], [0.5, 0.0]]))
    with pytest.raises(ConfigError, match=r"DCSParams\.d is empty"):
        DCSParams.create(d=np.array([]))


def test_dcs_params_batch_vmaps():
    """A validated batch is usable directly as vmapped hyper-parameters."""
    config = DCSConfig(n_max=4, dim=1, outputs={"y": ()})
    state = net.from_prototypes(config, [[0.0], [1.0]], {"y": [0.0, 1.0]}, [[0, 1], [1, 0]])
    ds = np.array([0.3, 0.6, 1.0])
    p = DCSParams.create(d=ds)
    x = 0.25
    axes = jax.tree.map(lambda v: 0 if v.ndim else None, p)
    f = jax.jit(jax.vmap(lambda q: net.predict(state, jnp.array([x]), q)["y"], in_axes=(axes,)))
    out = f(p)
    w1 = np.exp(-((x - 1.0) ** 2 - x**2) / ds.astype(np.float32).astype(float) ** 2)
    np.testing.assert_allclose(np.asarray(out), w1 / (1 + w1), rtol=1e-5)


def test_dcs_params_validate_direct_construction():
    bad = DCSParams(d=-1.0)  # the raw constructor does not validate ...
    with pytest.raises(ConfigError, match=r"DCSParams\.d = -1\.0 is out of range"):
        bad.validate()  # ... validate() does
    good = DCSParams.create()
    assert good.validate() is good


# --------------------------------------------------------------------------------------------
# DCSConfig
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("n_max", [0, -3])
def test_config_n_max_range(n_max):
    with pytest.raises(ConfigError, match=r"DCSConfig\.n_max = -?\d+ is out of range"):
        DCSConfig(n_max=n_max, dim=2)


@pytest.mark.parametrize("n_max", [10.5, 10.0, "10", True, None, np.float32(3)])
def test_config_n_max_type(n_max):
    with pytest.raises(ConfigError, match=r"DCSConfig\.n_max = .* wrong type: expected an integer"):
        DCSConfig(n_max=n_max, dim=2)


@pytest.mark.parametrize("dim", [0, 2.0, "2", False])
def test_config_dim(dim):
    with pytest.raises(ConfigError, match=r"DCSConfig\.dim"):
        DCSConfig(n_max=4, dim=dim)


@pytest.mark.parametrize(
    ("outputs", "pattern"),
    [
        ({"y": 0}, r"DCSConfig\.outputs\['y'\] shape entry = 0 is out of range"),
        ({"y": -2}, r"shape entry = -2 is out of range"),
        ({"y": (2, 0)}, r"shape entry = 0 is out of range"),
        ({"y": True}, r"shape entry = True has the wrong type"),
        ({"y": "ab"}, r"outputs\['y'\] = 'ab' has the wrong type"),
        ({"": 1}, r"key '' must be a non-empty string"),
        ({1: 1}, r"key 1 must be a non-empty string"),
        (5, r"DCSConfig\.outputs must be a mapping"),
        ("y", r"DCSConfig\.outputs must be a mapping"),
        ((("y", 1), ("y", 2)), r"duplicate names"),
    ],
)
def test_config_bad_outputs(outputs, pattern):
    with pytest.raises(ConfigError, match=pattern):
        DCSConfig(n_max=4, dim=2, outputs=outputs)


@pytest.mark.parametrize("shape", [1.5, None])
def test_config_non_iterable_output_shape(shape):
    with pytest.raises(ConfigError, match=r"DCSConfig\.outputs\['y'\]"):
        DCSConfig(n_max=4, dim=2, outputs={"y": shape})


def test_config_accepts():
    c = DCSConfig(n_max=np.int64(5), dim=3, outputs={"y": 1})
    assert c.outputs == (("y", (1,)),) and c.output_shapes == {"y": (1,)}
    assert DCSConfig(n_max=5, dim=3, outputs={"value": ()}).output_shapes == {"value": ()}
    c = DCSConfig(n_max=5, dim=3, outputs={"mu": 2, "sigma": [2], "m": (2, 3)})
    assert c.output_shapes == {"mu": (2,), "sigma": (2,), "m": (2, 3)}
    assert DCSConfig(n_max=1, dim=1, outputs={}).outputs == ()
    assert DCSConfig(n_max=3, dim=2).output_shapes == {"y": (1,)}  # default
    # normalized form is hashable and equal for equal specs (static jit argument)
    a = DCSConfig(n_max=5, dim=3, outputs={"mu": 2, "value": ()})
    b = DCSConfig(n_max=5, dim=3, outputs=[("mu", (2,)), ("value", ())])
    assert a == b and hash(a) == hash(b)
    s = net.init(a)
    assert s.outputs["mu"].shape == (5, 2) and s.outputs["value"].shape == (5,)


# --------------------------------------------------------------------------------------------
# SupervisedParams.create
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("lr", [0.0, -0.1, float("nan"), "x", True])
def test_supervised_learning_rate(lr):
    with pytest.raises(ConfigError, match=r"SupervisedParams\.learning_rate = "):
        SupervisedParams.create(learning_rate=lr)


@pytest.mark.parametrize("k", [0.0, 0.999, -1.0, float("inf")])
def test_supervised_insert_interval(k):
    with pytest.raises(ConfigError, match=r"SupervisedParams\.insert_interval = .*>= 1"):
        SupervisedParams.create(insert_interval=k)


def test_supervised_params_accept_and_unknown():
    p = SupervisedParams.create(learning_rate=1e-4, insert_interval=1.0)
    assert p.learning_rate.dtype == jnp.float32 and float(p.insert_interval) == 1.0
    assert p.dcs.d.dtype == jnp.float32
    with pytest.raises(ConfigError, match=r"unknown key 'learning_rat'; did you mean"):
        SupervisedParams.create(learning_rat=0.1)
    with pytest.raises(ConfigError, match=r"unknown key 'd'"):
        SupervisedParams.create(d=0.2)
    # a bad DCSParams built without create() is caught through validate()
    with pytest.raises(ConfigError, match=r"DCSParams\.alpha"):
        SupervisedParams.create(dcs=DCSParams(alpha=2.0))


# --------------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "value", "ok"),
    [
        (dict(lo=0.0), 0.0, True),
        (dict(lo=0.0, lo_open=True), 0.0, False),
        (dict(lo=0.0, lo_open=True), 1e-300, True),
        (dict(hi=1.0), 1.0, True),
        (dict(hi=1.0, hi_open=True), 1.0, False),
        (dict(hi=1.0, hi_open=True), np.nextafter(1.0, 0.0), True),
        (dict(lo=-1.0, hi=1.0), -1.0, True),
        (dict(lo=-1.0, hi=1.0), 1.0, True),
        (dict(lo=-1.0, hi=1.0, lo_open=True, hi_open=True), -1.0, False),
        (dict(lo=-1.0, hi=1.0, lo_open=True, hi_open=True), 1.0, False),
        (dict(lo=-1.0, hi=1.0), -1.0000001, False),
        (dict(), -1e300, True),
        (dict(), float("inf"), False),
        (dict(), np.array([1.0, 2.0, 3.0]), True),
        (dict(lo=1.0), np.array([1.0, 2.0, 0.5]), False),
    ],
)
def test_check_real(kwargs, value, ok):
    if ok:
        assert check_real("x.v", value, **kwargs) is None
    else:
        with pytest.raises(ConfigError, match=r"^x\.v = "):
            check_real("x.v", value, **kwargs)


@pytest.mark.parametrize(
    ("kwargs", "rng"),
    [
        (dict(lo=0.0, lo_open=True), "must be > 0.0"),
        (dict(lo=0.0), "must be >= 0.0"),
        (dict(hi=2.0, hi_open=True), "must be < 2.0"),
        (dict(hi=2.0), "must be <= 2.0"),
        (dict(lo=0.0, hi=2.0), "must be [0.0, 2.0]"),
        (dict(lo=0.0, hi=2.0, lo_open=True, hi_open=True), "must be (0.0, 2.0)"),
    ],
)
def test_check_real_message_range(kwargs, rng):
    bad = 5.0 if "hi" in kwargs else -5.0
    with pytest.raises(ConfigError) as exc:
        check_real("F.x", bad, **kwargs)
    assert str(exc.value) == f"F.x = {bad!r} is out of range: {rng}"


def test_check_int():
    assert check_int("n", 5, lo=1, hi=5) == 5
    assert check_int("n", 1, lo=1, hi=5) == 1
    assert check_int("n", np.int32(3), lo=1) == 3
    assert type(check_int("n", np.int64(3))) is int
    with pytest.raises(
        ConfigError, match=r"^n = 6 is out of range: must be an integer in \[1, 5\]"
    ):
        check_int("n", 6, lo=1, hi=5)
    with pytest.raises(ConfigError, match=r"^n = 0 is out of range: .*\[1, inf\]"):
        check_int("n", 0, lo=1)
    with pytest.raises(ConfigError, match=r"\[-inf, 3\]"):
        check_int("n", 4, hi=3)
    for bad in (2.0, "2", True, np.bool_(False), None, np.float64(2)):
        with pytest.raises(ConfigError, match=r"wrong type: expected an integer"):
            check_int("n", bad, lo=0)


def test_check_choice():
    assert check_choice("mode", "plain", ["plain", "modulated"]) == "plain"
    with pytest.raises(ConfigError, match=r"mode = 'modulatd' .*did you mean 'modulated'"):
        check_choice("mode", "modulatd", ["plain", "modulated"])
    with pytest.raises(ConfigError) as exc:
        check_choice("mode", "xyz", ("plain", "modulated"))
    assert "choose one of ['plain', 'modulated']" in str(exc.value)
    assert "did you mean" not in str(exc.value)
    with pytest.raises(ConfigError, match="is not allowed"):
        check_choice("mode", None, ["plain"])
    with pytest.raises(ConfigError, match=re.escape("kohonen mode = 'Plain'")):
        net.kohonen(None, None, None, None, mode="Plain")


def test_check_keys_and_shape():
    check_keys("w", ["a"], ["a", "b"])
    with pytest.raises(
        ConfigError, match=r"^w: unknown key 'bb'; did you mean 'b'\? \(allowed: a, b\)"
    ):
        check_keys("w", ["a", "bb"], ["b", "a"])
    arr = check_shape("s", [[1, 2, 3]], (None, 3))
    assert arr.dtype == np.float64 and arr.shape == (1, 3)
    with pytest.raises(ConfigError, match=r"s has shape \(1, 3\): expected \(any, 2\)"):
        check_shape("s", [[1, 2, 3]], (None, 2))
    with pytest.raises(ConfigError, match="non-finite"):
        check_shape("s", [np.nan], (1,))


# --------------------------------------------------------------------------------------------
# Validation happens before any tracing / compilation
# --------------------------------------------------------------------------------------------


def test_validation_before_trace():
    traces = []
    config = DCSConfig(n_max=4, dim=2, outputs={"y": 1})
    state = net.from_prototypes(config, [[0.0, 0.0], [1.0, 0.0]], {"y": [[0.0], [1.0]]})

    @jax.jit
    def run(s, x, p):
        traces.append(1)  # Python side effect: runs once per trace
        return net.predict(s, x, p)["y"]

    def user_call(**hyper):
        return run(state, jnp.array([0.2, 0.0]), DCSParams.create(**hyper))

    with pytest.raises(ConfigError, match=r"DCSParams\.d"):
        user_call(d=-0.5)
    with pytest.raises(ConfigError, match=r"DCSParams\.alpha"):
        user_call(alpha=np.array(np.nan))
    assert traces == []  # nothing was traced for the bad values
    out = user_call(d=0.3)
    assert len(traces) == 1
    np.testing.assert_allclose(np.asarray(out), [0.0], atol=1e-6)
    # other values of the traced hyper-parameters never retrace
    user_call(d=0.7, alpha=0.5)
    user_call(d=2.0)
    assert len(traces) == 1
    with pytest.raises(ConfigError):
        user_call(theta=1.0)
    assert len(traces) == 1


def test_config_error_is_value_error():
    assert issubclass(ConfigError, ValueError)


@pytest.mark.parametrize("cls_path", ["supervised.SupervisedParams", "unsupervised.VQParams"])
def test_learner_params_refuse_lists_overflow_and_wrong_dcs(cls_path):
    import importlib

    mod, name = cls_path.split(".")
    cls = getattr(importlib.import_module(f"dcsjax.{mod}"), name)
    # a list is one batch of values (shape (2,)), not a pytree of two scalars
    p = cls.create(insert_interval=[1.0, 2.0])
    assert np.shape(p.insert_interval) == (2,) and p.insert_interval.dtype == np.float32
    with pytest.raises(ConfigError, match=rf"{name}.insert_interval .* float32"):
        cls.create(insert_interval=1e39)
    with pytest.raises(ConfigError, match=rf"{name}.dcs must be a DCSParams"):
        cls.create(dcs=5)
    with pytest.raises(ConfigError, match="different shapes"):
        cls.create(insert_interval=[1.0, 2.0], dcs=DCSParams.create(d=[0.5, 0.6, 0.7]))
