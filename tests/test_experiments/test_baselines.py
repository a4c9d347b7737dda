"""The baselines (experiments.baselines, rejax): the adapter's transitions are the env's with
``done = terminated | truncated``, its counters survive the auto-reset, the mean action is the
policy's deterministic output, the evaluations are the DCS run's episodes, bad settings are
refused before compiling, and a short PPO run beats the policy it started from."""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("rejax")

from experiments.baselines import adapters as AD  # noqa: E402
from experiments.baselines import run as BR  # noqa: E402
from sim.gymnax_env import LabmateGymnax  # noqa: E402


@pytest.fixture(scope="module")
def env():
    """The training world with a 30-step time limit, so that both episode ends occur."""
    g = LabmateGymnax()
    return AD.RejaxLabmate(g), g.make_params(max_steps_in_episode=30)


def _actions(key, n, shape=()):
    """Uniform actions over the whole box: fast forward drives into walls (collisions), slow
    ones run out of time (truncations)."""
    lo, hi = jnp.array([0.0, -0.5]), jnp.array([0.5, 0.5])
    return jax.random.uniform(key, (n, *shape, 2), minval=lo, maxval=hi)


def _assert_trees_equal(a, b):
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_the_adapters_transitions_are_the_envs_with_done_terminated_or_truncated(env):
    adapter, params = env
    key = jax.random.PRNGKey(3)
    obs_a, st_a = adapter.reset(key, params)
    obs_e, st_e = adapter.env.reset(key, params)
    _assert_trees_equal((obs_a, st_a.inner), (obs_e, st_e))

    def both(carry, tu):
        st_a, st_e = carry
        t, u = tu
        k = jax.random.fold_in(key, t)
        obs_a, st_a, r_a, done, info = adapter.step(k, st_a, u, params)
        obs_e, st_e, r_e, term, trunc, _ = adapter.env.step(k, st_e, u, params)
        same = jnp.array([jnp.all(obs_a == obs_e), r_a == r_e])
        same &= jnp.all(
            jnp.array(
                [
                    jnp.all(x == y)
                    for x, y in zip(jax.tree.leaves(st_a.inner), jax.tree.leaves(st_e))
                ]
            )
        )
        flags = (done, term, trunc, info["terminated"], info["truncated"])
        return (st_a, st_e), (same, flags)

    steps = 300
    us = _actions(jax.random.PRNGKey(4), steps)
    _, (same, (done, term, trunc, i_term, i_trunc)) = jax.jit(
        lambda c: jax.lax.scan(both, c, (jnp.arange(steps), us))
    )((st_a, st_e))
    assert np.asarray(same).all()  # observations, rewards and states equal at every step
    np.testing.assert_array_equal(done, term | trunc)
    np.testing.assert_array_equal(i_term, term)
    np.testing.assert_array_equal(i_trunc, trunc)
    assert term.any() and trunc.any()  # both ends were exercised


