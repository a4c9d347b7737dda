"""The gymnax client (sim.gymnax_env): gymnax's interface, wrappers and semantics, against
independent truth (own accumulation, hand-computed eqs. 17-18, ray casts, geometry)."""

import importlib
import math
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("gymnax")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
from gymnax.environments import environment  # noqa: E402
from gymnax.wrappers.purerl import FlattenObservationWrapper, LogWrapper  # noqa: E402

import sim  # noqa: E402
from dcsjax.validation import ConfigError  # noqa: E402
from sim.gymnax_env import LabmateGymnax  # noqa: E402

N_ENVS, N_STEPS = 16, 300
ENV = LabmateGymnax()  # training world, realistic sonar, orient mode
WRAPPED = LogWrapper(FlattenObservationWrapper(ENV))
START = np.asarray(ENV.default_params.sim.world.start)


def psi_by_hand(readings):
    """Eqs. 17-18 with the paper's constants: x in [0.2, 2] m, c_i = 1 on sonars 0-3 (float64
    arithmetic on the float32 values the simulator holds: sqrt is steep near x_min)."""
    x = np.asarray(readings, np.float64)
    x_min, x_max = float(np.float32(0.2)), 2.0
    phi = np.sqrt(np.clip((x - x_min) / (x_max - x_min), 0.0, 1.0))
    return phi[..., :4].mean(-1)


@jax.jit
def rollout(key, params, scale):
    """N_ENVS x N_STEPS under LogWrapper(FlattenObservationWrapper(env)), shared params;
    actions ``scale * U(box widened by 25 % on each side)`` (scale 0: stand still)."""
    k0, k1 = jax.random.split(key)
    obs0, st0 = jax.vmap(WRAPPED.reset, in_axes=(0, None))(jax.random.split(k0, N_ENVS), params)
    space = WRAPPED.action_space(params)
    lo, hi = space.low, space.high

    def body(carry, k):
        obs, st = carry
        ka, ks = jax.random.split(k)
        u = jax.random.uniform(ka, (N_ENVS, 2), minval=-0.25, maxval=1.25)
        a = scale * (lo + u * (hi - lo))
        nobs, nst, r, te, tr, info = jax.vmap(WRAPPED.step, in_axes=(0, 0, 0, None))(
            jax.random.split(ks, N_ENVS), st, a, params
        )
        out = {
            "prev_obs": obs,
            "obs": nobs,
            "reward": r,
            "terminated": te,
            "truncated": tr,
            "final_obs": info["final_observation"],
            "ret": info["returned_episode_returns"],
            "length": info["returned_episode_lengths"],
            "returned": info["returned_episode"],
            "collision": info["collision"],
            "time": nst.env_state.time,
            "pose": nst.env_state.sim.pose,
            "vel": nst.env_state.sim.vel,
        }
        return (nobs, nst), out

    _, out = jax.lax.scan(body, (obs0, st0), jax.random.split(k1, N_STEPS))
    return out


@pytest.fixture(scope="module")
def runs():
    """One compilation, three traced parameter sets (defaults; a 20-step limit standing still;
    reward_collision = -50 with a 37-step limit)."""
    p0 = ENV.default_params
    p20 = ENV.make_params(max_steps_in_episode=20)
    p37 = ENV.make_params(max_steps_in_episode=37, reward_collision=-50.0)
    out = {
        "default": rollout(jax.random.key(0), p0, 1.0),
        "still20": rollout(jax.random.key(1), p20, 0.0),
        "r50": rollout(jax.random.key(2), p37, 1.0),
    }
    out = jax.tree.map(np.asarray, out)
    return out, rollout._cache_size()


