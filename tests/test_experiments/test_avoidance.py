"""The avoidance experiment: configuration, reinforcement, criterion, resume, results."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sim
from dcsjax import results as R
from dcsjax.validation import ConfigError
from experiments import avoidance as A
from experiments.avoidance import driver
from experiments.avoidance.build import build_params
from experiments.avoidance.cli import main
from experiments.avoidance.config import static_of
from experiments.avoidance.program import TRIAL_VARS, get_program
from experiments.avoidance.streams import run_keys


def run(cfg, out, **kw):
    """The host driver on the setup of ``cfg`` (checkpoints in ``out``): the run's arrays."""
    return driver.run(cfg, A.resolve(cfg, out), log=lambda m: None, **kw)


# ---- configuration ---------------------------------------------------------------------------


def test_config_layers_and_paper_symbols(tmp_path):
    f = tmp_path / "c.json"
    f.write_text(json.dumps({"reinforce": {"beta_mu": 5e-4}, "gamma": 0.8}))
    cfg = A.resolve_config(str(f), ["beta_mu=7e-4", "dcs.d=0.7", "sonar=ideal"], seeds=3)
    assert cfg["reinforce"]["beta_mu"] == 7e-4  # --set wins over the file
    assert cfg["reinforce"]["gamma"] == 0.8
    assert cfg["dcs"]["d"] == 0.7 and cfg["sim"]["sonar"] == "ideal" and cfg["run"]["seeds"] == 3


@pytest.mark.parametrize(
    "sets, pattern",
    [
        (["beta_mu=-1"], r"ReinforceParams\.beta_mu = -1\.0 is out of range"),
        (["gamma=1.5"], r"ReinforceParams\.gamma = 1\.5 is out of range: must be \[0\.0, 1\.0\]"),
        (["sigma_min=0"], r"ReinforceParams\.sigma_min = 0\.0 is out of range: must be > 0"),
        (["lambda_=2"], r"ReinforceParams\.lambda_"),
        (["n_max=0"], r"controller\.n_max = 0 is out of range"),
        (["dcs.n_max=5"], r"unknown config key 'dcs.n_max'; did you mean 'controller.n_max'\?"),
        (["reward.collision=5"], r"SimParams\.reward_collision = 5\.0 is out of range"),
        (["d=0"], r"DCSParams\.d = 0\.0 is out of range"),
        (["beta_muu=1"], r"unknown config key 'beta_muu'; did you mean 'beta_mu'\?"),
        (["reinforce.gama=1"], r"did you mean 'reinforce.gamma'"),
        (["sonar=realistik"], r"did you mean 'realistic'"),
        (["noise=2"], r"SimParams\.noise"),
        (["seeds=ten"], r"run\.seeds = 'ten' has the wrong type"),
        (["gamma"], r"expected key=value"),
    ],
)
def test_bad_settings_are_refused_before_compiling(sets, pattern):
    with pytest.raises(ConfigError, match=pattern):
        A.resolve_config(None, sets)


