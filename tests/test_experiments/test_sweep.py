"""The sweep program: a grid × seeds as one vmapped program, equal to the runs it replaces.

One small sweep (2 × 2 grid × 6 seeds = 24 runs) is computed once; every other way of running
the same sweep — split in parts, split for memory, sharded over 4 CPU devices, two
``jax.distributed`` processes — must reproduce it bit for bit (its training records, and its
evaluations where they run them too), and each grid point must equal a plain
``experiments.avoidance`` run with that configuration.

Batches of at least 6 runs per device are used throughout: XLA's CPU code for very small
batches can round the last bit of an update differently (see docs/reliability.md).
"""

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dcsjax import results as R
from dcsjax.validation import ConfigError
from experiments import avoidance as A
from experiments import sweep as SW
from experiments.avoidance import driver
from experiments.avoidance import grid as G
from experiments.avoidance.program import get_program
from experiments.avoidance.summary import summarize
from experiments.sweep import cli as S

ROOT = Path(__file__).resolve().parents[2]
BASE = ["--seeds", "6", "--trials", "12", "--chunk-steps", "200", "--eval-steps", "30"]
GRID = ["--grid", "beta_mu=1e-4,3e-4", "--grid", "sonar=realistic,ideal"]
TRAIN_VARS = ("collided", "steps", "td_error", "reinforcement", "units")
VARS = (*TRAIN_VARS, "eval_speed", "learned")
# Some ways of running the sweep skip its evaluations (no per-chunk evaluation, no final one):
# they must reproduce the training records, which do not depend on the evaluations, and each
# evaluation is another program to compile. The parts, the plain run and the four devices
# reproduce the evaluations too.
NO_EVAL = ["--eval-steps", "0", "--set", "evaluation.episodes=0"]


def _sweep(out, *extra):
    rc = S.main([*BASE, *GRID, "--no-plots", "--out", str(out), *extra])
    assert rc == 0


def _equal(a, b, variables=VARS):
    for v in variables:
        x, y = np.asarray(a[v]), np.asarray(b[v])
        assert x.shape == y.shape, v
        assert np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), v


