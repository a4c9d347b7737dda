"""Named variants beside paper mode, each against a hand computation: the progress reward
(reward.progress, per metre driven) and eq. 14 as printed (reinforce.eq14_as_printed)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sim
from dcsjax import network as net
from dcsjax.reinforce import ReinforceDCS, ReinforceParams
from experiments import avoidance as A
from experiments.avoidance.build import build_params
from experiments.avoidance.config import STATIC_KEYS
from sim.reference_numpy import NumpyLabmate


def _params(**kw):
    w = sim.fit_world(sim.training_world())
    return sim.make_params(w, config=sim.SimConfig(max_segments=w.max_segments), **kw)


def test_progress_reward_adds_its_weight_per_metre():
    p0, p5 = _params(), _params(reward_progress=5.0)
    prev = jnp.array([2.0, 1.5, 1.0, 2.0, 1.0, 1.0, 1.0, 1.0])
    now = jnp.array([1.8, 1.4, 1.2, 2.0, 1.0, 1.0, 1.0, 1.0])
    phi = lambda x: np.sqrt((np.asarray(x[:4]) - 0.2) / 1.8).mean()  # noqa: E731
    for collision, base in [(False, phi(now) - phi(prev)), (True, -100.0)]:
        r0 = float(sim.reinforcement(prev, now, collision, p0, 0.04))
        r5 = float(sim.reinforcement(prev, now, collision, p5, 0.04))
        assert r0 == pytest.approx(base, abs=1e-6)  # paper mode: the distance does not count
        assert r5 == pytest.approx(base + 5.0 * 0.04, abs=1e-5)
        ref = NumpyLabmate(p5, sim.SimConfig()).reward(
            np.asarray(prev), np.asarray(now), collision, 0.04
        )
        assert r5 == pytest.approx(ref, abs=1e-5)
    # the environment's own step earns w per metre it drove
    env = sim.LabmateEnv(sim.SimConfig(max_segments=p5.world.walls.shape[0]))
    _, s = env.reset(jax.random.PRNGKey(0), p5)
    key = jax.random.PRNGKey(1)
    _, _, r5, _, info = env.step(key, s, jnp.array([0.4, 0.0]), p5)
    _, _, r0, _, _ = env.step(key, s, jnp.array([0.4, 0.0]), p0)
    assert float(info["distance"]) > 0.0
    assert float(r5) - float(r0) == pytest.approx(5.0 * float(info["distance"]), rel=1e-5)


def test_progress_is_a_traced_config_key():
    cfg = A.resolve_config(sets=["reward.progress=5"])
    p = build_params(cfg)
    assert float(p["sim_train"].reward_progress) == 5.0 == float(p["sim_test"].reward_progress)
    assert ("reward", "progress") not in STATIC_KEYS
    with pytest.raises(Exception, match="reward_progress"):
        A.resolve_config(sets=["reward.progress=-1"])


def test_final_adds_weights_the_psi_difference_on_the_colliding_step():
    """reward.final_adds = a: a colliding step earns r_final + a·(Ψ_t − Ψ_{t−1}) (a = 0, the
    default, is our reading of the paper: r_final replaces the difference); a step without a
    collision is unchanged. Against the hand computation and the NumPy reference, traced (one
    compilation for every a), and a config key that reaches both worlds."""
    prev = jnp.array([2.0, 1.5, 1.0, 2.0, 1.0, 1.0, 1.0, 1.0])
    now = jnp.array([0.3, 1.4, 1.2, 0.5, 1.0, 1.0, 1.0, 1.0])
    phi = lambda x: np.sqrt((np.asarray(x[:4]) - 0.2) / 1.8).mean()  # noqa: E731
    d = phi(now) - phi(prev)
    assert d < -0.2  # the readings closed in: adding the difference makes the collision cost more
    # a wrapper of this test's own: jax.jit(sim.reinforcement) in another test of the same
    # worker would share its compilation cache, and _cache_size would count its entries too
    f = jax.jit(lambda *args: sim.reinforcement(*args))
    for a in (0.0, 0.5, 1.0):
        p = _params(reward_final_adds=a, reward_progress=5.0)
        ref = NumpyLabmate(p, sim.SimConfig())
        for collision, want in [(True, -100.0 + a * d), (False, d)]:
            r = float(f(prev, now, collision, p, 0.04))
            assert r == pytest.approx(want + 5.0 * 0.04, abs=1e-5), (a, collision)
            assert r == pytest.approx(
                ref.reward(np.asarray(prev), np.asarray(now), collision, 0.04)
            )
    assert f._cache_size() == 1  # a and collision are traced: one compilation
    p = build_params(A.resolve_config(sets=["reward.final_adds=1"]))
    assert float(p["sim_train"].reward_final_adds) == 1.0 == float(p["sim_test"].reward_final_adds)
    assert float(build_params(A.resolve_config())["sim_train"].reward_final_adds) == 0.0
    assert ("reward", "final_adds") not in STATIC_KEYS
    with pytest.raises(Exception, match=r"SimParams\.reward_final_adds = 2\.0 is out of range"):
        A.resolve_config(sets=["reward.final_adds=2"])


def test_eq14_as_printed_equals_beta_sigma_set_to_beta_mu():
    """With eq14_as_printed = 1 the σ update uses β_μ (the rate eq. 14 prints): one step equals
    the step with beta_sigma = beta_mu exactly, and differs from the default's."""
    rng = np.random.default_rng(0)
    ctl = ReinforceDCS(n_max=6, obs_dim=2, action_dim=2)
    state = net.from_prototypes(
        ctl.config,
        rng.random((3, 2)),
        {
            "mu": rng.normal(size=(3, 2)),
            "sigma": rng.uniform(0.2, 0.5, (3, 2)),
            "value": rng.normal(size=(3,)),
        },
        lateral=np.ones((3, 3)),
    )
    s0 = ctl.init(state=state)
    frozen = dict(eps_b=0.0, eps_n=0.0, err_threshold=1e9, act_threshold=0.0)
    dcs = net.DCSParams.create(d=0.8, **frozen)
    printed = ReinforceParams.create(dcs=dcs, beta_mu=0.05, beta_sigma=0.001, eq14_as_printed=1.0)
    tied = ReinforceParams.create(dcs=dcs, beta_mu=0.05, beta_sigma=0.05)
    ours = ReinforceParams.create(dcs=dcs, beta_mu=0.05, beta_sigma=0.001)

    def two_steps(p):
        k1, k2 = jax.random.split(jax.random.PRNGKey(3))
        s, _, _ = ctl.step(k1, s0, jnp.array([0.3, 0.6]), 0.0, False, False, p)
        s, _, _ = ctl.step(k2, s, jnp.array([0.4, 0.5]), 1.5, False, False, p)
        return np.asarray(s.net.outputs["sigma"])

    a, b, c = two_steps(printed), two_steps(tied), two_steps(ours)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