def test_env_is_a_gymnax_environment_with_its_spaces():
    p = ENV.default_params
    assert isinstance(ENV, environment.Environment)
    assert isinstance(p, environment.EnvParams) and int(p.max_steps_in_episode) == 200
    assert ENV.num_actions == 2 and ENV.name == "Labmate"
    a = ENV.action_space(p)
    np.testing.assert_allclose(a.low, [0.0, -1.0])
    np.testing.assert_allclose(a.high, [0.5, 1.0])
    assert a.shape == (2,)
    o = WRAPPED.observation_space(p)
    assert o.shape == (8,) and math.isclose(float(o.low), 0.2, rel_tol=1e-6)
    assert math.isclose(float(o.high), 2.0)
    # the spaces follow the traced params
    q = ENV.make_params(v_max=0.3, omega_max=0.5, x_max=3.0)
    np.testing.assert_allclose(ENV.action_space(q).high, [0.3, 0.5])
    assert math.isclose(float(ENV.observation_space(q).high), 3.0)
    with pytest.raises(ConfigError, match="reset_mode"):
        LabmateGymnax(reset_mode="respawn")
    with pytest.raises(ConfigError, match="max_steps_in_episode"):
        ENV.make_params(max_steps_in_episode=0)


def test_log_wrapper_returns_equal_own_sums_and_terminal_rewards(runs):
    out = runs[0]["default"]
    te, tr, r = out["terminated"], out["truncated"], out["reward"]
    done = te | tr
    assert te.sum() >= 5, "random actions should collide a few times in 4800 steps"
    assert not np.any(te & tr)
    assert np.array_equal(out["returned"], done)
    np.testing.assert_array_equal(te, out["collision"])
    # a collision's reward is the paper's r_final
    np.testing.assert_array_equal(r[te], -100.0)
    acc = np.zeros(N_ENVS, np.float32)
    steps = np.zeros(N_ENVS, np.int64)
    checked = 0
    for t in range(N_STEPS):
        acc += r[t]
        steps += 1
        for i in np.flatnonzero(done[t]):
            np.testing.assert_allclose(out["ret"][t, i], acc[i], rtol=1e-5, atol=1e-4)
            assert out["length"][t, i] == steps[i]
            checked += 1
        acc[done[t]] = 0.0
        steps[done[t]] = 0
    assert checked == done.sum()
    # gymnax: final_observation == obs unless the episode ended
    np.testing.assert_array_equal(out["final_obs"][~done], out["obs"][~done])
    assert not np.array_equal(out["final_obs"][done], out["obs"][done])


def test_reward_is_eqs_17_18_of_the_observations(runs):
    out = runs[0]["default"]
    te = out["terminated"]
    by_hand = psi_by_hand(out["final_obs"]) - psi_by_hand(out["prev_obs"])
    np.testing.assert_allclose(out["reward"][~te], by_hand[~te], atol=2e-6)
    assert np.abs(by_hand[~te]).max() > 1e-2  # the rewards are not all trivially zero
    p = ENV.default_params.sim
    lib = jax.vmap(jax.vmap(sim.reinforcement, in_axes=(0, 0, 0, None)), in_axes=(0, 0, 0, None))
    np.testing.assert_allclose(
        out["reward"], lib(out["prev_obs"], out["final_obs"], out["collision"], p), atol=1e-6
    )


def test_observations_lie_in_the_space_and_actions_are_clipped(runs):
    out = runs[0]["default"]
    p = ENV.default_params
    space = WRAPPED.observation_space(p)
    contains = jax.vmap(space.contains)
    for key in ("obs", "final_obs"):
        assert bool(jnp.all(contains(out[key].reshape(-1, 8))))
    assert not bool(space.contains(jnp.full(8, 2.01)))
    a = ENV.action_space(p)
    v = out["vel"].reshape(-1, 2)
    assert np.all((v >= np.asarray(a.low) - 1e-6) & (v <= np.asarray(a.high) + 1e-6))

    # a command outside the box acts as the clipped one (10 steps: past the acceleration
    # ramp), in open space (a 0.5 m circle from (5, 4) heading north)
    def drive(cmd):
        _, s = ENV.reset_to_pose(jax.random.key(3), jnp.array([5.0, 4.0, math.pi / 2]), p)
        for t in range(10):
            _, s, _, te, tr, _ = ENV.step(jax.random.key(t), s, cmd, p)
            assert not (te or tr)
        return np.asarray(s.sim.pose), np.asarray(s.sim.vel)

    wild = drive(jnp.array([3.0, -7.0]))
    clipped = drive(jnp.clip(jnp.array([3.0, -7.0]), a.low, a.high))
    inside = drive(jnp.array([0.45, -0.9]))
    np.testing.assert_array_equal(wild[0], clipped[0])
    np.testing.assert_allclose(wild[1], [0.5, -1.0])
    assert not np.allclose(wild[0], inside[0])