def test_the_counters_survive_the_auto_reset_and_batch_step_is_the_vmapped_step(env):
    adapter, params = env
    n, steps = 6, 200
    keys = jax.random.split(jax.random.PRNGKey(5), n)
    _, states = jax.vmap(adapter.reset, in_axes=(0, None))(keys, params)
    vstep = jax.vmap(adapter.step, in_axes=(0, 0, 0, None))

    def both(carry, tu):
        states, ref = carry
        t, u = tu
        ks = jax.vmap(lambda k: jax.random.fold_in(k, t))(keys)
        _, states, _, done, info = adapter.batch_step(ks, states, u, params)
        _, ref, _, _, _ = vstep(ks, ref, u, params)
        return (states, ref), (done, info["terminated"], info["distance"])

    us = _actions(jax.random.PRNGKey(6), steps, (n,))
    (states, ref), (done, term, dist) = jax.jit(
        lambda c: jax.lax.scan(both, c, (jnp.arange(steps), us))
    )((states, states))
    _assert_trees_equal(states, ref)  # batch_step = vmap(step), counters included
    c = jax.device_get(states.counters)
    assert np.asarray(done).any(0).all()  # every env's episode ended: the counters went on
    np.testing.assert_array_equal(c.collisions, np.asarray(term).sum(0))
    np.testing.assert_array_equal(c.trials, np.asarray(done).sum(0))
    np.testing.assert_array_equal(c.steps, np.full(n, steps))
    np.testing.assert_allclose(c.distance, np.asarray(dist, np.float64).sum(0), rtol=1e-5)
    assert (np.asarray(states.time) < steps).all()  # the episode clock was reset; counters not


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_the_mean_action_is_the_policys_deterministic_output(algo, tiny_config):
    """With the policy's spread pushed to its floor, rejax's own sampling ``act`` returns the
    mean action; with the spread of the initialization it does not."""
    cfg = tiny_config()
    settings = BR.make_settings(algo, env_steps=1_000, checks=1)
    t = BR.task(cfg)
    a = BR.make_algo(t, cfg, settings)
    ts = a.init_state(jax.random.PRNGKey(0))
    obs = jax.random.uniform(jax.random.PRNGKey(1), (16, 8), minval=0.2, maxval=3.0)
    keys = jax.random.split(jax.random.PRNGKey(2), 16)
    one = jnp.asarray(1, jnp.int32)
    sampled = AD.act(a, ts, obs, keys, one)
    mean = AD.mean_action(a, ts, obs)
    assert np.abs(np.asarray(sampled - mean)).max() > 1e-2  # a sample is not the mean

    params = jax.tree_util.tree_map_with_path(
        lambda path, x: _floor(algo, jax.tree_util.keystr(path), x), ts.actor_ts.params
    )
    ts = ts.replace(actor_ts=ts.actor_ts.replace(params=params))
    mean = AD.mean_action(a, ts, obs)
    np.testing.assert_allclose(AD.act(a, ts, obs, keys, one), mean, atol=2e-4)
    np.testing.assert_array_equal(AD.act(a, ts, obs, keys, jnp.asarray(0)), mean)
    box = a.action_space
    assert (np.asarray(mean) >= np.asarray(box.low) - 1e-6).all()
    assert (np.asarray(mean) <= np.asarray(box.high) + 1e-6).all()


def _floor(algo, path: str, x):
    """PPO: its state-independent log-std to -30; SAC: its log-std head to a constant far
    below the clip (-10)."""
    if algo == "ppo" and "action_log_std" in path:
        return jnp.full_like(x, -30.0)
    if algo == "sac" and "action_log_std" in path:
        return jnp.full_like(x, -50.0) if "bias" in path else jnp.zeros_like(x)
    return x


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"algo": "dqn", "env_steps": 10}, "baseline algo"),
        ({"algo": "ppo", "env_steps": 0}, "baseline env_steps"),
        ({"algo": "ppo", "env_steps": 10, "lr": 1e-3}, "lr"),
        ({"algo": "ppo", "env_steps": 10, "learning_rate": -1.0}, "baseline learning_rate"),
        ({"algo": "ppo", "env_steps": 10, "num_minibatches": 7}, "num_minibatches"),
        ({"algo": "sac", "env_steps": 10, "clip_eps": 0.1}, "clip_eps"),
        ({"algo": "ppo", "env_steps": 10, "normalize_observations": 1}, "true or false"),
    ],
)
def test_bad_settings_are_refused_naming_the_field(kwargs, needle):
    from dcsjax.validation import ConfigError

    with pytest.raises(ConfigError, match=needle):
        BR.make_settings(**kwargs)


def test_good_settings_override_the_preset_with_their_kinds():
    """Valid hyper-parameters replace the preset's: reals as floats (an integer 0 too), counts
    as ints, flags as bools; the rest stay the preset's."""
    s = BR.make_settings(
        "ppo", 100, 2, learning_rate=3e-4, ent_coef=0, num_envs=32, normalize_observations=False
    )
    hp = s["hyper"]
    assert hp["learning_rate"] == 3e-4 and hp["ent_coef"] == 0.0 and type(hp["ent_coef"]) is float
    assert hp["num_envs"] == 32 and hp["normalize_observations"] is False
    assert hp["clip_eps"] == BR.PRESETS["ppo"]["clip_eps"]
    assert (s["algo"], s["env_steps"], s["checks"]) == ("ppo", 100, 2)


