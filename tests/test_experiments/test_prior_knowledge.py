"""Prior knowledge for the avoidance controller (paper §2.3, §4): rules from a file
(``controller.init = "rules"``), supervised pre-training on the simulator's wanderer
(``controller.init = "pretrained"``), and eq. 16 unchanged by default."""

import json
import math
import tomllib
from fnmatch import fnmatch
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sim
from dcsjax import fuzzy
from dcsjax import network as net
from dcsjax.validation import ConfigError
from experiments import avoidance as A
from experiments.avoidance import pretrain
from experiments.avoidance.build import build_params, controller, initial_agent, sim_config
from experiments.avoidance.cli import main
from experiments.avoidance.config import static_of, with_defaults
from experiments.avoidance.evaluation import CONDITIONS
from experiments.avoidance.program import get_program
from experiments.avoidance.streams import run_keys

ROOT = Path(__file__).resolve().parents[2]
LABMATE = A.rules_path("labmate")
RECORDS = json.loads(LABMATE.read_text())
NEW_KEYS = ("init", "rules", "pretrain_samples", "pretrain_units", "pretrain_networks")


def rules_cfg(path=LABMATE, *sets):
    return A.resolve_config(
        None, [f"controller.rules={json.dumps(str(path))}", "controller.init=rules", *sets]
    )


CTL = controller(100, "modulated")


@jax.jit
def _policy(agent, params, readings):
    return jax.vmap(lambda s: CTL.policy(agent, s, params)[:3])(readings)


def policy(agent, params, readings):
    """The controller's mean action μ (and σ, V) at each row of ``readings`` (host arrays)."""
    out = _policy(agent, params, jnp.asarray(readings, jnp.float32))
    return tuple(np.asarray(x) for x in out)


@jax.jit
def _readings(poses, p):
    """Noise-free sonar readings at ``poses`` (the simulator's distances, clipped and timed out
    as its readings are)."""
    return jax.vmap(lambda q: sim.sonar_readings(jax.random.key(0), sim.sonar_distances(q, p), p))(
        poses
    )


# ---- eq. 16 stays the default, bit for bit ------------------------------------------------------


def test_eq16_default_and_old_configs_give_todays_initial_agent_bit_for_bit():
    """A default config, and a saved one from before the new keys (filled by with_defaults),
    build the eq. 16 agent exactly as before: ctl.prior at the training world's time-out
    reading with (v0, σ_v⁰, σ_ω⁰), the same traced parameters (no initial network), and the
    jitted Program.init hands it to every seed unchanged."""
    cfg = A.resolve_config(None, [])
    assert [cfg["controller"][k] for k in NEW_KEYS] == ["eq16", None, 32_000, 50, 1]
    old = json.loads(json.dumps(cfg))
    for k in NEW_KEYS:
        del old["controller"][k]
    assert with_defaults(old) == cfg
    ctl = controller(100, "modulated")
    today = ctl.prior(2.0, 0.3, 0.1, 0.3)  # what initial_agent built before controller.init
    for c in (cfg, with_defaults(old)):
        params = build_params(c)
        assert set(params["prior"]) == {"v0", "sigma_v0", "sigma_w0"}
        got = initial_agent(ctl, params)
        assert jax.tree.structure(got) == jax.tree.structure(today)
        for x, y in zip(jax.tree.leaves(got), jax.tree.leaves(today)):
            assert x.dtype == y.dtype and np.array_equal(np.asarray(x), np.asarray(y))
    carry = get_program(static_of(cfg)).init(run_keys(0, 2), build_params(cfg))
    for x, y in zip(jax.tree.leaves(carry["agent"]), jax.tree.leaves(today)):
        for seed in range(2):
            assert np.array_equal(np.asarray(x)[seed], np.asarray(y))


# ---- rules from a file -------------------------------------------------------------------------