def test_truncation_exactly_at_max_steps_in_episode(runs):
    out = runs[0]["still20"]
    t = np.arange(1, N_STEPS + 1)[:, None]
    expected = np.broadcast_to(t % 20 == 0, (N_STEPS, N_ENVS))
    assert not out["terminated"].any()
    np.testing.assert_array_equal(out["truncated"], expected)
    np.testing.assert_array_equal(out["length"][expected], 20)
    np.testing.assert_array_equal(out["time"], np.broadcast_to(t % 20, (N_STEPS, N_ENVS)))
    # orient mode, standing at the start: a truncation turns the robot on the spot (no
    # back-up needed there), it stays where it is
    np.testing.assert_allclose(
        out["pose"][..., :2], np.broadcast_to(START[:2], out["pose"][..., :2].shape)
    )
    turned = out["pose"][1:, :, 2] != out["pose"][:-1, :, 2]
    np.testing.assert_array_equal(turned, expected[1:])


def test_traced_params_change_results_without_recompiling(runs):
    out, cache_size = runs
    assert cache_size == 1
    r50 = out["r50"]
    te, tr = r50["terminated"], r50["truncated"]
    assert te.any() and tr.any()
    np.testing.assert_array_equal(r50["reward"][te], -50.0)
    np.testing.assert_array_equal(r50["length"][tr], 37)
    assert np.all(r50["length"][te] <= 37)
    assert not np.any(te & tr)


HEADINGS = jnp.array([0.0, math.pi / 2, -math.pi / 2, -math.pi / 4])  # >= 1 m of free path


def _straight(env, key, params, steps=200):
    """Robots placed at the start (reset_to_pose, four headings) driving straight at full
    speed until they hit something."""
    n = len(HEADINGS)
    poses = jnp.stack([jnp.full(n, START[0]), jnp.full(n, START[1]), HEADINGS], axis=1)
    obs, st = jax.vmap(env.reset_to_pose, in_axes=(0, 0, None))(
        jax.random.split(key, n), poses, params
    )
    a = jnp.broadcast_to(jnp.array([0.5, 0.0]), (n, 2))

    def body(st, k):
        _, nst, _, te, tr, info = jax.vmap(env.step, in_axes=(0, 0, 0, None))(
            jax.random.split(k, n), st, a, params
        )
        out = (te, tr, info["pose"], nst.sim.pose, nst.time, info["orient_ok"])
        return nst, out + (info["orient_backup"],)

    _, out = jax.lax.scan(body, st, jax.random.split(key, steps))
    return out


def _first_collisions(te):
    assert te.any(axis=0).all(), "every robot driving straight must hit something"
    return te.argmax(axis=0)


def test_orient_mode_starts_the_next_episode_where_the_robot_is():
    p = ENV.make_params(max_steps_in_episode=1000)
    out = jax.jit(lambda k, q: _straight(ENV, k, q))(jax.random.key(5), p)
    te, tr, term_pose, new_pose, time, ok, backup = map(np.asarray, out)
    assert not tr.any()
    first = _first_collisions(te)
    idx = (first, np.arange(len(first)))
    after, at, b = new_pose[idx], term_pose[idx], backup[idx]
    assert np.all(time[idx] == 0) and np.all(ok[idx])
    assert np.all(np.linalg.norm(at[:, :2] - START[:2], axis=1) > 1.0)  # drove away first
    # not teleported: the orientation behaviour only backs up along the heading (at most
    # 0.9 m, SimConfig.orient_backups) and turns on the spot
    assert np.all(np.abs(b) <= 0.9 + 1e-6)
    u = np.stack([np.cos(at[:, 2]), np.sin(at[:, 2])], axis=1)
    np.testing.assert_allclose(after[:, :2], at[:, :2] - b[:, None] * u, atol=1e-4)
    assert np.all(np.linalg.norm(after[:, :2] - START[:2], axis=1) > 0.1)
    # and the new pose is collision-free, no trigger sonar within trigger_dist
    for pose in jnp.asarray(after):
        assert float(sim.clearance(pose, p.sim)) > 0.0
        assert float(jnp.min(sim.sonar_distances(pose, p.sim)[:4])) >= 0.2


