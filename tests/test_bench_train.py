"""The training-step benchmark reports numbers that are consistent with what it measured."""

import logging
import math
import os
import statistics

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments import bench_train as B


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
    from experiments.avoidance import TRIAL_VARS, build_params, get_program, seed_keys, static_of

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
    cfg = B.make_config(seeds, steps, trials)
    prog = get_program(static_of(cfg))
    shapes = jax.eval_shape(prog.init, seed_keys(0, seeds), build_params(cfg))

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
    assert m["command"].startswith("python -m experiments.bench_train --seeds 2 --steps 50")
    assert 0 < row["trial_ends_per_agent_step"] < 1
    assert np.isfinite(row["compile_estimate_s"])