def test_imported_rules_reproduce_their_consequents_at_their_antecedents():
    """At each rule's center the controller's μ, σ, V are the Sugeno controller's output
    (dcsjax.fuzzy.sugeno: every rule fires, Gaussian memberships of width d). With the
    experiment's d = 1 m neighbouring rules overlap, and μ at a center differs from the rule's
    own μ by the overlap: at most Σ_{j≠r} w_j |μ_j − μ_r| / Σ_j w_j with w_j = exp(−‖e_r −
    e_j‖²/d²) (here up to 0.79 rad/s, rule 3 against its mirror rule 2); with d = 0.1 m (the
    nearest two centers are 0.33 m apart) every rule's consequent is reproduced within 1e-4."""
    cfg = rules_cfg()
    params = build_params(cfg)
    agent = initial_agent(CTL, params)
    ante = np.array([r["if"] for r in RECORDS])
    mu_r = np.array([r["then"]["mu"] for r in RECORDS])
    sig_r = np.array([r["then"]["sigma"] for r in RECORDS])
    assert int(agent.net.n_units) == len(RECORDS) == 9
    table = fuzzy.RuleTable.from_records(
        [{k: v for k, v in r.items() if k != "description"} for r in RECORDS]
    )
    table.links = np.ones((9, 9))  # hand-written rules: every rule in every neighbourhood
    d = float(params["agent"].dcs.d)
    assert d == 1.0
    mu, sigma, value = policy(agent, params["agent"], ante)
    for r in range(9):
        ref = fuzzy.sugeno(table, ante[r], d)
        np.testing.assert_allclose(mu[r], ref["mu"], atol=2e-6)
        np.testing.assert_allclose(sigma[r], ref["sigma"], atol=2e-6)
        w = np.exp(-((ante - ante[r]) ** 2).sum(1) / d**2)
        bound = (w[:, None] * np.abs(mu_r - mu_r[r])).sum(0) / w.sum()
        assert np.all(np.abs(mu[r] - mu_r[r]) <= bound + 1e-6), (r, mu[r], mu_r[r], bound)
    assert np.abs(value).max() == 0.0
    narrow = params["agent"].replace(dcs=params["agent"].dcs.replace(d=jnp.float32(0.1)))
    mu, sigma, value = policy(agent, narrow, ante)
    np.testing.assert_allclose(mu, mu_r, atol=1e-4)
    np.testing.assert_allclose(sigma, sig_r, atol=1e-4)


def _write(tmp_path, content, name="bad.json"):
    f = tmp_path / name
    f.write_text(content if isinstance(content, str) else json.dumps(content))
    return f


def _edit(r, key, value):
    recs = json.loads(json.dumps(RECORDS))
    if key.startswith("then."):
        recs[r]["then"][key[5:]] = value
    elif value is None:
        del recs[r][key]
    else:
        recs[r][key] = value
    return recs


@pytest.mark.parametrize(
    "content, pattern",
    [
        ('[{"if": [2, 2', r"not valid JSON"),
        ({"if": [2.0] * 8}, r"holds a JSON list of rules"),
        ([], r"holds no rule"),
        (_edit(3, "if", [2.0] * 7), r"rule 3 'if' has 7 entries: must be 8 numbers \(sonar"),
        (_edit(0, "if", "far"), r"rule 0 'if' must be 8 numbers"),
        (_edit(5, "if", [2.0] * 7 + [-0.5]), r"rule 5 'if' = .* out of range: must be >= 0"),
        (_edit(2, "then.sigma", [math.nan, 0.3]), r"rule 2 'then'\['sigma'\] = .*NaN.* not finite"),
        (_edit(4, "then.sigma", [-0.1, 0.3]), r"rule 4 'then'\['sigma'\] = \[-0.1, 0.3\] is out"),
        (_edit(4, "then.sigma", [0.0, 0.3]), r"rule 4 'then'\['sigma'\] .* must be > 0"),
        (_edit(6, "then.sigma", [0.1, 9.0]), r"rule 6 'then'\['sigma'\] .*\.sigma_max = 5"),
        (_edit(1, "then.mu", [0.3]), r"rule 1 'then'\['mu'\] has 1 entries: must be 2 numbers"),
        (_edit(1, "then.mu", [0.3, math.inf]), r"rule 1 'then'\['mu'\] = .*Infinity.* finite"),
        (_edit(7, "then.value", 1e6), r"rule 7 'then'\['value'\] = .*\.value_bound = 1"),
        (_edit(8, "then.value", [0.0]), r"rule 8 'then'\['value'\] must be one number"),
        (_edit(1, "then", {"mu": [0.3, 0.0], "sigma": [0.1, 0.3]}), r"rule 1 'then': missing 'val"),
        (_edit(2, "then", [0.3, 0.0]), r"rule 2 'then' must map"),
        (_edit(0, "then.sigmas", [0.1, 0.3]), r"rule 0 'then': unknown key 'sigmas'; did you mean"),
        (_edit(0, "iff", [2.0] * 8), r"rule 0: unknown key 'iff'; did you mean 'if'"),
        (_edit(3, "if", None), r"rule 3: missing key 'if'"),
        (_edit(2, "description", 5), r"rule 2 'description' must be text"),
        (_edit(0, "neighbours", [99]), r"rule 0: neighbour 99 is not another rule's index"),
        (_edit(1, "resource", -1.0), r"rule 1 'resource' = -1.0 is out of range"),
        (RECORDS[:2] + [5], r"rule 2 must be a record"),
    ],
)
def test_a_bad_rules_file_is_one_clear_error_before_compiling(tmp_path, content, pattern):
    """Each problem is one ConfigError that names the key, the file, the rule and the field —
    raised while the configuration is resolved, before anything is traced."""
    f = _write(tmp_path, content)
    with pytest.raises(ConfigError, match=pattern) as e:
        rules_cfg(f)
    msg = str(e.value)
    assert msg.startswith(f"controller.rules = {f}: ") and "\n" not in msg, msg