def test_teleport_mode_restarts_at_the_start_position():
    env = LabmateGymnax(reset_mode="teleport")
    p = env.make_params(max_steps_in_episode=1000)
    out = jax.jit(lambda k, q: _straight(env, k, q))(jax.random.key(5), p)
    te, tr, term_pose, new_pose, time, ok, backup = map(np.asarray, out)
    first = _first_collisions(te)
    idx = (first, np.arange(len(first)))
    assert np.all(time[idx] == 0)
    assert np.all(np.linalg.norm(term_pose[idx][:, :2] - START[:2], axis=1) > 1.0)
    np.testing.assert_array_equal(new_pose[idx][:, :2], np.broadcast_to(START[:2], (4, 2)))


def test_per_env_worlds_equal_each_world_alone():
    worlds = [sim.training_world(), sim.test_world()]
    pw = ENV.params_for_worlds(worlds)
    assert all(leaf.shape[0] == 2 for leaf in jax.tree.leaves(pw))
    assert ENV.params_axes(pw) == 0
    steps = 12
    keys = jax.random.split(jax.random.key(6), (steps + 1) * 2).reshape(steps + 1, 2)
    actions = jnp.broadcast_to(jnp.array([0.4, 0.3]), (steps, 2, 2))

    @jax.jit
    def both_worlds(params):
        obs, st = jax.vmap(ENV.reset)(keys[0], params)

        def body(st, ka):
            obs, st, *_ = jax.vmap(ENV.step, in_axes=(0, 0, 0, 0))(ka[0], st, ka[1], params)
            return st, obs

        _, seq = jax.lax.scan(body, st, (keys[1:], actions))
        return jnp.concatenate([obs[None], seq])

    both = np.asarray(both_worlds(pw))
    assert not np.allclose(both[:, 0], both[:, 1])
    for i, w in enumerate(worlds):  # each world alone: its own env, one robot, gymnax's API
        alone = ENV if i == 0 else LabmateGymnax(world=w)
        obs, st = alone.reset(keys[0, i])
        seq = [obs]
        for t in range(steps):
            obs, st, *_ = alone.step(keys[t + 1, i], st, actions[t, i])
            seq.append(obs)
        # (vmapped and single-robot programs may round differently in the last bit)
        np.testing.assert_allclose(both[:, i], np.stack(seq), rtol=1e-5, atol=1e-5)
    # a stacked World gives the same params
    ps = ENV.params_for_worlds(sim.stack_worlds(worlds))
    np.testing.assert_array_equal(ps.sim.world.walls, pw.sim.world.walls)


def _compare_batch_step(env, p, poses=None, n=16, steps=60):
    axes = env.params_axes(p)
    vstep = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, axes)))
    keys = jax.random.split(jax.random.key(7), n)
    if poses is None:
        _, s1 = jax.vmap(env.reset, in_axes=(0, axes))(keys, p)
    else:
        _, s1 = jax.vmap(env.reset_to_pose, in_axes=(0, 0, axes))(keys, poses, p)
    s2 = s1
    ends = np.zeros(2, int)
    for t in range(steps):
        k = jax.random.split(jax.random.key(t), n)
        a = jax.random.uniform(jax.random.key(1000 + t), (n, 2), minval=-0.2, maxval=1.0)
        o1, s1, r1, te1, tr1, i1 = vstep(k, s1, a, p)
        o2, s2, r2, te2, tr2, i2 = env.batch_step(k, s2, a, p)
        leaves = zip(
            jax.tree.leaves((o1, s1, r1, te1, tr1)), jax.tree.leaves((o2, s2, r2, te2, tr2))
        )
        for x, y in leaves:
            np.testing.assert_array_equal(x, y)
        np.testing.assert_array_equal(i1["orient_turn"], i2["orient_turn"])
        ends += [int(te1.sum()), int(tr1.sum())]
    assert ends[0] > 0 and ends[1] > 0, "the comparison must cover collisions and truncations"


