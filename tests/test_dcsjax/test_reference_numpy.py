"""The loop-based NumPy reference of one controller step against ReinforceDCS.step (JAX).

Random agents (several seeds; a few active units in non-contiguous slots, random lateral
weights, some of them weak enough to be deleted by the Hebbian decay) go through one JAX step
and one reference step with the same standard-normal action noise; every field of the new
state, the action and the step info must agree to ~1e-5 relative. One case per branch of the
step; each case also checks that its branch actually happened.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dcsjax import network as net
from dcsjax import reference_numpy as R
from dcsjax.reinforce import ReinforceDCS, ReinforceParams

N, D, A = 12, 8, 2
RTOL = 1e-5
SEEDS = [0, 1, 2]

CTL = {m: ReinforceDCS(n_max=N, obs_dim=D, action_dim=A, kohonen=m) for m in ("modulated", "plain")}
STEP = {m: jax.jit(c.step) for m, c in CTL.items()}


def make_params(**over):
    dcs = dict(
        d=1.0,
        alpha=0.9,
        theta=0.05,
        eps_b=0.1,
        eps_n=0.02,
        resource_decay=0.99,
        err_threshold=1e6,
        act_threshold=0.1,
    )
    rl = dict(
        beta=0.1,
        beta_mu=0.05,
        beta_sigma=0.005,
        gamma=0.9,
        lambda_=0.8,
        sigma_min=0.05,
        sigma_max=5.0,
        value_bound=1e4,
        insert_interval=7.0,
    )
    for k, v in over.items():
        (dcs if k in dcs else rl)[k] = v
    return ReinforceParams.create(dcs=net.DCSParams.create(**dcs), **rl)


def make_agent(
    seed, k_active=5, *, prev_valid=True, step=3, diverged=False, big_resource=False, garbage=False
):
    """A random agent with ``k_active`` units in random slots (all slots when ``k_active=N``)."""
    rng = np.random.default_rng(seed)
    slots = np.sort(rng.choice(N, size=k_active, replace=False))
    active = np.zeros(N, bool)
    active[slots] = True
    centers = np.zeros((N, D))
    mu, sigma, value = np.zeros((N, A)), np.zeros((N, A)), np.zeros(N)
    if garbage:  # finite junk in inactive slots: masking must ignore it
        centers[~active] = rng.normal(size=((~active).sum(), D))
        mu[~active] = rng.normal(size=((~active).sum(), A))
        sigma[~active] = rng.uniform(0.0, 0.01, ((~active).sum(), A))
        value[~active] = rng.normal(size=(~active).sum())
    centers[active] = rng.uniform(0.3, 2.0, (k_active, D))
    mu[active] = rng.normal(size=(k_active, A))
    sigma[active] = rng.uniform(0.1, 0.5, (k_active, A))
    value[active] = rng.normal(size=k_active)
    lateral = np.zeros((N, N))
    for i in slots:
        for j in slots:
            if i != j and rng.random() < 0.6:
                # strong links, or weak ones that fall below θ after one decay (0.9 × < 0.05)
                lateral[i, j] = (
                    rng.uniform(0.1, 1.0) if rng.random() < 0.8 else rng.uniform(0.02, 0.04)
                )
    resource = np.where(active, rng.uniform(0.0, 1.0, N), 0.0)
    if big_resource and k_active:
        resource[slots[0]] = 3.0
        j = slots[1]
        lateral[slots[0], j] = lateral[j, slots[0]] = 1.0  # guarantee a neighbour
    trace = np.where(active, rng.uniform(0.2, 1.5, N), 0.0)
    prev_act = np.zeros(N)
    if k_active:
        prev_act[slots] = rng.dirichlet(np.ones(k_active))
    state = net.init(CTL["modulated"].config).replace(
        centers=jnp.asarray(centers, jnp.float32),
        active=jnp.asarray(active),
        lateral=jnp.asarray(lateral, jnp.float32),
        resource=jnp.asarray(resource, jnp.float32),
        outputs={
            "mu": jnp.asarray(mu, jnp.float32),
            "sigma": jnp.asarray(sigma, jnp.float32),
            "value": jnp.asarray(value, jnp.float32),
        },
    )
    ag = CTL["modulated"].init(state=state)
    f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    prev_mu = rng.normal(size=A)
    prev_sigma = rng.uniform(0.3, 0.6, A)
    return ag.replace(
        trace=f32(trace),
        prev_act=f32(prev_act),
        prev_u=f32(prev_mu + prev_sigma * rng.normal(size=A)),  # u_{t-1} ~ N(μ, σ²), eq. 10
        prev_mu=f32(prev_mu),
        prev_sigma=f32(prev_sigma),
        prev_value=f32(rng.normal()),
        prev_bmu=jnp.asarray(slots[0] if k_active else 0, jnp.int32),
        prev_valid=jnp.asarray(prev_valid),
        step=jnp.asarray(step, jnp.int32),
        diverged=jnp.asarray(diverged),
        diverged_at=jnp.asarray(1 if diverged else -1, jnp.int32),
    ), slots


def obs_near(agent, slots, seed, far=False, off=None):
    """A stimulus 0.05-jittered around a random active unit's center, shifted by ``off`` per
    dimension (``far``: by 2, so rbf_bmu ≈ e^-32)."""
    rng = np.random.default_rng(100 + seed)
    if len(slots) == 0:
        return np.asarray(rng.uniform(0.3, 2.0, D), np.float32)
    c = np.asarray(agent.net.centers)[rng.choice(slots)]
    off = (2.0 if far else 0.0) if off is None else off
    return np.asarray(c + off + 0.05 * rng.normal(size=D), np.float32)


def run_both(
    agent, obs, reward, done, terminal, params, learn=True, mode="modulated", key=7, ref=None
):
    key = jax.random.PRNGKey(key)
    new, u, info = STEP[mode](
        key,
        agent,
        jnp.asarray(obs),
        jnp.float32(reward),
        jnp.asarray(done),
        jnp.asarray(terminal),
        params,
        jnp.asarray(learn),
    )
    noise = np.asarray(jax.random.normal(key, (A,)))  # what ReinforceDCS.step draws (eq. 10)
    ref_fn = ref or R.controller_step
    r_new, r_u, r_info = ref_fn(
        R.agent_to_numpy(agent),
        obs,
        float(np.float32(reward)),
        done,
        terminal,
        R.params_to_numpy(params),
        learn,
        noise,
        mode,
    )
    return (new, u, info), (r_new, r_u, r_info)


def mismatches(jax_out, ref_out, rtol=RTOL):
    """Names of the fields that disagree (empty: all agree)."""
    (new, u, info), (r_new, r_u, r_info) = jax_out, ref_out
    got = R.agent_to_numpy(new)
    bad = []
    assert jax.tree.leaves(new.opt_state) == []  # optax.sgd: empty state, nothing to compare
    pairs = [(k, got[k], r_new[k]) for k in r_new]
    pairs += [("u", np.asarray(u), r_u), ("n_units", int(new.net.n_units), r_new["active"].sum())]
    pairs += [(f"info.{k}", np.asarray(getattr(info, k)), r_info[k]) for k in r_info]
    for name, a, b in pairs:
        a = np.asarray(a, np.float64)
        b = np.asarray(b, np.float64)
        scale = 1.0 + np.nanmax(np.abs(b)) if b.size and np.isfinite(b).any() else 1.0
        if a.shape != b.shape or not np.allclose(
            a, b, rtol=rtol, atol=rtol * scale, equal_nan=True
        ):
            bad.append(name)
    return bad


def check(jax_out, ref_out):
    bad = mismatches(jax_out, ref_out)
    assert not bad, f"JAX and reference disagree on {bad}"


def changed(a, b, field):
    return not np.allclose(R.agent_to_numpy(a)[field], R.agent_to_numpy(b)[field])


# ---- the branches ----------------------------------------------------------------------------


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("mode", ["modulated", "plain"])
def test_learning_step_interior(seed, mode):
    """Learning, mid-trial, no insertion: δ ≠ 0, a nonzero trace and u_{t−1} ≠ μ_{t−1}, so the
    actor, critic, resource, Hebbian and Kohonen updates all move (and must agree)."""
    ag, slots = make_agent(seed, garbage=seed == 1)
    p = make_params()
    obs = obs_near(ag, slots, seed)
    j, r = run_both(ag, obs, 0.7, False, False, p, mode=mode)
    check(j, r)
    new, _, info = j
    assert abs(float(info.td_error)) > 0.05 and not bool(info.inserted | new.diverged)
    for f in ("mu", "sigma", "value", "resource", "centers", "lateral"):
        assert changed(new, ag, f), f


@pytest.mark.parametrize("seed", SEEDS)
def test_learning_off_changes_only_the_bookkeeping(seed):
    ag, slots = make_agent(seed)
    p = make_params(act_threshold=0.5)
    obs = obs_near(ag, slots, seed, far=True)  # would insert if learning
    j, r = run_both(ag, obs, 0.7, False, False, p, learn=False)
    check(j, r)
    new = j[0]
    for f in ("mu", "sigma", "value", "resource", "centers", "lateral", "active"):
        assert not changed(new, ag, f), f
    assert changed(new, ag, "trace") and int(new.step) == int(ag.step) + 1


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("terminal", [True, False], ids=["collision", "timeout"])
def test_trial_end(seed, terminal):
    """A collision (V(s_t) = 0) or a time-out (bootstraps on V(s_t)); then the next step
    starts a new trial (nothing to judge)."""
    ag, slots = make_agent(seed)
    p = make_params()
    obs = obs_near(ag, slots, seed)
    reward = -100.0 if terminal else 0.3
    j, r = run_both(ag, obs, reward, True, terminal, p)
    check(j, r)
    new, _, info = j
    v_t = 0.0 if terminal else float(info.value)
    want = np.float32(reward) + 0.9 * v_t - float(ag.prev_value)
    assert float(info.td_error) == pytest.approx(want, rel=1e-5)
    assert not bool(new.prev_valid) and float(jnp.abs(new.trace).sum()) == 0.0
    j2, r2 = run_both(new, obs_near(new, slots, seed + 1), 55.0, False, False, p)
    check(j2, r2)
    assert float(j2[2].td_error) == 0.0


@pytest.mark.parametrize("seed", SEEDS)
def test_first_step_of_a_trial_judges_nothing(seed):
    """No previous action (prev_valid false, e.g. a resumed or reset agent with a stale trace):
    δ = 0, no actor/critic change, and the trace restarts at a(t)."""
    ag, slots = make_agent(seed, prev_valid=False)
    p = make_params()
    j, r = run_both(ag, obs_near(ag, slots, seed), 55.0, False, False, p)
    check(j, r)
    new, _, info = j
    assert float(info.td_error) == 0.0
    np.testing.assert_allclose(np.asarray(new.trace), np.asarray(new.prev_act))
    for f in ("mu", "value"):
        assert not changed(new, ag, f), f


@pytest.mark.parametrize("seed", SEEDS)
def test_distance_driven_insertion(seed):
    ag, slots = make_agent(seed)
    p = make_params()
    obs = obs_near(ag, slots, seed, far=True)
    j, r = run_both(ag, obs, 0.4, False, False, p)
    check(j, r)
    new, _, info = j
    assert bool(info.inserted) and int(new.net.n_units) == len(slots) + 1
    assert not bool(new.diverged)


@pytest.mark.parametrize("seed", SEEDS)
def test_distance_driven_insertion_keeps_the_output_continuous(seed):
    """A stimulus at rbf_bmu ≈ e^-1 < act_threshold = 0.5: the new unit's outputs depend on
    h_b = rbf_bmu (footnote 2) of the network after this step's Kohonen move, so a reference
    that reused the step's forward pass there would disagree."""
    ag, slots = make_agent(seed)
    p = make_params(act_threshold=0.5)
    obs = obs_near(ag, slots, seed, off=1.0 / np.sqrt(D))
    j, r = run_both(ag, obs, 0.4, False, False, p)
    check(j, r)
    new, _, info = j
    assert bool(info.inserted) and not bool(new.diverged)
    assert 0.2 < float(net.forward(ag.net, obs, p.dcs).rbf_bmu) < 0.45


