"""The REINFORCE + critic controller (paper §3) against independent truth."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dcsjax import broadcast
from dcsjax import network as net
from dcsjax.reinforce import ReinforceDCS, ReinforceParams, eligibilities, prior_rule
from dcsjax.validation import ConfigError

FROZEN_DCS = dict(eps_b=0.0, eps_n=0.0, err_threshold=1e9, act_threshold=0.0)


def _agent(n_max=6, obs_dim=2, seed=0, k=3, d=0.8):
    rng = np.random.default_rng(seed)
    ctl = ReinforceDCS(n_max=n_max, obs_dim=obs_dim, action_dim=2)
    state = net.from_prototypes(
        ctl.config,
        rng.random((k, obs_dim)),
        {
            "mu": rng.normal(size=(k, 2)),
            "sigma": rng.uniform(0.2, 0.5, (k, 2)),
            "value": rng.normal(size=(k,)),
        },
        lateral=np.ones((k, k)),
    )
    return ctl, ctl.init(state=state)


def test_eligibilities_equal_grad_of_log_likelihood():
    """Eq. (13) against jax.grad of ln g(u; μ(θ), σ(θ)) through the readout (eq. 9)."""
    rng = np.random.default_rng(1)
    act = jnp.asarray(rng.dirichlet(np.ones(5)), jnp.float32)
    mu_j = jnp.asarray(rng.normal(size=(5, 2)), jnp.float32)
    sig_j = jnp.asarray(rng.uniform(0.2, 0.6, (5, 2)), jnp.float32)
    u = jnp.asarray(rng.normal(size=2), jnp.float32)

    def loglik(mu_j, sig_j):
        mu, sigma = act @ mu_j, act @ sig_j
        return jnp.sum(-0.5 * ((u - mu) / sigma) ** 2 - jnp.log(sigma) - 0.5 * jnp.log(2 * jnp.pi))

    g_mu, g_sig = jax.grad(loglik, argnums=(0, 1))(mu_j, sig_j)
    e_mu, e_sig = eligibilities(u, act @ mu_j, act @ sig_j, act)
    np.testing.assert_allclose(np.asarray(e_mu), np.asarray(g_mu), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.asarray(e_sig), np.asarray(g_sig), rtol=1e-5, atol=1e-6)


def test_two_steps_against_hand_computation():
    """Time alignment: r(t) judges u_{t−1}; updates use a, u, μ, σ of step t−1 (eqs. 11–14)."""
    ctl, s0 = _agent()
    p = ReinforceParams.create(
        beta=0.3,
        beta_mu=0.05,
        beta_sigma=0.02,
        gamma=0.8,
        lambda_=1.0,
        sigma_min=0.01,
        dcs=net.DCSParams.create(d=0.8, **FROZEN_DCS),
    )
    x1, x2 = jnp.array([0.3, 0.4]), jnp.array([0.6, 0.2])
    k1, k2 = jax.random.split(jax.random.PRNGKey(0))
    step = jax.jit(ctl.step)
    s1, u1, i1 = step(k1, s0, x1, 123.0, False, False, p)  # no previous action: no learning
    assert float(i1.td_error) == 0.0
    for leaf in ("mu", "sigma", "value"):
        np.testing.assert_array_equal(
            np.asarray(s1.net.outputs[leaf]), np.asarray(s0.net.outputs[leaf])
        )
    a1 = np.asarray(net.forward(s0.net, x1, p.dcs).act, np.float64)
    out0 = {k: np.asarray(v, np.float64) for k, v in s0.net.outputs.items()}
    mu1, sig1, v1 = a1 @ out0["mu"], a1 @ out0["sigma"], a1 @ out0["value"]
    np.testing.assert_allclose(np.asarray(i1.mu), mu1, rtol=1e-5)

    r = -1.5
    s2, _, i2 = step(k2, s1, x2, r, False, False, p)
    a2 = np.asarray(net.forward(s1.net, x2, p.dcs).act, np.float64)
    v2 = a2 @ np.asarray(s1.net.outputs["value"], np.float64)
    delta = r + 0.8 * v2 - v1
    assert float(i2.td_error) == pytest.approx(delta, rel=1e-5)
    u = np.asarray(u1, np.float64)
    z = u - mu1
    want_mu = out0["mu"] + 0.05 * delta * (z / sig1**2)[None] * a1[:, None]
    want_sig = out0["sigma"] + 0.02 * delta * ((z**2 - sig1**2) / sig1**3)[None] * a1[:, None]
    want_v = out0["value"] + 0.3 * delta * a1  # trace e(t−1) = a(t−1) after one step
    got = {k: np.asarray(v, np.float64) for k, v in s2.net.outputs.items()}
    k = 3  # active units; free slots stay untouched
    got, want_mu, want_sig, want_v = (
        {n: v[:k] for n, v in got.items()},
        want_mu[:k],
        want_sig[:k],
        want_v[:k],
    )
    np.testing.assert_allclose(got["mu"], want_mu, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(got["sigma"], np.maximum(want_sig, 0.01), rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(got["value"], want_v, rtol=1e-4, atol=1e-6)
    # Resource: δ² at the unit that was bmu at s_{t−1}, after decay.
    b1 = int(np.argmax(a1))
    res = np.asarray(s2.net.resource)
    assert res[b1] == pytest.approx(0.999 * float(s1.net.resource[b1]) + delta**2, rel=1e-5)


def test_terminal_and_trial_boundaries():
    ctl, s0 = _agent()
    p = ReinforceParams.create(gamma=0.9, dcs=net.DCSParams.create(d=0.8, **FROZEN_DCS))
    key = jax.random.PRNGKey(1)
    x = jnp.array([0.5, 0.5])
    s1, _, _ = ctl.step(key, s0, x, 0.0, False, False, p)
    v1 = float(s1.prev_value)
    s2, _, i2 = ctl.step(key, s1, x, -100.0, True, True, p)  # collision: V(s_t) = 0
    assert float(i2.td_error) == pytest.approx(-100.0 - v1, rel=1e-5)
    assert not bool(s2.prev_valid) and float(jnp.abs(s2.trace).sum()) == 0.0
    s3, _, i3 = ctl.step(key, s2, x, 55.0, False, False, p)  # new trial: nothing to judge
    assert float(i3.td_error) == 0.0
    # Time limit: not terminal, bootstraps on V(s_t).
    s4, _, i4 = ctl.step(key, s3, x, 1.0, True, False, p)
    v3 = float(s3.prev_value)
    assert float(i4.td_error) == pytest.approx(1.0 + 0.9 * float(i4.value) - v3, rel=1e-5)


def _chain_run(lam, gamma=0.7, episodes=400):
    """Fixed policy on a 5-state chain, reward 1 per transition, s4 terminal."""
    ctl = ReinforceDCS(n_max=5, obs_dim=1, action_dim=2)
    st = net.from_prototypes(
        ctl.config,
        np.arange(5.0)[:, None],
        {"mu": np.zeros((5, 2)), "sigma": np.full((5, 2), 0.1), "value": np.zeros(5)},
    )
    p = ReinforceParams.create(
        beta=0.1,
        beta_mu=0.0,
        beta_sigma=0.0,
        gamma=gamma,
        lambda_=lam,
        dcs=net.DCSParams.create(d=0.05, **FROZEN_DCS),
    )
    obs = jnp.tile(jnp.arange(5.0), episodes)[:, None]
    last = jnp.tile(jnp.arange(5) == 4, episodes)

    def body(s, xs):
        o, end = xs
        s, _, _ = ctl.step(jax.random.PRNGKey(0), s, o, 1.0, end, end, p)
        return s, None

    s, _ = jax.lax.scan(body, ctl.init(state=st), (obs, last))
    return np.asarray(s.net.outputs["value"])


@pytest.mark.parametrize("lam", [0.0, 0.5, 1.0])
def test_critic_converges_to_true_values(lam):
    g = 0.7
    want = [1 + g + g**2 + g**3, 1 + g + g**2, 1 + g, 1.0]
    got = _chain_run(lam, g)
    np.testing.assert_allclose(got[:4], want, rtol=2e-3)


def test_actor_probe_finds_the_best_action():
    """Immediate reinforcement −|u − u*|² in one state: REINFORCE moves μ to u* and narrows σ."""
    ctl = ReinforceDCS(n_max=2, obs_dim=1, action_dim=2)
    st = ctl.init(rules=[prior_rule(1, 0.0, 0.0, 0.5, 0.5)])
    p = ReinforceParams.create(
        beta=0.05,
        beta_mu=0.02,
        beta_sigma=0.005,
        gamma=0.0,
        sigma_min=0.02,
        dcs=net.DCSParams.create(d=1.0, **FROZEN_DCS),
    )
    target = jnp.array([0.7, -0.3])
    x = jnp.zeros(1)

    def episode(s, key):
        s, u, _ = ctl.step(key, s, x, 0.0, False, False, p)
        r = -jnp.sum((u - target) ** 2)
        s, _, _ = ctl.step(key, s, x, r, True, True, p)
        return s, None

    s, _ = jax.lax.scan(episode, st, jax.random.split(jax.random.PRNGKey(3), 6000))
    mu = np.asarray(s.net.outputs["mu"][0])
    sigma = np.asarray(s.net.outputs["sigma"][0])
    np.testing.assert_allclose(mu, [0.7, -0.3], atol=0.05)
    assert np.all(sigma < 0.25), sigma


def test_prior_rule_eq16():
    ctl = ReinforceDCS(n_max=10, obs_dim=8)
    s = ctl.init(rules=[prior_rule(8, 2.0, 0.3, 0.05, 0.07)])
    p = ReinforceParams.create()
    mu, sigma, v, _ = ctl.policy(s, jnp.full(8, 2.0), p)
    np.testing.assert_allclose(np.asarray(mu), [0.3, 0.0], atol=1e-7)
    np.testing.assert_allclose(np.asarray(sigma), [0.05, 0.07], atol=1e-7)
    assert float(v) == 0.0 and int(s.net.n_units) == 1
    # the traced form (ReinforceDCS.prior, what the experiment uses) is the same rule
    t = ctl.prior(2.0, 0.3, 0.05, 0.07)
    for x in (jnp.full(8, 2.0), jnp.full(8, 1.2), jnp.linspace(0.2, 2.0, 8)):
        for a, b in zip(ctl.policy(s, x, p)[:3], ctl.policy(t, x, p)[:3]):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=1e-7)
    assert int(t.net.n_units) == 1
    np.testing.assert_array_equal(np.asarray(t.net.centers[0]), np.full(8, 2.0, np.float32))


def test_divergence_freezes_one_agent_and_spares_the_others():
    ctl, s0 = _agent(seed=2)
    p = ReinforceParams.create(dcs=net.DCSParams.create(d=0.8, act_threshold=0.3))
    rng = np.random.default_rng(0)
    T = 40
    obs = jnp.asarray(rng.random((T, 3, 2)), jnp.float32)
    rew = rng.normal(size=(T, 3)).astype(np.float32)
    bad = rew.copy()
    bad[17, 1] = np.nan  # agent 1 receives a NaN reinforcement at step 17
    keys = jax.random.split(jax.random.PRNGKey(0), T)

    def run(rewards):
        def body(s, xs):
            o, r, k = xs
            s, _, _ = jax.vmap(ctl.step, in_axes=(None, 0, 0, 0, None, None, None))(
                k, s, o, r, False, False, p
            )
            return s, None

        return jax.jit(lambda s: jax.lax.scan(body, s, (obs, rewards, keys))[0])(broadcast(s0, 3))

    good_run, bad_run = run(jnp.asarray(rew)), run(jnp.asarray(bad))
    assert np.asarray(bad_run.diverged).tolist() == [False, True, False]
    assert int(bad_run.diverged_at[1]) == 17
    for leaf in jax.tree.leaves(bad_run.net.outputs):
        assert np.all(np.isfinite(np.asarray(leaf)))
    for i in (0, 2):  # bit-identical for the healthy agents
        for a, b in zip(jax.tree.leaves(good_run.net), jax.tree.leaves(bad_run.net)):
            np.testing.assert_array_equal(np.asarray(a)[i], np.asarray(b)[i])


@pytest.mark.parametrize(
    "kw, pattern",
    [
        (dict(gamma=1.5), r"ReinforceParams\.gamma = 1\.5 is out of range"),
        (dict(lambda_=-0.1), r"ReinforceParams\.lambda_"),
        (dict(sigma_min=0.0), r"ReinforceParams\.sigma_min = 0\.0 is out of range: must be > 0"),
        (dict(beta_mu=-1e-3), r"ReinforceParams\.beta_mu"),
        (dict(sigma_min=1.0, sigma_max=0.5), r"sigma_max must be > sigma_min"),
        (dict(betta=0.1), r"did you mean 'beta'"),
    ],
)
def test_params_validation(kw, pattern):
    with pytest.raises(ConfigError, match=pattern):
        ReinforceParams.create(**kw)


def test_grow_where_equals_growing_every_agent():
    """The batched growth pass: step(grow=False) + grow is step(); grow_where computes grow
    only where it can change anything and gives the same states (bit-identical when its passes
    have the batch's size; within float32 rounding with smaller passes)."""
    n_agents, k_units = 12, 3
    ctl = ReinforceDCS(n_max=6, obs_dim=2, action_dim=2)
    rng = np.random.default_rng(5)
    agents = []
    for i in range(n_agents):
        _, a = _agent(n_max=6, seed=i, k=k_units if i % 4 else 6)  # every 4th one is full
        agents.append(a.replace(prev_valid=jnp.asarray(i % 3 != 0), step=jnp.asarray(i * 50)))
    agents = jax.tree.map(lambda *x: jnp.stack(x), *agents)
    # far stimuli for half of them (distance-driven), error insertion due every 100 steps
    obs = jnp.asarray(rng.random((n_agents, 2)) + 3.0 * (np.arange(n_agents) % 2)[:, None])
    p = ReinforceParams.create(
        dcs=net.DCSParams.create(d=0.8, act_threshold=0.05, err_threshold=1e-9),
        insert_interval=100.0,
    )
    keys = jax.random.split(jax.random.PRNGKey(0), n_agents)
    r = jnp.asarray(rng.normal(size=n_agents), jnp.float32)
    f = jnp.zeros(n_agents, bool)
    args = (keys, agents, obs, r, f, f)
    full, _, info = jax.vmap(ctl.step, in_axes=(0, 0, 0, 0, 0, 0, None))(*args, p)
    split = jax.vmap(lambda *a: ctl.step(*a, p, grow=False))(*args)
    part, req = split[0], split[3]
    mask = jax.vmap(ctl.may_grow, in_axes=(0, 0, None))(part, req, p)
    inserted = np.asarray(info.inserted)
    assert inserted.any() and not inserted.all()  # both kinds of agent are in the batch
    assert np.all(np.asarray(mask) >= inserted)  # may_grow covers every real insertion
    grown = jax.vmap(ctl.grow, in_axes=(0, 0, None))(part, req, p)[0]
    same = ctl.grow_where(part, req, p, pass_size=n_agents)
    small = ctl.grow_where(part, req, p, pass_size=2)
    for a, b, c, d in zip(*(jax.tree.leaves(t) for t in (full, grown, same, small))):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
        np.testing.assert_array_equal(np.asarray(b), np.asarray(c))
        np.testing.assert_allclose(np.asarray(b), np.asarray(d), rtol=1e-6, atol=1e-6)
    # where may_grow is false nothing changed
    for a, b in zip(jax.tree.leaves(part.net), jax.tree.leaves(same.net)):
        off = ~np.asarray(mask)
        np.testing.assert_array_equal(np.asarray(a)[off], np.asarray(b)[off])


def test_divergence_check_flags_exactly_the_non_finite_and_out_of_bound():
    """NaN or inf in any leaf (inactive slots included) flags divergence; huge finite values
    do not, unless they break the |V| or σ bounds on an active unit."""
    from dcsjax.reinforce import _diverged

    ctl = ReinforceDCS(n_max=6, obs_dim=3)
    p = ReinforceParams.create()
    base = ctl.init(rules=[prior_rule(3, 2.0, 0.3, 0.1, 0.1)]).net
    assert not bool(_diverged(base, p))
    big = base.outputs["mu"].at[0, 0].set(3e38)  # finite, mu has no bound
    assert not bool(_diverged(base.replace(outputs={**base.outputs, "mu": big}), p))
    for leaf, idx, v in [
        ("resource", (5,), np.nan),  # an inactive slot
        ("centers", (0, 1), np.inf),
        ("centers", (3, 2), -np.inf),
        ("sigma", (0, 1), np.nan),
    ]:
        if leaf in ("resource", "centers"):
            bad = base.replace(**{leaf: getattr(base, leaf).at[idx].set(v)})
        else:
            bad = base.replace(outputs={**base.outputs, leaf: base.outputs[leaf].at[idx].set(v)})
        assert bool(jax.jit(_diverged)(bad, p)), (leaf, idx, v)
    v = base.outputs["value"]
    assert bool(_diverged(base.replace(outputs={**base.outputs, "value": v.at[0].set(2e4)}), p))
    assert not bool(_diverged(base.replace(outputs={**base.outputs, "value": v.at[4].set(2e4)}), p))