def test_rules_file_problems_that_depend_on_other_keys(tmp_path):
    with pytest.raises(ConfigError, match=r"9 rules do not fit the controller: controller\.n_max"):
        rules_cfg(LABMATE, "controller.n_max=5")
    with pytest.raises(ConfigError, match=rf"controller\.rules = {tmp_path}/none.json: no such"):
        rules_cfg(tmp_path / "none.json")
    with pytest.raises(ConfigError, match=r"controller\.rules = .*: cannot read the rules file"):
        rules_cfg(tmp_path)  # a directory
    # keys that only make sense together
    with pytest.raises(ConfigError, match=r"controller\.init = 'rules' needs controller\.rules"):
        A.resolve_config(None, ["controller.init=rules"])
    with pytest.raises(ConfigError, match=r"controller\.rules = .* only read with controller\.in"):
        A.resolve_config(None, [f"controller.rules={json.dumps(str(LABMATE))}"])
    with pytest.raises(ConfigError, match=r"controller\.rules = .* not 'pretrained'"):
        rules_cfg(LABMATE, "controller.init=pretrained")
    with pytest.raises(ConfigError, match=r"controller\.pretrain_units = 60 is out of range: must"):
        A.resolve_config(None, ["controller.init=pretrained", "n_max=40", "pretrain_units=60"])
    with pytest.raises(ConfigError, match=r"controller\.rules must be a path to a rules JSON"):
        A.resolve_config(None, ["controller.init=rules", "controller.rules=5"])
    with pytest.raises(ConfigError, match=r"controller\.init = 'rule' is not allowed"):
        A.resolve_config(None, ["controller.init=rule"])