@pytest.mark.parametrize("seed", SEEDS)
def test_distance_driven_insertion_into_an_empty_network(seed):
    ag, slots = make_agent(seed, k_active=0, prev_valid=False)
    p = make_params()
    j, r = run_both(ag, obs_near(ag, slots, seed), 0.0, False, False, p)
    check(j, r)
    assert int(j[0].net.n_units) == 1


@pytest.mark.parametrize("seed", SEEDS)
def test_error_driven_insertion_fires_on_its_interval(seed):
    ag, slots = make_agent(seed, step=14, big_resource=True)  # 14 % insert_interval(7) == 0
    p = make_params(err_threshold=1.5)
    obs = obs_near(ag, slots, seed, far=True)  # distance-driven would fire too: it must not
    j, r = run_both(ag, obs, 0.4, False, False, p)
    check(j, r)
    new, _, info = j
    assert bool(info.inserted) and int(new.net.n_units) == len(slots) + 1
    # off the interval the same state inserts by distance instead (a unit at obs)
    j2, r2 = run_both(ag.replace(step=jnp.asarray(15, jnp.int32)), obs, 0.4, False, False, p)
    check(j2, r2)
    slot = int(np.argmax(np.asarray(j2[0].net.active) & ~np.asarray(ag.net.active)))
    np.testing.assert_allclose(np.asarray(j2[0].net.centers[slot]), obs)
    assert not np.allclose(np.asarray(new.net.centers[slot]), obs)