def test_batch_step_equals_vmapped_step_orient_per_env_worlds():
    worlds = [sim.training_world(), sim.test_world()] * 8
    p = ENV.params_for_worlds(worlds, ENV.make_params(max_steps_in_episode=25), broadcast=False)
    assert p.sim.cone_width.shape == () and p.sim.world.walls.shape[0] == 16
    _compare_batch_step(ENV, p)


def test_batch_step_equals_vmapped_step_teleport():
    env = LabmateGymnax(reset_mode="teleport")
    # start near the training world's left wall, facing it, so that collisions come soon
    poses = jnp.stack([jnp.full(16, 0.9), 1.0 + 0.5 * jnp.arange(16), jnp.full(16, math.pi)], 1)
    _compare_batch_step(env, env.make_params(max_steps_in_episode=25), poses)


def test_reset_to_pose_reads_the_ideal_sonars():
    room = np.array([[0, 0, 3, 0], [3, 0, 3, 3], [3, 3, 0, 3], [0, 3, 0, 0]], float)
    world = sim.make_world(room, (1.5, 1.5, 0.0), max_segments=8)
    env = LabmateGymnax(world=world, sonar="ideal")
    p = env.default_params
    pose = jnp.array([1.5, 0.5, 2 * math.pi + 0.3])  # theta wraps to 0.3
    obs, st = env.reset_to_pose(jax.random.key(8), pose, p)
    np.testing.assert_allclose(st.sim.pose, [1.5, 0.5, 0.3], atol=1e-6)
    assert int(st.time) == 0 and np.all(np.asarray(st.sim.vel) == 0)
    lib = np.clip(np.asarray(sim.sonar_distances(st.sim.pose, p.sim)), 0.2, 2.0)
    np.testing.assert_allclose(obs, lib, rtol=1e-6)
    # by hand: one ray per sonar from its mount to the walls of the 3 x 3 m room
    x, y, th = 1.5, 0.5, 0.3
    hand = []
    for mx, my, ma in np.asarray(sim.DEFAULT_MOUNTS, np.float64):
        px = x + mx * math.cos(th) - my * math.sin(th)
        py = y + mx * math.sin(th) + my * math.cos(th)
        dx, dy = math.cos(th + ma), math.sin(th + ma)
        ts = [(3 - px) / dx if dx > 0 else -px / dx, (3 - py) / dy if dy > 0 else -py / dy]
        hand.append(min(ts))
    hand = np.clip(hand, 0.2, 2.0)
    np.testing.assert_allclose(obs, hand, rtol=1e-5)
    assert hand.min() == 0.2 and hand.max() == 2.0  # both clips are exercised
    # realistic sonar: the same pose with 5 % noise, readings within the clip range
    obs_r, _ = ENV.reset_to_pose(jax.random.key(9), jnp.array([5.0, 4.0, 1.0]))
    assert ENV.observation_space(ENV.default_params).contains(obs_r)


def test_missing_gymnax_names_the_extra(monkeypatch):
    for name in [m for m in sys.modules if m == "gymnax" or m.startswith("gymnax.")]:
        monkeypatch.setitem(sys.modules, name, None)
    monkeypatch.delitem(sys.modules, "sim.gymnax_env")
    with pytest.raises(ImportError, match=r"dcsjax\[gymnax\]"):
        importlib.import_module("sim.gymnax_env")


def test_sim_does_not_import_gymnax():
    code = "import sys, sim; assert 'gymnax' not in sys.modules and 'flax' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)