def test_the_command_line_refuses_before_compiling_with_one_line(tmp_path, capsys):
    from experiments.baselines.__main__ import main

    out = tmp_path / "run"
    assert main(["--algo", "ppo", "--env-steps", "100", "--hp", "lr=1", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "lr" in err and err.count("\n") == 1
    assert main(["--algo", "ppo", "--out", str(out)]) == 2
    assert "--env-steps" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:  # one device: the option is refused, not ignored
        main(["--algo", "ppo", "--env-steps", "100", "--cpu-devices", "2", "--out", str(out)])
    assert e.value.code == 2 and "--cpu-devices 2: a baseline run is one program" in (
        capsys.readouterr().err
    )
    assert not out.exists()  # nothing was written


def test_the_budget_of_a_dcs_run_is_its_median_env_steps_per_seed(tmp_path):
    """budget_of reads a DCS run's steps(seed, trial) (unreached trials are -1); a directory
    without results and a run without trial records are refused."""
    from dcsjax import results as R
    from dcsjax.validation import ConfigError

    run = tmp_path / "dcs"
    run.mkdir()
    steps = np.array([[10, 20, 30], [5, 5, -1], [100, 1, 1]], np.int32)  # sums 60, 10, 102
    arrays = {"steps": steps, "seed": np.arange(3), "trial": np.arange(3)}
    dims = {"steps": ["seed", "trial"], "seed": ["seed"], "trial": ["trial"]}
    R.save_arrays(run / "results", arrays, {"dims": dims, "coords": ["seed", "trial"]})
    assert BR.budget_of(run) == 60
    assert BR.budget_of(run, 0.5) == 30
    with pytest.raises(ConfigError, match="no results"):
        BR.budget_of(tmp_path)
    other = tmp_path / "other"
    other.mkdir()
    R.save_arrays(other / "results", {"seed": np.arange(3)}, {"dims": {"seed": ["seed"]}})
    with pytest.raises(ConfigError, match="not a DCS run"):
        BR.budget_of(other)


@pytest.fixture(scope="module")
def ppo_run(tmp_path_factory):
    """A short PPO run with the progress reward: 2 seeds x 49,152 env steps, 4 chunks."""
    from experiments.avoidance import resolve_config

    out = tmp_path_factory.mktemp("ppo") / "run"
    cfg = resolve_config(
        None,
        [
            "reward.progress=20",
            "reinforce.gamma=0.97",
            "evaluation.episodes=4",
            "controller.n_max=12",
        ],
        seeds=2,
        eval_steps=200,
    )
    settings = BR.make_settings("ppo", env_steps=40_000, checks=4)
    ds = BR.train(cfg, settings, out, log=False)
    return cfg, settings, out, ds


@pytest.mark.slow
def test_a_short_ppo_run_beats_the_policy_it_started_from(ppo_run):
    """The probe: with the progress reward every seed ends driving (>= 0.1 m/s, mean action,
    test world) with at most half the collisions per 100 m of its policy before learning
    (check 0, the same episodes' protocol)."""
    _, _, _, ds = ppo_run
    before = ds["check_collisions_per_100m"].values[:, 0]
    after = ds["final_collisions_per_100m"].sel(condition="test_mean").values
    speed = ds["final_speed"].sel(condition="test_mean").values
    assert (speed >= 0.1).all(), speed
    assert (after <= 0.5 * before).all(), (before, after)


def test_a_baseline_run_records_the_dcs_variables_and_its_costs(ppo_run):
    cfg, settings, out, ds = ppo_run
    n_chunks, chunk = settings["checks"], BR.chunk_steps(settings)
    assert chunk % BR.iteration_steps(settings) == 0 and n_chunks * chunk >= 40_000
    np.testing.assert_array_equal(ds["check_env_steps"].values[0], np.arange(5) * chunk)
    c = ds["check_train_collisions"].values
    assert (np.diff(c, axis=1) >= 0).all() and (c[:, 0] == 0).all()
    np.testing.assert_array_equal(c[:, -1], ds["train_collisions"].values)
    np.testing.assert_array_equal(ds["train_steps"].values, np.full(2, n_chunks * chunk))
    # the first passing check: the env steps and collisions recorded at it
    meets = ds["check_meets"].values.astype(bool)
    for s in range(2):
        j = int(np.argmax(meets[s])) if meets[s].any() else -1
        want = ds["check_env_steps"].values[s, j] if j >= 0 else -1
        assert int(ds["env_steps_to_first_check"].values[s]) == want
    # the learned-at-end flag is the final evaluation's, as for DCS
    np.testing.assert_array_equal(
        ds["learned_at_end"].values, ds["final_meets"].sel(condition="test_mean").values
    )
    summary = json.loads((out / "summary.json").read_text())
    assert summary["training"]["parameters_per_seed"] == _mlp_parameters()
    assert json.loads((out / "config.json").read_text())["baseline"] == settings


def _mlp_parameters():
    """PPO's actor (8 -> 64 -> 64 -> 2 and a log-std per action) and critic (8 -> 64 -> 64 -> 1)."""
    body = 8 * 64 + 64 + 64 * 64 + 64
    return (body + 64 * 2 + 2 + 2) + (body + 64 + 1)


def test_the_wanderer_drives_the_dcs_runs_final_episodes(ppo_run):
    """The final evaluation's episodes are the DCS run's: the wanderer (which no learner
    changes) gives the same totals as the DCS program's evaluation of the same seeds."""
    from experiments.avoidance import resolve
    from experiments.avoidance.evaluation import run_final_evaluation

    cfg, _, _, ds = ppo_run
    s = resolve(cfg, n_devices=1)
    agents = s.program.init(s.run_keys, s.params)["agent"]
    fin = run_final_evaluation(s.program, agents, s.params, s.run_keys, cfg)
    names = list(ds["condition"].values)
    for name in ("wanderer_test", "wanderer_train"):
        got = ds["final_episode_distance"].values[:, names.index(name)]
        np.testing.assert_array_equal(got, fin[name]["distance"])


def test_the_report_reads_a_baseline_run_beside_a_dcs_reference(ppo_run, tmp_path, tiny_config):
    """experiments.report names the learner and its budget in env steps, the trial-record
    columns (diverged, trapped, units, last 10 %) are dashes, and --versus compares the
    baseline with a DCS run of the same seeds (Newcombe's interval of the useful fractions)."""
    import experiments.avoidance as A
    from dcsjax.stats import newcombe_interval
    from experiments.report import record
    from experiments.report.formatting import markdown
    from experiments.report.tables import useful

    _, _, out, ds = ppo_run
    dcs = tmp_path / "dcs"
    ref = A.train(
        tiny_config(
            "evaluation.episodes=4", "evaluation.check_episodes=2", "evaluation.check_every=1"
        ),
        dcs,
        plots=False,
        log=False,
    )
    rec = record([out], versus_path=dcs)
    row = next(r for r in rec["conditions"] if r.get("learner") == "ppo")
    assert row["trials"] is None and "diverged" not in row
    assert row["env_steps"][1] == 4 * BR.chunk_steps(BR.make_settings("ppo", 40_000, 4))
    text = markdown(rec["conditions"], [], rec["versus"])
    assert "run: PPO, realistic, progress 20" in text
    assert f"2 × {row['env_steps'][1]:,.0f} env steps" in text
    assert "dcs: realistic, progress 0 | 2 × 6 |" in text
    (vs,) = rec["versus"]
    a, b = useful(ds), useful(ref)
    want = newcombe_interval(int(a.sum()), a.size, int(b.sum()), b.size)
    np.testing.assert_allclose(vs["useful_difference"], want)


def test_the_learning_curves_put_both_learners_on_env_steps(ppo_run, tmp_path, tiny_config):
    """The report's learning curves: per seed and check, a DCS run's env steps and training
    collisions are its finished trials' sums (a loop over its trial records), a baseline's its
    counters; the curves summarise them on env steps, and --curves draws both learners."""
    import experiments.avoidance as A
    from experiments.report import record
    from experiments.report.__main__ import main
    from experiments.report.tables import check_costs

    _, _, out, ppo = ppo_run
    dcs = tmp_path / "dcs"
    cfg = tiny_config(
        "evaluation.episodes=2", "evaluation.check_episodes=2", "evaluation.check_every=1"
    )
    ds = A.train(cfg, dcs, plots=False, log=False)
    x, c, meets = check_costs(ds)
    steps, coll, at = ds["steps"].values, ds["collided"].values, ds["check_trials"].values
    for s in range(ds.sizes["seed"]):
        for j in range(at.shape[1]):
            if at[s, j] < 0:
                assert np.isnan(x[s, j]) and np.isnan(c[s, j])
                continue
            assert x[s, j] == np.nansum(steps[s, : at[s, j]])
            assert c[s, j] == np.nansum(coll[s, : at[s, j]])
    x, c, meets = check_costs(ppo)
    np.testing.assert_array_equal(x, ppo["check_env_steps"].values)
    rows = {r["learner"]: r for r in record([dcs, out])["conditions"]}
    ppo_curves = rows["ppo"]["curves"]
    assert ppo_curves["collisions"]["grid"][-1] == x.max()
    assert ppo_curves["collisions"]["mid"][0] == 0.0  # check 0: before learning
    end = ppo_curves["passing"]["mid"][-1]
    assert end == meets[:, -1].mean()  # every seed's last check is at the budget
    assert rows["dcs"]["curves"]["passing"]["n"][0] == 0  # no DCS check before learning
    png = tmp_path / "curves.png"
    assert main([str(dcs), str(out), "--curves", str(png)]) == 0
    assert png.stat().st_size > 10_000


def test_a_baseline_run_in_held_out_rooms_drives_the_dcs_episodes(ppo_run, tmp_path, capsys):
    """experiments.baselines.heldout: the trained policies (from the checkpoint) in two
    held-out rooms on the DCS protocol's episodes. The wanderer's totals equal those of the
    DCS command on a DCS controller of the same configuration (the same poses and keys), the
    learned ones equal the learner's own episodes driven by hand with the rooms stream's keys
    and differ from its policy before learning; --save stores what the report then reads per
    least gap, and a DCS-only option is refused in one line."""
    import sim
    from experiments.avoidance import resolve, streams
    from experiments.avoidance.rooms import evaluate_rooms, load_rooms
    from experiments.baselines import heldout as BH
    from experiments.report import record
    from experiments.report.formatting import heldout_markdown

    cfg, _, out, _ = ppo_run
    rooms = sim.family.heldout_rooms(1.1)[:2]
    ds = BH.evaluate_rooms(out, rooms, episodes=2, steps=120)
    assert dict(ds.sizes) == {"seed": 2, "room": 2, "episode": 2}
    s = resolve(cfg, n_devices=1)
    agents = s.program.init(s.run_keys, s.params)["agent"]
    dcs = evaluate_rooms((cfg, agents), rooms, episodes=2, steps=120, log=None)
    np.testing.assert_array_equal(ds["wanderer_distance"].values, dcs["wanderer_distance"].values)
    # room 1 by hand: its start poses, the rooms stream's episodes (1, e), the mean action
    _, _, progs, ts = BR.load_trained(out)
    world = sim.family.room_stack(rooms).select(1)
    p = s.params["sim_test"].replace(world=world)
    poses = sim.free_poses(world, 2, seed=cfg["evaluation"]["pose_seed"])
    keys = streams.episode_keys(streams.stream(s.run_keys, "rooms"), 1, 2)
    mean = jnp.asarray(0, jnp.int32)
    tot = jax.device_get(progs.episodes(ts, p, poses, keys, mean, 120, True))
    np.testing.assert_array_equal(ds["distance"].values[:, 1], tot["distance"])
    before = progs.init(streams.stream(s.run_keys, "baseline"))
    tot0 = jax.device_get(progs.episodes(before, p, poses, keys, mean, 120, True))
    assert not np.array_equal(tot0["distance"], tot["distance"])
    # the command line: --save, then the report's held-out table names the learner
    argv = [str(out), "--gap", "1.1", "--rooms", "2", "--episodes", "2", "--steps", "120"]
    assert BH.main([*argv, "--save"]) == 0
    stored = load_rooms(out)
    np.testing.assert_array_equal(stored["useful"].values, ds["useful"].values)
    (row,) = record([out])["heldout"]
    assert row["min_gap"] == 1.1 and row["rooms"] == 2 and row["seeds"] == 2
    assert "PPO" in heldout_markdown([row])
    capsys.readouterr()
    assert BH.main([*argv, "--plot", str(tmp_path / "x.png")]) == 2
    assert capsys.readouterr().err.startswith("error: --plot is for DCS runs")
    from experiments.avoidance.rooms import main as dcs_main

    assert dcs_main(argv) == 2
    assert "is a baseline run: evaluate it with" in capsys.readouterr().err