@pytest.mark.parametrize("seed", SEEDS)
def test_full_network_insertion_is_a_no_op(seed):
    ag, slots = make_agent(seed, k_active=N, step=14, big_resource=True)
    p = make_params(err_threshold=1.5)
    j, r = run_both(ag, obs_near(ag, slots, seed, far=True), 0.4, False, False, p)
    check(j, r)
    assert int(j[0].net.n_units) == N and not bool(j[2].inserted)


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("how", ["nan_reward", "value_bound", "sigma_max", "already"])
def test_divergence_freeze(seed, how):
    """A bad update is dropped whole and the agent frozen (with the step it happened); an
    agent already diverged makes no update at all."""
    ag, slots = make_agent(seed, diverged=how == "already")
    over = {"value_bound": {"value_bound": 0.05}, "sigma_max": {"sigma_max": 0.3}}.get(how, {})
    p = make_params(act_threshold=0.5, **over)  # far obs: would insert if not frozen
    reward = np.nan if how == "nan_reward" else 0.7
    j, r = run_both(ag, obs_near(ag, slots, seed, far=True), reward, False, False, p)
    check(j, r)
    new = j[0]
    assert bool(new.diverged)
    assert int(new.diverged_at) == (1 if how == "already" else int(ag.step))
    for f in ("mu", "value", "resource", "centers", "lateral", "active"):
        assert not changed(new, ag, f), f