def test_cli_error_is_one_line_and_nothing_is_lost(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    (out / "results.npz").write_bytes(b"precious")
    assert main(["--out", str(out), "--set", "gamma=2"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ReinforceParams.gamma") and "Traceback" not in err
    assert main(["--out", str(out)]) == 2
    assert "exists and is not empty" in capsys.readouterr().err
    assert (out / "results.npz").read_bytes() == b"precious"
    assert main(["--out", str(tmp_path / "none"), "--resume"]) == 2
    assert "no checkpoint" in capsys.readouterr().err
    assert main(["--world", str(tmp_path / "missing.json"), "--out", str(tmp_path / "w")]) == 2


def test_help_lists_every_option(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    text = capsys.readouterr().out
    for opt in [
        "--seeds",
        "--trials",
        "--sonar",
        "--out",
        "--config",
        "--set",
        "--world",
        "--resume",
        "--overwrite",
        "--explain",
        "reinforce.beta_sigma",
        "dcs.eps_b",
    ]:
        assert opt in text


# ---- reinforcement (eqs. 17-18) --------------------------------------------------------------


def test_psi_matches_eqs_17_18(tiny_config):
    p = build_params(tiny_config())["sim_train"]
    s = jnp.array([0.2, 2.0, 1.1, 0.65, 0.3, 0.3, 0.3, 0.3])
    phi = np.sqrt((np.array([0.2, 2.0, 1.1, 0.65]) - 0.2) / 1.8)
    assert float(sim.psi(s, p)) == pytest.approx(phi.mean(), rel=1e-6)
    # Only the four front sonars count.
    s2 = s.at[4:].set(2.0)
    assert float(sim.psi(s2, p)) == pytest.approx(float(sim.psi(s, p)))


def test_reversing_is_a_setting_the_robot_obeys(tiny_config):
    """``sim.v_min`` < 0 (an ablation of #28) reaches both worlds' parameters, and a command to
    reverse then drives the robot backwards as the acceleration limit allows: from rest, with
    ``n`` sub-steps of ``h = dt / n``, sub-step ``k`` moves at ``-acc_v h k``, so one control
    period covers ``acc_v h^2 n (n + 1) / 2`` behind it. At the preset 0 it does not move."""
    n = 4  # the command's 0.3 m/s is not reached in one period
    for v_min, moved in ((-0.3, True), (None, False)):
        over = {} if v_min is None else {"sim.v_min": v_min}
        params = build_params(tiny_config(over=over))
        p = params["sim_train"]
        assert float(params["sim_test"].v_min) == float(p.v_min) == np.float32(v_min or 0.0)
        pose = p.world.start  # the training world's start: free around it
        new, vel, bumped, dist = sim.drive(pose, jnp.zeros(2), jnp.array([-0.3, 0.0]), p, n)
        h = float(p.dt) / n
        want = float(p.acc_v) * h * h * n * (n + 1) / 2 if moved else 0.0
        assert not bool(bumped)
        assert float(dist) == pytest.approx(want, rel=1e-5)
        back = -want * np.array([np.cos(pose[2]), np.sin(pose[2]), 0.0])
        np.testing.assert_allclose(np.asarray(new - pose), back, atol=1e-6)
        assert float(vel[0]) == pytest.approx(-float(p.acc_v) * float(p.dt) if moved else 0.0)
    with pytest.raises(ConfigError, match=r"SimParams\.v_min = 0\.1.*out of range"):
        build_params(tiny_config(over={"sim.v_min": 0.1}))


# ---- the learned criterion -------------------------------------------------------------------


@pytest.mark.parametrize("v0, turn", [(0.0, 0.0), (0.0, 1.0)])
def test_standing_still_or_spinning_does_not_meet_the_criterion(v0, turn, tiny_config):
    cfg = tiny_config(over=dict(v0=v0, sigma_v0=1e-3, sigma_w0=1e-3, sigma_min=1e-4))
    st = static_of(cfg)
    prog = get_program(st)
    params = build_params(cfg)
    keys = run_keys(0, 2)
    carry = prog.init(keys, params)
    mu = carry["agent"].net.outputs["mu"].at[:, 0, 1].set(turn)
    carry["agent"] = carry["agent"].replace(
        net=carry["agent"].net.replace(outputs={**carry["agent"].net.outputs, "mu": mu})
    )
    ev = prog.evaluate(carry, keys, params)
    assert np.all(ev["speed"] < 0.01) and not np.any(ev["meets"]), ev


# ---- resume: bit-identical to an uninterrupted run -------------------------------------------


def test_resume_is_bit_identical(tmp_path, tiny_config):
    cfg = tiny_config()
    a = tmp_path / "a"
    b = tmp_path / "b"
    for d in (a, b):
        d.mkdir()
    full = run(cfg, a)
    with pytest.raises(A.Stop):
        run(cfg, b, stop_after_chunks=1)  # "killed" after one chunk
    resumed = run(cfg, b, resume=True)
    assert len(full["evals"]) >= 2

    def untimed(evals):  # a chunk's training time is a measurement, not a result
        return [{k: v for k, v in e.items() if k != "seconds"} for e in evals]

    assert untimed(full["evals"]) == untimed(resumed["evals"])
    for x, y in zip(jax.tree.leaves(full["carry"]), jax.tree.leaves(resumed["carry"])):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    # Resuming a finished run changes nothing (e.g. killed after the last checkpoint).
    again = run(cfg, a, resume=True)
    assert again["evals"] == full["evals"]
    for x, y in zip(jax.tree.leaves(full["carry"]), jax.tree.leaves(again["carry"])):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    # The trial records are real: every seed finished its 6 trials with >= 1 step each.
    steps = np.asarray(full["carry"]["buffer"]["steps"])
    assert np.all(steps >= 1) and np.all(np.asarray(full["carry"]["trial"]) == 6)
    # A corrupted checkpoint is refused, not loaded.
    ck = b / "checkpoint.npz"
    ck.write_bytes(ck.read_bytes()[:-10])
    with pytest.raises(R.ResultsError, match="integrity"):
        run(cfg, b, resume=True)


def test_a_resumed_run_reports_the_commit_that_finished_it(tmp_path, monkeypatch, tiny_config):
    """A run started at one commit and resumed at another: the dataset's ``git_commit`` is the
    finishing commit (its results were written there), the starting one ``started_git_commit``
    (from config.json), and an unchanged entry gets no ``started_`` twin."""
    from experiments.avoidance import api

    real = api.provenance

    def at(commit):
        return lambda argv: {**real(argv), "git_commit": commit}

    out = tmp_path / "r"
    monkeypatch.setattr(api, "provenance", at("aaa"))
    with pytest.raises(A.Stop):
        A.train(tiny_config(), out, plots=False, log=False, stop_after_chunks=1)
    monkeypatch.setattr(api, "provenance", at("bbb"))
    ds = A.train(tiny_config(), out, resume=True, plots=False, log=False)
    for d in (ds, A.load(out)):
        assert d.attrs["git_commit"] == "bbb"
        assert d.attrs["started_git_commit"] == "aaa"
        assert "started_jax_version" not in d.attrs
    assert json.loads((out / "config.json").read_text())["provenance"]["git_commit"] == "aaa"


def test_training_records_do_not_depend_on_the_chunk_size(tmp_path, tiny_config):
    """Each step's key folds in the run's own step count, so chunks of 60 and of 45 steps
    train the same runs: every per-trial record is bit-identical (evaluations happen after
    each chunk, so their schedule does depend on the chunk size)."""
    a = run(tiny_config(), tmp_path)
    cfg = tiny_config()
    cfg["run"]["chunk_steps"] = 45
    b = run(cfg, tmp_path)
    assert len(a["evals"]) != len(b["evals"])  # really different chunkings
    for k in TRIAL_VARS:
        np.testing.assert_array_equal(a["carry"]["buffer"][k], b["carry"]["buffer"][k])


# ---- the whole command: results load in one call ---------------------------------------------


@pytest.mark.slow
def test_command_writes_a_loadable_dataset(tmp_path, capsys, tiny_args):
    out = tmp_path / "run"
    assert main([*tiny_args, "--out", str(out)]) == 0
    ds = A.load(out)
    assert {k: ds.sizes[k] for k in ("seed", "trial")} == {"seed": 2, "trial": 6}
    assert dict(ds.sizes) == {
        "seed": 2,
        "trial": 6,
        "eval": ds.sizes["eval"],
        "condition": 6,  # the final evaluation's conditions, episodes and interval bounds
        "episode": 32,
        "bound": 2,
    }
    for v in ["collided", "steps", "reinforcement", "td_error", "units", "distance", "speed"]:
        assert ds[v].dims == ("seed", "trial")
    for v in ["learned", "trials_to_criterion", "diverged"]:
        assert ds[v].dims == ("seed",)
    assert ds["eval_speed"].dims == ("seed", "eval")
    assert json.loads(ds.attrs["config"])["run"]["trials"] == 6
    for k in ["dcsjax_version", "git_commit", "jax_version"]:
        assert ds.attrs[k]
    # Trial bookkeeping is consistent: a trial ends by a collision or at the step limit.
    steps, coll = ds["steps"].values, ds["collided"].values
    assert np.all((coll == 1) | (steps == 200))
    for f in [
        "fig6_td_error_reinforcement.png",
        "fig5_trajectories.png",
        "trials_to_criterion.png",
        "units_and_collisions.png",
    ]:
        assert (out / "plots" / f).stat().st_size > 10_000
    text = A.explain(out, 1)
    assert "R0: IF s0≈" in text and "(σ=" in text
    capsys.readouterr()
    # The summary table reports what the dataset holds.
    from experiments.report import compare

    assert compare.main([str(out)]) == 0
    rows = [ln for ln in capsys.readouterr().out.splitlines() if "| 2 × 6 |" in ln]
    assert len(rows) == 1 and f"| {100 * ds.learned.values.mean():.0f} % [" in rows[0]
    # A truncated results file is refused with a message.
    (out / "results.npz").write_bytes((out / "results.npz").read_bytes()[:100])
    with pytest.raises(R.ResultsError, match="integrity"):
        A.load(out)


def test_cpu_devices_option_splits_the_runs_and_refuses_conflicts(tmp_path, tiny_args):
    """``--cpu-devices 2`` starts JAX with two host devices, so the runs are split over them
    (the provenance lists both); a bad count or a conflicting XLA_FLAGS is one line, exit 2,
    before anything is written. The run skips the evaluations (no per-chunk evaluation, no
    final one): the split is what is tested, and each evaluation is another program for the
    subprocess to compile on two devices."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    no_eval = ["--eval-steps", "0", "--set", "evaluation.episodes=0", "--no-plots"]

    def cli(*args, flags=""):
        env = {**os.environ, "XLA_FLAGS": flags}
        return subprocess.run(
            [sys.executable, "-m", "experiments.avoidance", *tiny_args, *no_eval, *args],
            capture_output=True,
            text=True,
            env=env,
            cwd=Path(__file__).resolve().parents[2],
            timeout=300,
        )

    r = cli("--cpu-devices", "2", "--out", str(tmp_path / "two"))
    assert r.returncode == 0, r.stderr
    prov = json.loads((tmp_path / "two" / "config.json").read_text())["provenance"]
    assert len(prov["devices"]) == 2 and all("cpu" in d.lower() for d in prov["devices"])
    # without per-chunk evaluations the summary has no evaluation medians (it once failed)
    summary = json.loads((tmp_path / "two" / "summary.json").read_text())
    assert summary["final_eval_speed_median"] is None and summary["trials"] == 6
    for args, flags, msg in [
        (["--cpu-devices", "0"], "", "--cpu-devices = 0 is out of range"),
        (["--cpu-devices", "2"], "--xla_force_host_platform_device_count=3", "conflicts"),
    ]:
        r = cli(*args, "--out", str(tmp_path / "bad"), flags=flags)
        assert r.returncode == 2 and msg in r.stderr and len(r.stderr.splitlines()) == 1
        assert not (tmp_path / "bad").exists()


# ---- the environment's reward (eqs. 17-18, r_final) -------------------------------------------


def test_the_reward_is_the_environments_with_traced_weights(tiny_config):
    p = build_params(tiny_config(over={"reward.collision": -50.0}))["sim_train"]
    prev = jnp.array([2.0, 2.0, 2.0, 2.0, 1.0, 1.0, 1.0, 1.0])
    now = jnp.array([0.2, 2.0, 1.1, 0.65, 0.3, 0.3, 0.3, 0.3])
    phi = np.sqrt((np.array([0.2, 2.0, 1.1, 0.65]) - 0.2) / 1.8)
    assert float(sim.reinforcement(prev, now, False, p)) == pytest.approx(phi.mean() - 1.0, 1e-6)
    assert float(sim.reinforcement(prev, now, True, p)) == -50.0  # r_final from the config
    # the weights c_i of eq. 18 are traced: a rear sonar may count, without recompiling
    # a wrapper of this test's own: jax.jit(sim.reinforcement) in another test of the same
    # worker would share its compilation cache, and _cache_size would count its entries too
    f = jax.jit(lambda *args: sim.reinforcement(*args))
    f(prev, now, False, p)
    w = p.replace(psi_weights=p.psi_weights.at[4].set(1.0))
    want = (phi.sum() + np.sqrt(0.1 / 1.8)) / 5 - (4.0 + np.sqrt(0.8 / 1.8)) / 5
    assert float(f(prev, now, False, w)) == pytest.approx(want, rel=1e-6)
    assert f._cache_size() == 1
    # the simulator's own step returns the same reward (its default hook)
    env = sim.LabmateEnv(sim.SimConfig(max_segments=p.world.walls.shape[0]))
    _, s = env.reset(jax.random.PRNGKey(0), p)
    _, s2, r, _, info = env.step(jax.random.PRNGKey(1), s, jnp.array([0.3, 0.0]), p)
    expect = sim.reinforcement(s.readings, info["terminal_obs"], info["collision"], p)
    assert float(r) == float(expect)


# ---- training from Python ---------------------------------------------------------------------


def test_train_from_python_equals_the_command_and_counts_agree(
    tmp_path, capsys, tiny_config, tiny_args
):
    """``train(config)`` returns the dataset in memory, equal to what the command writes; the
    progress line counts what the summary counts."""
    lines = []
    ds, agents = A.train(tiny_config(), log=lines.append, return_agents=True)
    assert not list(tmp_path.iterdir())  # nothing on disk
    out = tmp_path / "cli"
    assert main([*tiny_args, "--no-plots", "--out", str(out)]) == 0
    capsys.readouterr()
    disk = A.load(out)
    for v in disk.data_vars:
        np.testing.assert_array_equal(ds[v].values, disk[v].values)
    summary = json.loads((out / "summary.json").read_text())
    last = [ln for ln in lines if "met the criterion" in ln][-1]
    now = round(summary["fraction_learned"] * 2)
    ever = round(summary["fraction_ever_met_criterion"] * 2)
    assert f"at the last evaluation {now}, ever {ever} of 2" in last
    # the trained agents: from memory and from the directory, the same controllers
    one = A.load_agent(out, 1)
    for x, y in zip(jax.tree.leaves(one), jax.tree.leaves(jax.tree.map(lambda a: a[1], agents))):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    ev_mem = A.evaluate(agents, tiny_config(), steps=30)
    ev_dir = A.evaluate(out, steps=30)
    for v in ev_mem.data_vars:
        np.testing.assert_array_equal(ev_mem[v].values, ev_dir[v].values)
    with pytest.raises(ConfigError, match="seed 5 is out of range"):
        A.load_agent(out, 5)


def test_a_results_directory_has_one_writer(tmp_path):
    """While one process holds a results directory, another is refused (no interleaving),
    even with --overwrite or --resume; nothing of the first is removed."""
    from experiments.avoidance.outdir import claim

    out = tmp_path / "run"
    with claim(out, False, False, {}) as d:
        (d / "results.npz").write_bytes(b"first")
        for resume, overwrite in [(False, True), (True, False)]:
            with pytest.raises(FileExistsError, match="being written by another process"):
                with claim(out, resume, overwrite, {}):
                    pass
        assert (d / "results.npz").read_bytes() == b"first"
    with claim(out, False, True, {}):  # released: --overwrite works again
        assert not (out / "results.npz").exists()


def test_training_cost_counts_the_finished_trials_steps_and_the_chunks_time(tiny_config):
    """The summary's training cost (throughput with learning, parameters and state per seed,
    the time to the first passing check) against loops over the run's own records: the chunks'
    times and trial counts, the trial steps, and the network's size from its configuration."""
    from experiments.avoidance.summary import env_steps_done, summarize

    cfg = tiny_config(
        "evaluation.check_episodes=2",
        "evaluation.check_every=1",
        "criterion.speed=0.02",
        "criterion.collisions_per_100m=1e6",
        trials=8,
    )
    out = run(cfg, None)
    arrays, _, summary = summarize(cfg, out)
    evals, steps = out["evals"], arrays["steps"]
    n, n_trials = steps.shape
    done = np.zeros((n, len(evals)))  # env steps of the finished trials at each chunk's end
    for s in range(n):
        for j, e in enumerate(evals):
            for t in range(min(e["trials"][s], n_trials)):
                done[s, j] += max(float(np.nan_to_num(steps[s, t])), 0.0)
    at = np.array([e["trials"] for e in evals]).T
    np.testing.assert_allclose(env_steps_done(steps, at), done)
    seconds = [e["seconds"] for e in evals]
    assert len(evals) > 2 and min(seconds) > 0
    tr = summary["training"]
    want = (done[:, -1].sum() - done[:, 0].sum()) / sum(seconds[1:])
    np.testing.assert_allclose(tr["env_steps_per_second"], want, rtol=1e-9)
    np.testing.assert_allclose(tr["seconds"], sum(seconds))
    ctl = A.resolve(cfg).program.ctl
    n_max, a = cfg["controller"]["n_max"], 2  # the actions: forward and turn velocity
    # centers, the dense lateral matrix, and the outputs mu, sigma (one per action) and value
    assert tr["parameters_per_seed"] == n_max * (ctl.obs_dim + n_max + 2 * a + 1)
    assert tr["state_bytes_per_seed"] >= 4 * tr["parameters_per_seed"]
    buffer_bytes = sum(np.asarray(x).nbytes for x in jax.tree.leaves(out["carry"]["buffer"]))
    assert tr["record_bytes_per_seed"] == buffer_bytes / n
    # the time to the first passing check: the chunks' times summed through that check's chunk
    meets = arrays["check_meets"].astype(bool)
    assert meets.any()
    for s in range(n):
        if meets[s].any():
            chunk = [e["chunk"] for e in evals if "check" in e][int(np.argmax(meets[s]))]
            assert tr["seconds_to_first_check"][s] == pytest.approx(sum(seconds[: chunk + 1]))
        else:
            assert tr["seconds_to_first_check"][s] is None
    assert "seconds_to_first_check" not in arrays  # times stay out of the results arrays


def test_provenance_names_the_cpu_and_its_vector_extensions():
    """Bit-identity holds on the same kind of CPU only (XLA compiles for the host's vector
    extensions), so the provenance records the model and the sse4/avx/fma/amx flags of the
    first processor of /proc/cpuinfo, sorted; without the file, no flags."""
    from experiments.avoidance.summary import cpu_info

    text = (
        "processor\t: 0\nmodel name\t: Some CPU 9000\nflags\t\t: fpu sse2 sse4_2 avx2 fma "
        "avx512f amx_tile sha_ni\n\nprocessor\t: 1\nmodel name\t: Other\nflags\t\t: avx\n"
    )
    got = cpu_info(text)
    assert got == {
        "model": "Some CPU 9000",
        "vector": ["amx_tile", "avx2", "avx512f", "fma", "sse4_2"],
    }
    assert cpu_info("")["vector"] == []