@pytest.fixture(scope="module")
def full(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "full"
    _sweep(out)
    return A.load(out)


def test_dataset_has_one_dim_per_grid_axis(full):
    assert full["collided"].dims == ("beta_mu", "sonar", "seed", "trial")
    assert full["learned"].dims == ("beta_mu", "sonar", "seed")
    assert list(full["beta_mu"].values) == [1e-4, 3e-4]
    assert list(full["sonar"].values) == ["realistic", "ideal"]
    assert json.loads(full.attrs["grid_axes"]) == ["beta_mu", "sonar"]
    # every seed finished its trials, at every grid point
    assert np.isfinite(full["collided"].values).all()


def test_grid_point_equals_a_plain_run_with_that_config(full, tmp_path):
    """Grid values are traced per run, and seed s uses the same key at every grid point
    (common random numbers): point (3e-4, ideal) is the plain run with those settings."""
    cfg = A.resolve_config(
        None, ["beta_mu=3e-4"], seeds=6, trials=12, chunk_steps=200, eval_steps=30, sonar="ideal"
    )
    run = driver.run(cfg, A.resolve(cfg, tmp_path, n_devices=1), log=lambda m: None)
    arrays, _, _ = summarize(cfg, run)
    point = full.sel(beta_mu=3e-4, sonar="ideal")
    n_eval = arrays["eval_speed"].shape[1]
    for v in ("collided", "steps", "td_error", "units", "learned"):
        assert np.array_equal(point[v].values, arrays[v], equal_nan=True), v
    assert np.array_equal(point["eval_speed"].values[:, :n_eval], arrays["eval_speed"], True)
    # and the grid points do differ from one another (the values are really used)
    other = full.sel(beta_mu=1e-4, sonar="ideal")
    assert not np.array_equal(other["td_error"].values, point["td_error"].values, equal_nan=True)


def test_parts_and_memory_split_reproduce_the_whole_sweep(full, tmp_path, capsys):
    out = tmp_path / "parts"
    _sweep(out, "--part", "0/2")
    with pytest.raises(R.ResultsError, match="missing"):
        A.load(out)  # half a sweep is refused, naming what is missing
    _sweep(out, "--part", "1/2")
    _equal(A.load(out), full)
    capsys.readouterr()
    _sweep(tmp_path / "mem", "--max-memory", "0.0025", *NO_EVAL)
    assert "split into 2 programs" in capsys.readouterr().out
    _equal(A.load(tmp_path / "mem"), full, TRAIN_VARS)


def test_sweep_resume_after_a_stop(full, tmp_path):
    out = tmp_path / "stopped"
    args = S.parse_args([*BASE, *GRID, "--no-plots", "--out", str(out)])
    real_run = driver.run

    def stop_early(*a, **kw):
        return real_run(*a, **kw, stop_after_chunks=1)

    driver.run = stop_early
    try:
        with pytest.raises(A.Stop):
            S._main(args, [])
    finally:
        driver.run = real_run
    assert (out / "checkpoint.json").exists() and not (out / "results.npz").exists()
    _sweep(out, "--resume")
    _equal(A.load(out), full)


def _subprocess_env(**extra):
    env = dict(os.environ, PYTHONPATH=str(ROOT), **extra)
    env.pop("XLA_FLAGS", None)
    env.update(extra)
    return env


@pytest.mark.slow
def test_sharded_over_four_cpu_devices_equals_one_device(full, tmp_path):
    out = tmp_path / "sharded"
    cmd = [sys.executable, "-m", "experiments.sweep", *BASE, *GRID, "--no-plots", "--out"]
    env = _subprocess_env(XLA_FLAGS="--xla_force_host_platform_device_count=4")
    p = subprocess.run(cmd + [str(out)], env=env, cwd=ROOT, capture_output=True, text=True)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "on 4 device(s)" in p.stdout
    _equal(A.load(out), full)


def _free_port():
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_two_jax_distributed_processes_merge_to_the_whole_sweep(full, tmp_path):
    out = tmp_path / "dist"
    port = _free_port()
    cmd = [sys.executable, "-m", "experiments.sweep", *BASE, *GRID, "--no-plots", "--out"]
    procs = [
        subprocess.Popen(
            cmd
            + [str(out), "--distributed", "--coordinator", f"localhost:{port}"]
            + ["--num-processes", "2", "--process-id", str(i), *NO_EVAL],
            env=_subprocess_env(),
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for i in range(2)
    ]
    for p in procs:
        _, err = p.communicate(timeout=900)
        assert p.returncode == 0, err[-2000:]
    assert sorted(d.name for d in out.iterdir()) == ["part-0-of-2", "part-1-of-2"]
    _equal(A.load(out), full, TRAIN_VARS)


def test_changing_grid_values_does_not_recompile(full, tmp_path):
    """New values of the same grid keys reuse the compiled program. [decision] Which leaves
    have a run axis is part of the program (the others are shared, ``Static.shared_params``),
    so a grid over other keys compiles its own."""
    base = A.resolve_config(None, [], seeds=6, trials=12, chunk_steps=200, eval_steps=30)
    plan = SW.make_plan(base, SW.parse_grid(["beta_mu=1e-4,3e-4", "sonar=realistic,ideal"]))
    job = SW.setups(plan, tmp_path)[0]
    prog = get_program(job.static)
    fn = prog.compiled_chunks[0]  # compiled by the `full` sweep
    before = fn._cache_size()
    plan2 = SW.make_plan(base, SW.parse_grid(["beta_mu=2e-3,5e-3", "sonar=ideal,realistic"]))
    job2 = SW.setups(plan2, tmp_path)[0]
    other = SW.setups(SW.make_plan(base, SW.parse_grid(["beta_mu=2e-3,5e-3"])), tmp_path)[0]
    assert other.static != job.static
    assert job2.static == job.static and get_program(job2.static) is prog
    c = prog.init(job2.run_keys, job2.params)
    keys = job2.keys("train")
    prog.chunk(c, keys, job2.params, "sim_train", n_steps=200, learn=True, record=True)
    assert fn._cache_size() == before


@pytest.mark.parametrize(
    "grid, pattern",
    [
        (["n_max=50,100"], "fixes array shapes"),
        (["run.seeds=4,8"], "fixes array shapes"),
        (["beta_muu=1e-3"], "did you mean 'beta_mu'"),
        (["beta_mu=1e-3,-1e-3"], r"grid point beta_mu=-0.001: .*beta_mu"),
        (["gamma=logspace:-2:1:4"], r"grid point gamma=10\.0: .*gamma"),
        (["beta_mu=logspace:-4:-2"], "logspace:start:stop:count"),
        (["beta_mu=1e-3,1e-3"], "repeated values"),
        (["beta_mu=1e-3", "reinforce.beta_mu=1e-2"], "given twice"),
        (["sonar=realistic,sonic"], "sonar"),
        (["beta_mu"], "expected key=values"),
        ([], "--grid is required"),
    ],
)
def test_bad_grids_are_refused_before_compiling(grid, pattern):
    base = A.resolve_config(None, [], seeds=2, trials=5)
    with pytest.raises(ConfigError, match=pattern):
        SW.make_plan(base, SW.parse_grid(grid))


def test_cli_error_is_one_line_and_leaves_results_alone(full, tmp_path, capsys):
    out = tmp_path / "keep"
    out.mkdir()
    (out / "precious.txt").write_text("x")
    rc = S.main([*BASE, "--grid", "beta_mu=1e-3", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("error: ") and err.count("\n") == 1
    assert "--overwrite" in err and (out / "precious.txt").read_text() == "x"
    rc = S.main([*BASE, "--grid", "kohonen=plain,modulated", "--out", str(tmp_path / "new")])
    assert rc == 2 and "fixes array shapes" in capsys.readouterr().err
    assert not (tmp_path / "new").exists()


def test_logspace_and_dry_run(capsys):
    ax = G.parse_axis("reinforce.beta_sigma=logspace:-4:-2:5")
    assert ax.name == "beta_sigma" and ax.section == "reinforce"
    np.testing.assert_allclose(ax.values, [1e-4, 10**-3.5, 1e-3, 10**-2.5, 1e-2], rtol=1e-5)
    assert S.main([*BASE, *GRID, "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "grid beta_mu[2] x sonar[2] = 4 points" in out and "24 runs" in out


def test_shared_parameters_step_like_per_run_copies():
    """The leaves no grid point changes are passed once (``Static.shared_params``): the worlds
    among them; the trial records equal those of a per-run copy of every parameter, bit for
    bit (the benchmark's A/B, ``python -m experiments.bench.train --grid ... --ab``)."""
    from experiments.bench.measure import bench_sweep_ab
    from experiments.bench.train import parse_args

    row = bench_sweep_ab(["sonar=realistic,ideal"], 6, 80, 1, 12)
    assert row["seeds"] == 12 and row["same_trial_records"]
    base = A.resolve_config(None, [], seeds=6, trials=12, chunk_steps=80)
    plan = SW.make_plan(base, SW.parse_grid(["sonar=realistic,ideal"]), n_devices=1)
    shared = set(SW.setups(plan, Path("unused"))[0].static.shared_params)
    assert "['sim_train'].world.walls" in shared and "['agent'].beta_mu" in shared
    assert "['sim_train'].cone_width" not in shared  # the sonar presets differ in it
    with pytest.raises(SystemExit):
        parse_args(["--grid", "sonar=realistic,ideal"])  # an A/B only