def test_batched_under_vmap():
    """The program vmaps the step over seeds: each seed's result is the reference's."""
    agents, obs = [], []
    for s in range(4):
        ag, slots = make_agent(10 + s, k_active=3 + s)
        agents.append(ag)
        obs.append(obs_near(ag, slots, s, far=s % 2 == 1))
    batch = jax.tree.map(lambda *x: jnp.stack(x), *agents)
    p = make_params()
    keys = jax.random.split(jax.random.PRNGKey(3), 4)
    rewards = np.array([0.5, -1.0, 2.0, -100.0], np.float32)
    terms = np.array([False, False, False, True])
    step = jax.jit(jax.vmap(CTL["modulated"].step, in_axes=(0, 0, 0, 0, 0, 0, None, None)))
    new, u, info = step(
        keys,
        batch,
        jnp.asarray(np.stack(obs)),
        jnp.asarray(rewards),
        jnp.asarray(terms),
        jnp.asarray(terms),
        p,
        jnp.asarray(True),
    )
    for s in range(4):
        noise = np.asarray(jax.random.normal(keys[s], (A,)))
        ref = R.controller_step(
            R.agent_to_numpy(agents[s]),
            obs[s],
            float(rewards[s]),
            bool(terms[s]),
            bool(terms[s]),
            R.params_to_numpy(p),
            True,
            noise,
        )
        one = jax.tree.map(lambda x: x[s], (new, u, info))  # noqa: B023
        check(one, ref)


