"""The training-step benchmark reports numbers that are consistent with what it measured."""

import logging
import math
import os
import statistics

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments.bench import train as B


def test_compile_log_counts_compiles_and_not_new_values():
    """The counter the benchmark relies on: one compile for a new function, none for a new
    value of a traced argument, one for a new shape."""

    def steps(x, a):  # the name the counter looks for
        return x * a

    f = jax.jit(steps)
    with B.compile_logging() as log:
        m = log.mark()
        f(jnp.ones(3), jnp.float32(2.0)).block_until_ready()
        first = log.summary(m)
        m = log.mark()
        f(jnp.ones(3), jnp.float32(5.0)).block_until_ready()
        same = log.summary(m)
        m = log.mark()
        f(jnp.ones(4), jnp.float32(5.0)).block_until_ready()
        shape = log.summary(m)
    assert first["compilations"] == 1 and first["compile_s"] > 0
    assert same["compilations"] == 0
    assert shape["compilations"] == 1
    # the context restores the flag and removes its handler
    assert not jax.config.jax_log_compiles and log not in logging.getLogger("jax").handlers


def test_default_steps_and_argument_errors(capsys):
    assert B.default_steps(1) == 2000 and B.default_steps(4096) == 100
    assert B.default_steps(256) == 1000
    with pytest.raises(SystemExit):
        B.parse_args(["--seeds", "1,x"])
    with pytest.raises(SystemExit):
        B.parse_args(["--steps", "3"])
    assert "--seeds" in capsys.readouterr().err
    # more devices than JAX sees names the XLA flag to set
    import jax

    n = jax.local_device_count() + 1
    with pytest.raises(SystemExit):
        B.parse_args(["--devices", str(n)])
    assert f"xla_force_host_platform_device_count={n}" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        B.parse_args(["--devices", "0"])
    assert "--devices = 0 is out of range" in capsys.readouterr().err


@pytest.mark.slow
def test_small_benchmark_reports_consistent_numbers(tmp_path):
    from experiments.avoidance.build import build_params
    from experiments.avoidance.config import static_of
    from experiments.avoidance.program import TRIAL_VARS, get_program
    from experiments.avoidance.streams import run_keys

    seeds, steps, trials = 2, 50, 20
    out = B.main(
        [
            "--seeds",
            str(seeds),
            "--steps",
            str(steps),
            "--repeats",
            "2",
            "--trials",
            str(trials),
            "--numpy-steps",
            "50",
            "--quiet",
            "--out",
            str(tmp_path / "b.json"),
        ]
    )
    assert (tmp_path / "b.json").stat().st_size > 500
    (row,) = out["jax"]
    assert row["seeds"] == seeds and row["steps"] == steps and len(row["seconds"]) == 2
    # throughput is what the reported timings say
    assert row["seconds_median"] == statistics.median(row["seconds"])
    assert row["agent_steps_per_s"] == pytest.approx(seeds * steps / row["seconds_median"])
    assert row["steps_per_s_per_seed"] == pytest.approx(steps / row["seconds_median"])
    npy = out["numpy_one_seed"]
    assert npy["steps"] == 50 and npy["steps_per_s"] == pytest.approx(50 / npy["seconds"])
    assert row["ratio_to_numpy"] == pytest.approx(row["agent_steps_per_s"] / npy["steps_per_s"])
    # the compile was seen (so the counter works) and new values did not recompile
    assert row["compilations_first_call"] == 1 and row["compile_s"] > 0
    assert row["first_call_s"] > row["compile_s"] > 0
    ch = row["changed_hyperparameters"]
    assert ch["beta_mu"][1] == pytest.approx(2 * ch["beta_mu"][0])
    assert ch["compilations_logged"] == 0 and not ch["recompiled"]
    if ch["jit_cache_size_before"] is not None:
        assert ch["jit_cache_size_after"] == ch["jit_cache_size_before"] == 1
    # state bytes per seed: the carry's shapes computed independently (no arrays made)
    cfg = B.bench_config(seeds, steps, trials)
    prog = get_program(static_of(cfg))
    shapes = jax.eval_shape(prog.init, run_keys(0, seeds), build_params(cfg))

    def nbytes(t):
        return sum(
            math.prod(x.shape) * x.dtype.itemsize  # noqa: E731
            for x in jax.tree.leaves(t)
        )

    assert row["state_bytes_per_seed"] == nbytes(shapes) / seeds
    assert row["agent_bytes_per_seed"] == nbytes(shapes["agent"]) / seeds
    assert row["buffer_bytes_per_seed"] == len(TRIAL_VARS) * trials * 4
    n_max = row["n_max"]
    assert row["agent_bytes_per_seed"] > 4 * n_max * n_max  # the lateral matrix dominates
    assert row["state_bytes_per_seed"] == pytest.approx(
        row["agent_bytes_per_seed"] + row["buffer_bytes_per_seed"] + row["other_bytes_per_seed"]
    )
    # process-wide peak memory and machine facts
    assert out["peak_rss_bytes"] >= row["peak_rss_bytes"] > 50e6
    m = out["machine"]
    assert m["cpu_count"] == os.cpu_count() and m["jax_version"] == jax.__version__
    assert m["git_commit"] and m["devices"]
    assert m["command"].startswith("python -m experiments.bench.train --seeds 2 --steps 50")
    assert 0 < row["trial_ends_per_agent_step"] < 1
    assert np.isfinite(row["compile_estimate_s"])