def test_cli_rules_option(tmp_path, capsys):
    """``--rules FILE`` sets controller.rules and controller.init = rules; a bad file is one
    line on stderr, exit 2, nothing written."""
    assert main(["--rules", str(LABMATE), "--print-config"]) == 0
    c = json.loads(capsys.readouterr().out)["controller"]
    assert c["rules"] == str(LABMATE) and c["init"] == "rules"
    bad = _write(tmp_path, _edit(3, "if", [2.0] * 7))
    out = tmp_path / "run"
    assert main(["--rules", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: controller.rules = {bad}: rule 3 'if' has 7 entries")
    assert len(err.strip().splitlines()) == 1 and not out.exists()
    with pytest.raises(SystemExit):
        main(["--help"])
    assert "--rules" in capsys.readouterr().out


def test_the_rule_base_is_package_data():
    assert A.rules_path("labmate").is_file() and "labmate" in A.rules.available()
    with pytest.raises(ConfigError, match=r"no shipped rule base 'labmat'"):
        A.rules_path("labmat")
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    pattern = data["package-data"]["experiments.avoidance.rules"]
    assert any(fnmatch(LABMATE.name, p) for p in pattern)
    assert all(isinstance(r["description"], str) and r["description"] for r in RECORDS)


def _room():
    segs = [[[0, 0], [10, 0]], [[10, 0], [10, 10]], [[10, 10], [0, 10]], [[0, 10], [0, 0]]]
    return sim.make_world(segs, [5.0, 5.0, 0.0], max_segments=8)


def _facing_wall(dist, deg):
    """The pose whose front edge center is ``dist`` m from the wall x = 10, heading ``deg``
    degrees from the wall's normal (positive: counter-clockwise, the wall nearer on the
    robot's right)."""
    th = math.radians(deg)
    return np.array([10.0 - dist - 0.375 * math.cos(th), 5.0, th], np.float32)


@pytest.mark.parametrize("sonar", ["realistic", "ideal"])
def test_labmate_rules_turn_away_from_a_wall_on_the_correct_side(sonar):
    """The robot faces a wall at an angle: the simulator's sonar readings (noise-free) make the
    shipped rules turn it away from the wall — left (ω > 0) when the wall is nearer on its
    right (heading rotated counter-clockwise from the wall's normal), right when nearer on its
    left — and the closer the wall, the slower it drives; free space drives on at ~0.3 m/s."""
    params = build_params(rules_cfg(LABMATE, f"sim.sonar={sonar}"))
    agent = initial_agent(CTL, params)
    p = sim.make_params(_room(), sonar=sonar, noise=0.0, config=sim.SimConfig(max_segments=8))
    cases = [
        (dist, deg) for dist in (0.5, 0.8, 1.2) for deg in (-65, -50, -35, -20, 20, 35, 50, 65)
    ]
    mu, _, _ = policy(
        agent, params["agent"], _readings(jnp.asarray([_facing_wall(*c) for c in cases]), p)
    )
    for (dist, deg), (_, w) in zip(cases, mu):
        assert np.sign(w) == np.sign(deg) and abs(w) > 0.02, (sonar, dist, deg, w)
    head_on = jnp.asarray([_facing_wall(dist, 0.0) for dist in (0.5, 0.8, 1.2, 1.6)])
    mu, _, _ = policy(agent, params["agent"], _readings(head_on, p))
    assert np.all(np.diff(mu[:, 0]) > 0) and mu[0, 0] < 0.06  # nearer: slower; close: ~stop
    free, _, _ = policy(agent, params["agent"], np.full((1, 8), 2.0))
    assert abs(free[0, 0] - 0.3) < 0.02 and abs(free[0, 1]) < 1e-3


def test_labmate_rules_drive_away_from_a_wall_in_the_simulator():
    """Driven by its mean action for 6 s from 0.8 m in front of a wall at ±35°, the robot turns
    away on the side the wall is not (its heading leaves the wall's normal) and never touches
    it; the eq. 16 rule alone drives into it."""
    params = build_params(rules_cfg())
    ctl = controller(100, "modulated")
    rules_agent = initial_agent(ctl, params)
    eq16 = ctl.prior(2.0, 0.3, 0.1, 0.3)
    env = sim.LabmateEnv(sim.SimConfig(max_segments=8))
    p = env.default_params(_room())

    @jax.jit
    def drive(agent, pose):
        at = p.replace(world=p.world.replace(start=pose), heading_jitter=0.0 * p.dt)
        st = env.reset(jax.random.key(1), at)[1]

        def body(st, t):
            mu = ctl.policy(agent, st.readings, params["agent"])[0]
            st, _, info, _ = env.step_core(jax.random.key(t), st, mu, p)
            return st, (st.pose, info["collision"])

        return jax.lax.scan(body, st, jnp.arange(60))[1]

    for deg in (35.0, -35.0):
        pose = jnp.asarray(_facing_wall(0.8, deg))
        poses, coll = drive(rules_agent, pose)
        assert not np.any(np.asarray(coll)), deg
        heading = np.degrees(np.asarray(poses)[-1, 2])
        assert np.sign(heading) == np.sign(deg) and abs(heading) > 80, (deg, heading)
        assert np.any(np.asarray(drive(eq16, pose)[1]))


def test_a_new_rules_file_changes_values_not_the_program(tmp_path):
    """The rules are a traced value: another rule base (fewer rules, other values) gives the
    same carry shapes as eq. 16 and reuses the compiled init; its network holds its rules."""
    cfg = rules_cfg()
    other = _write(tmp_path, RECORDS[:4], "four.json")
    cfg4 = rules_cfg(other)
    st = static_of(cfg)
    assert st == static_of(cfg4) == static_of(A.resolve_config(None, []))
    prog = get_program(st)
    keys = run_keys(0, 2)  # as the other tests: one compiled init for rules and pre-training
    eq16 = jax.eval_shape(prog.init, keys, build_params(A.resolve_config(None, [])))
    carries = [prog.init(keys, build_params(cfg))]
    compiled = prog.init._cache_size()
    carries.append(prog.init(keys, build_params(cfg4)))
    assert prog.init._cache_size() == compiled  # the second rule base reused the program
    for c in carries:
        assert jax.tree.structure(c) == jax.tree.structure(eq16)
        for x, y in zip(jax.tree.leaves(c), jax.tree.leaves(eq16)):
            assert x.shape == y.shape and x.dtype == y.dtype
    n_units = [np.asarray(c["agent"].net.n_units) for c in carries]
    assert np.all(n_units[0] == 9) and np.all(n_units[1] == 4)
    np.testing.assert_array_equal(
        np.asarray(carries[1]["agent"].net.centers)[0, :4],
        np.float32([r["if"] for r in RECORDS[:4]]),
    )


# ---- supervised pre-training on the wanderer ---------------------------------------------------


@pytest.fixture(scope="module")
def pretrained():
    """The pre-trained agent as a run builds it (16,000 demonstrations, 50 units) and 16,000
    held-out readings: other start poses (free_poses seed 1; its robot 0, at the world's start
    like the training data's, is left out) and other sonar noise."""
    cfg = A.resolve_config(None, ["controller.init=pretrained", "pretrain_samples=16000"])
    params = build_params(cfg)
    agent = initial_agent(CTL, params)
    p = params["sim_train"]
    env = sim.LabmateEnv(sim_config(p.world.max_segments))
    xs, _ = pretrain.demonstrations(env, p, 16_000, seed=1)
    xs = xs[np.arange(len(xs)) % pretrain.N_POSES != 0]
    return cfg, params, agent, xs


def test_pretrained_controller_matches_the_wanderer_on_held_out_readings(pretrained):
    """μ of the pre-trained controller against sim.render.wander_policy on held-out readings.
    Measured (2-core CPU): RMSE 0.052 m/s in v and 0.27 rad/s in ω (the wanderer's own spread
    is 0.11 and 0.56; its ω saturates at ±1 within a few dm of reading, finer than the
    controller's d = 1 m can follow); the sign of ω agrees on 92 % of the readings where the
    wanderer turns at more than 0.3 rad/s. Bounds with margin: 0.08 and 0.35, 85 %, and at
    most half of the eq. 16 rule's error in ω."""
    cfg, params, agent, xs = pretrained
    from sim.render import wander_policy

    truth = np.asarray(jax.vmap(lambda s: wander_policy(s, params["sim_train"]))(jnp.asarray(xs)))
    mu, sigma, value = policy(agent, params["agent"], xs)
    rmse = np.sqrt(((mu - truth) ** 2).mean(0))
    assert rmse[0] < 0.08 and rmse[1] < 0.35, rmse
    turning = np.abs(truth[:, 1]) > 0.3
    assert turning.mean() > 0.2
    assert np.mean(np.sign(mu[turning, 1]) == np.sign(truth[turning, 1])) > 0.85
    eq16 = np.sqrt(((np.array([0.3, 0.0]) - truth) ** 2).mean(0))
    assert rmse[1] < 0.5 * eq16[1], (rmse, eq16)
    # [decision]s: every unit's σ is eq. 16's (σ_v⁰, σ_ω⁰), V = 0, resources 0; room is left
    units = np.asarray(agent.net.active)
    assert 10 < units.sum() <= cfg["controller"]["pretrain_units"] == 50
    sigma0 = np.float32([[0.1, 0.3]] * int(units.sum()))
    np.testing.assert_array_equal(np.asarray(agent.net.outputs["sigma"])[units], sigma0)
    np.testing.assert_allclose(sigma, np.broadcast_to([0.1, 0.3], sigma.shape), rtol=1e-6)
    assert np.all(value == 0.0) and np.all(np.asarray(agent.net.resource) == 0.0)


def test_pretraining_is_built_once_and_is_the_same_for_every_seed(pretrained, monkeypatch):
    """Building the parameters again (a resume, loading a run's agents, a sweep's next grid
    point) does not drive or fit again, and gives the same network; the compiled init hands
    every seed that network in the carry shapes of eq. 16; with neighbour lists
    (controller.lateral = lists) the network holds the same connections."""
    cfg, params, agent, _ = pretrained

    def refuse(*a, **k):
        raise AssertionError("pre-trained a second time")

    monkeypatch.setattr(pretrain, "demonstrations", refuse)
    monkeypatch.setattr(pretrain, "fit_mu", refuse)
    again = build_params(cfg)
    for x, y in zip(
        jax.tree.leaves(again["prior"]["net"]), jax.tree.leaves(params["prior"]["net"])
    ):
        assert np.array_equal(np.asarray(x), np.asarray(y))
    prog = get_program(static_of(cfg))
    keys = run_keys(0, 2)
    carry = prog.init(keys, params)
    shapes = jax.eval_shape(prog.init, keys, build_params(A.resolve_config(None, [])))
    assert jax.tree.structure(carry) == jax.tree.structure(shapes)
    for x, y in zip(jax.tree.leaves(carry["agent"].net), jax.tree.leaves(agent.net)):
        assert np.array_equal(np.asarray(x)[0], np.asarray(y))
        assert np.array_equal(np.asarray(x)[1], np.asarray(y))
    lists_cfg = A.resolve_config(None, [*_sets(cfg), "controller.lateral=lists"])
    lists = build_params(lists_cfg)["prior"]["net"]
    dense = params["prior"]["net"]
    np.testing.assert_array_equal(net.lateral_matrix(lists), net.lateral_matrix(dense))
    np.testing.assert_array_equal(lists.centers, dense.centers)


def test_several_pretrained_networks_one_per_run_from_its_prior_stream():
    """controller.pretrain_networks = 3: network j is the one pre-training builds alone at
    demonstration seed j (the default network is j = 0), the three differ, and each run of the
    compiled init starts from network randint(fold_in(fold_in(run_key, 11), 0), 0, 3), the
    index written out here from jax.random, not from streams.prior_index."""
    small = ["controller.init=pretrained", "pretrain_samples=2000", "pretrain_units=20"]
    cfg = A.resolve_config(None, [*small, "controller.pretrain_networks=3"])
    params = build_params(cfg)
    nets = params["prior"]["net"]
    assert nets.centers.shape[0] == 3
    alone = build_params(A.resolve_config(None, small))["prior"]["net"]
    p_sim = params["sim_train"]
    env = sim.LabmateEnv(sim_config(p_sim.world.max_segments))
    for j in range(3):
        one = pretrain.pretrained_network(
            CTL,
            env,
            p_sim,
            params["agent"].dcs,
            0.1,
            0.3,
            n_samples=2000,
            n_units=20,
            seed=j,
        )
        for x, y in zip(jax.tree.leaves(one), jax.tree.leaves(nets)):
            np.testing.assert_array_equal(np.asarray(y)[j], np.asarray(x))
    for x, y in zip(jax.tree.leaves(alone), jax.tree.leaves(nets)):
        np.testing.assert_array_equal(np.asarray(y)[0], np.asarray(x))
    c = np.asarray(nets.centers)
    assert not np.array_equal(c[0], c[1]) and not np.array_equal(c[1], c[2])
    keys = run_keys(0, 12)
    agents = get_program(static_of(cfg)).init(keys, params)["agent"]
    want = [
        int(jax.random.randint(jax.random.fold_in(jax.random.fold_in(k, 11), 0), (), 0, 3))
        for k in keys
    ]
    assert len(set(want)) == 3  # these 12 runs use every network
    for r, j in enumerate(want):
        np.testing.assert_array_equal(np.asarray(agents.net.centers)[r], c[j])
        np.testing.assert_array_equal(
            np.asarray(agents.net.outputs["mu"])[r], np.asarray(nets.outputs["mu"])[j]
        )


def test_a_run_of_several_pretrained_networks_records_each_seeds_network(tiny_config):
    """The results dataset's ``prior_network``: per seed, the network its ``prior`` stream drew
    (written out from jax.random)."""
    cfg = tiny_config(
        "controller.init=pretrained",
        "pretrain_samples=500",
        "pretrain_units=8",
        "controller.pretrain_networks=2",
        "evaluation.episodes=0",
        seeds=6,
    )
    ds = A.train(cfg, plots=False, log=False)
    keys = run_keys(cfg["run"]["root_seed"], 6)
    want = [
        int(jax.random.randint(jax.random.fold_in(jax.random.fold_in(k, 11), 0), (), 0, 2))
        for k in keys
    ]
    assert ds["prior_network"].values.tolist() == want and len(set(want)) == 2


def test_several_pretrained_networks_need_pretraining():
    with pytest.raises(ConfigError, match=r"controller\.pretrain_networks = 2 .*'eq16'"):
        A.resolve_config(None, ["controller.pretrain_networks=2"])
    with pytest.raises(ConfigError, match=r"controller\.pretrain_networks = 0 .*\[1, 1024\]"):
        A.resolve_config(None, ["controller.init=pretrained", "controller.pretrain_networks=0"])


def _sets(cfg):
    """``--set`` strings of every controller key of ``cfg`` that differs from the default."""
    c = cfg["controller"]
    return [
        f"controller.{k}={json.dumps(v)}" for k, v in c.items() if v != A.DEFAULTS["controller"][k]
    ]


def test_rules_follow_the_lateral_storage():
    """controller.lateral = lists: the rules network has the same connections (all pairs) as the
    dense one, and the same consequents."""
    dense = build_params(rules_cfg())["prior"]["net"]
    lists = build_params(rules_cfg(LABMATE, "controller.lateral=lists"))["prior"]["net"]
    c = np.asarray(net.lateral_matrix(lists))
    np.testing.assert_array_equal(c, np.asarray(net.lateral_matrix(dense)))
    assert np.all(c[:9, :9] == 1.0 - np.eye(9)) and not c[9:].any()
    for k in ("mu", "sigma", "value"):
        np.testing.assert_array_equal(lists.outputs[k], dense.outputs[k])


def test_evaluate_initial_is_the_final_evaluation_of_a_controller_that_cannot_learn():
    """Every rate zero, no insertion, no forgetting, no deletion: training leaves the prior as it
    was, so its final evaluation (same seeds, same episode keys) must equal evaluate_initial's
    bit for bit; a prior that learns must not."""
    frozen = dict(
        reinforce__beta=0.0,
        reinforce__beta_mu=0.0,
        reinforce__beta_sigma=0.0,
        dcs__eps_b=0.0,
        dcs__eps_n=0.0,
        dcs__act_threshold=0.0,
        dcs__err_threshold=1e30,
        dcs__alpha=1.0,
        dcs__theta=0.0,
    )
    kw = dict(
        seeds=3,
        trials=4,
        chunk_steps=300,
        eval_steps=200,
        evaluation__episodes=4,
        controller__n_max=30,
        controller__init="rules",
        controller__rules=str(A.rules_path("labmate")),
    )
    ev = A.evaluate_initial(**kw)
    assert list(ev.condition.values) == list(CONDITIONS)
    ds = A.train(**kw, **frozen, log=False)
    for v in ("final_speed", "final_collisions_per_100m", "final_meets"):
        np.testing.assert_array_equal(ds[v].values, ev[v].values, err_msg=v)
    learned = A.train(**kw, log=False)
    mean = dict(condition="test_mean")
    assert not np.array_equal(learned.final_speed.sel(mean).values, ev.final_speed.sel(mean).values)
    # the wanderer does not depend on the controller: the same either way
    w = dict(condition="wanderer_test")
    np.testing.assert_array_equal(learned.final_speed.sel(w).values, ev.final_speed.sel(w).values)