def test_a_sequence_of_steps_with_trial_ends():
    """Twenty consecutive steps (random stimuli, a collision and a time-out on the way,
    insertions by both rules), compared after every step."""
    ag, slots = make_agent(5, k_active=4, step=1, big_resource=True)
    p = make_params(err_threshold=1.5, insert_interval=5.0, act_threshold=0.2)
    rng = np.random.default_rng(5)
    inserted = 0
    for t in range(20):
        far = t in (2, 9, 13)
        obs = obs_near(ag, np.flatnonzero(np.asarray(ag.net.active)), 50 + t, far=far)
        done, terminal = t in (6, 15), t == 6
        reward = -100.0 if terminal else float(rng.normal())
        j, r = run_both(ag, obs, reward, done, terminal, p, key=t)
        check(j, r)
        inserted += int(bool(j[2].inserted))
        ag = j[0]
    assert inserted >= 3


# ---- the checks can fail: a wrong sign or a wrong time index in the reference is caught -------


def _wrong_time_index(st, now):
    """r(t) judging u_t (the action just drawn) instead of u_{t−1}."""
    return now["u"], now["mu"], now["sigma"], now["act"]


_ELIGIBILITIES = R._eligibilities


def _wrong_sign(u, mu, sigma, act):
    """Δμ with the sign of the characteristic eligibility flipped."""
    e_mu, e_sigma = _ELIGIBILITIES(u, mu, sigma, act)
    return [[-v for v in row] for row in e_mu], e_sigma


def _trace_of_now(st, now):
    """The critic with e(t) (the trace including a(t)) instead of e(t−1)."""
    g = 0.9 * 0.8
    return [g * st["trace"][j] + now["act"][j] for j in range(len(st["trace"]))]


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize(
    "patch, field",
    [("_judged", "mu"), ("_eligibilities", "mu"), ("_critic_trace", "value")],
    ids=["actor_judges_u_t", "actor_sign", "critic_trace_e_t"],
)
def test_a_wrong_reference_is_caught(monkeypatch, seed, patch, field):
    ag, slots = make_agent(seed)
    p = make_params()
    obs = obs_near(ag, slots, seed)
    good_j, good_r = run_both(ag, obs, 0.7, False, False, p)
    assert not mismatches(good_j, good_r)
    wrong = {
        "_judged": _wrong_time_index,
        "_eligibilities": _wrong_sign,
        "_critic_trace": _trace_of_now,
    }[patch]
    monkeypatch.setattr(R, patch, wrong)
    j, r = run_both(ag, obs, 0.7, False, False, p)
    assert field in mismatches(j, r)


def test_numpy_training_loop_runs_the_whole_step():
    from experiments.avoidance import resolve_config
    from experiments.avoidance.build import build_params
    from experiments.bench.reference import numpy_training_loop

    params = build_params(resolve_config())
    out = numpy_training_loop(450, seed=0, params=params)
    assert out["steps"] == 450 and out["seconds"] > 0
    assert out["steps_per_s"] == pytest.approx(450 / out["seconds"])
    assert out["trials"] >= 2  # trials last at most 200 steps
    assert out["units"] >= 1 and not out["diverged"]
    assert 0 < out["seconds_controller"] + out["seconds_sim"] <= out["seconds"]