def test_capacity_scan_argument_errors(capsys):
    """``--n-max`` is checked before anything compiles, with the config's own range."""
    args = B.parse_args(["--seeds", "8", "--n-max", "25,50"])
    assert args.n_max_list == [25, 50]
    for argv, msg in (
        (["--n-max", "0"], "n_max = 0 is out of range: must be an integer in [1, 100000]"),
        (["--n-max", "10,x"], "expected comma-separated integers"),
        (["--n-max", "10,10"], "give distinct capacities"),
        (["--n-max", "10", "--set", "controller.n_max=5"], "leave it out of --set"),
        (["--n-max", "10", "--ab", "--lateral", "lists"], "leave out --ab and --grid"),
    ):
        with pytest.raises(SystemExit) as e:
            B.parse_args(argv)
        assert e.value.code == 2 and msg in capsys.readouterr().err


@pytest.mark.slow
def test_capacity_scan_times_each_capacity_and_fits_a_line():
    seeds, steps, caps = 2, 20, (4, 8, 12)
    out = B.main(
        ["--seeds", str(seeds), "--steps", str(steps), "--repeats", "2", "--trials", "5"]
        + ["--n-max", ",".join(map(str, caps)), "--quiet"]
    )
    assert "jax" not in out and "numpy_one_seed" not in out  # a scan instead of the table
    (scan,) = out["capacity"]
    rows = scan["rows"]
    assert [r["n_max"] for r in rows] == list(caps)
    for r in rows:
        assert len(r["seconds"]) == 2 and r["seconds_median"] == statistics.median(r["seconds"])
        assert r["ns_per_agent_step"] == pytest.approx(r["seconds_median"] / (seeds * steps) * 1e9)
        assert r["agent_steps_per_s"] == pytest.approx(1e9 / r["ns_per_agent_step"])
        # the dense lateral matrix: n_max^2 float32 per seed
        assert r["lateral_bytes_per_seed"] == 4 * r["n_max"] ** 2
        assert 1 <= r["units_mean_at_end"] <= r["n_max"]
    # every other per-unit array of the agent, counted by hand: centers 8 x f32, active (bool),
    # resource, mu (2), sigma (2), value, eligibility trace, previous activations (f32 each)
    per_slot = 8 * 4 + 1 + 4 + 2 * 4 + 2 * 4 + 4 + 4 + 4
    r4, r8 = rows[0], rows[1]
    assert r8["agent_bytes_per_seed"] - r4["agent_bytes_per_seed"] == (
        per_slot * (8 - 4) + 4 * (8 * 8 - 4 * 4)
    )
    # the fit against the closed-form least-squares line through the three medians
    x = [float(r["n_max"]) for r in rows]
    y = [r["ns_per_agent_step"] for r in rows]
    mx, my = sum(x) / 3, sum(y) / 3
    slope = sum((a - mx) * (b - my) for a, b in zip(x, y)) / sum((a - mx) ** 2 for a in x)
    fixed = my - slope * mx
    fit = scan["fit"]
    assert fit["ns_per_unit_slot"] == pytest.approx(slope, rel=1e-9, abs=1e-9)
    assert fit["fixed_ns"] == pytest.approx(fixed, rel=1e-9)
    resid = max(abs(b - (fixed + slope * a)) for a, b in zip(x, y))
    assert fit["max_abs_residual_ns"] == pytest.approx(resid, rel=1e-6, abs=1e-6)
    assert fit["agent_steps_per_s_bound_without_units"] == pytest.approx(1e9 / fixed)
