"""A deliberately plain, loop-based NumPy reference of one :class:`~dcsjax.reinforce.ReinforceDCS`
controller step, and of the whole training step of the avoidance experiment for one seed.

Written from the paper's equations and the docstrings of :mod:`dcsjax.reinforce` and
:mod:`dcsjax.network`, as Python loops over units and dimensions (no vectorized NumPy in the
controller), so that an error in the vectorized, masked JAX code does not have a twin here.
Used by ``tests/test_dcsjax/test_reference_numpy.py`` (the JAX step and this one must agree
on every field) and by ``experiments/bench/reference.py`` (``numpy_training_loop``, the
training benchmark's NumPy baseline).

**Precision [decision]: float64.** The JAX code runs in float32; the reference converts the
float32 inputs exactly to float64 and computes in float64, so it is the (nearly) exact value of
the same formulas on the same inputs and the tests can tell float32 rounding (~1e-7 relative per
operation) from a wrong formula. Branches on thresholds (insertion, deletion of weak
connections, divergence) are decided on float64 values; the tests keep their inputs away from
the thresholds.

State layout: a flat ``dict`` (see :func:`agent_to_numpy`), fields named as in
:class:`~dcsjax.reinforce.AgentState` and :class:`~dcsjax.network.DCSState`: ``centers [N, D]``,
``active [N]``, ``lateral [N, N]``, ``resource [N]``, ``mu [N, A]``, ``sigma [N, A]``,
``value [N]``, ``trace [N]``, ``prev_act [N]``, ``prev_u``, ``prev_mu``, ``prev_sigma [A]``,
``prev_value``, ``prev_bmu``, ``prev_valid``, ``step``, ``diverged``, ``diverged_at``.

The optimizer: only the default ``optax.sgd(1.0)`` of :class:`ReinforceDCS` (its state is
empty, so there is nothing to carry); the applied update of each leaf is then its ascent
direction times its rate (β, β_μ, β_σ).

The action noise: the JAX step draws ``u_t = μ + σ · jax.random.normal(key, (A,))`` (eq. 10);
the reference takes that standard-normal vector as the argument ``noise`` (the test computes it
with ``jax.random.normal`` from the same key).
"""

from __future__ import annotations

import math

import numpy as np

INF = math.inf

AGENT_FIELDS = (
    "trace",
    "prev_act",
    "prev_u",
    "prev_mu",
    "prev_sigma",
    "prev_value",
    "prev_bmu",
    "prev_valid",
    "step",
    "diverged",
    "diverged_at",
)
NET_FIELDS = ("centers", "active", "lateral", "resource")
OUTPUT_FIELDS = ("mu", "sigma", "value")
PARAM_FIELDS = (
    "beta",
    "beta_mu",
    "beta_sigma",
    "eq14_as_printed",
    "gamma",
    "lambda_",
    "sigma_min",
    "sigma_max",
    "value_bound",
    "insert_interval",
)
DCS_FIELDS = (
    "d",
    "alpha",
    "theta",
    "eps_b",
    "eps_n",
    "resource_decay",
    "err_threshold",
    "act_threshold",
)


# --------------------------------------------------------------------------------------------
# Conversion from the JAX pytrees (works on anything with the attributes; no jax import)
# --------------------------------------------------------------------------------------------


def _f64(x):
    return np.array(np.asarray(x), dtype=np.float64)


def agent_to_numpy(agent) -> dict:
    """A single agent's :class:`~dcsjax.reinforce.AgentState` as a flat dict of float64
    arrays (bool / int fields as Python ``bool`` / ``int``)."""
    n = agent.net
    st = {
        "centers": _f64(n.centers),
        "active": np.array(np.asarray(n.active), dtype=bool),
        "lateral": _f64(n.lateral),
        "resource": _f64(n.resource),
        "mu": _f64(n.outputs["mu"]),
        "sigma": _f64(n.outputs["sigma"]),
        "value": _f64(n.outputs["value"]),
        "trace": _f64(agent.trace),
        "prev_act": _f64(agent.prev_act),
        "prev_u": _f64(agent.prev_u),
        "prev_mu": _f64(agent.prev_mu),
        "prev_sigma": _f64(agent.prev_sigma),
        "prev_value": float(np.asarray(agent.prev_value)),
        "prev_bmu": int(np.asarray(agent.prev_bmu)),
        "prev_valid": bool(np.asarray(agent.prev_valid)),
        "step": int(np.asarray(agent.step)),
        "diverged": bool(np.asarray(agent.diverged)),
        "diverged_at": int(np.asarray(agent.diverged_at)),
    }
    return st


def params_to_numpy(params) -> dict:
    """:class:`~dcsjax.reinforce.ReinforceParams` (with its ``dcs``) as a flat dict of floats
    (the float32 values converted exactly)."""
    out = {k: float(np.asarray(getattr(params, k))) for k in PARAM_FIELDS}
    out.update({k: float(np.asarray(getattr(params.dcs, k))) for k in DCS_FIELDS})
    return out


def copy_state(st: dict) -> dict:
    return {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in st.items()}


# --------------------------------------------------------------------------------------------
# The network (paper §2): eqs. 2, 3, 8, 1/9
# --------------------------------------------------------------------------------------------


def forward(st: dict, x, p: dict) -> dict:
    """bmu, second, neighbourhood, activations of stimulus ``x`` (eqs. 2, 3, 8)."""
    c, active, lat = st["centers"], st["active"], st["lateral"]
    n, dim = c.shape
    sq = [0.0] * n
    for i in range(n):  # ||x - e_i||^2 for every slot
        s = 0.0
        for k in range(dim):
            diff = c[i, k] - x[k]
            s += diff * diff
        sq[i] = s
    # eq. 3: best matching unit and second-best unit among active units (first index on ties)
    if n == 1:  # as the JAX special case for a one-slot network
        bmu = second = 0
        any_active, has_second = bool(active[0]), False
    else:
        bmu, best = 0, INF
        for i in range(n):
            if active[i] and sq[i] < best:
                bmu, best = i, sq[i]
        any_active = best < INF
        second, best2 = 0, INF
        for i in range(n):
            if active[i] and i != bmu and sq[i] < best2:
                second, best2 = i, sq[i]
        has_second = best2 < INF
    # eq. 2: Nh(bmu) = {bmu} ∪ {i : C_bmu,i ≠ 0} over active units
    nh = [bool(active[i]) and (lat[bmu, i] > 0 or i == bmu) for i in range(n)]
    # eq. 8: normalized RBF activations over Nh(bmu), shifted by the bmu's distance
    d2 = p["d"] * p["d"]
    h = [math.exp(-(sq[i] - sq[bmu]) / d2) if nh[i] else 0.0 for i in range(n)]
    total = 0.0
    for v in h:
        total += v
    act = np.array([v / max(total, 1e-30) for v in h])
    rbf_bmu = math.exp(-sq[bmu] / d2) if any_active else 0.0
    return {
        "bmu": bmu,
        "second": second,
        "has_second": has_second,
        "any_active": any_active,
        "sq": sq,
        "nh": nh,
        "act": act,
        "rbf_bmu": rbf_bmu,
    }


def readout(st: dict, act) -> dict:
    """Eqs. 1 and 9: every output leaf ``Σ_j a_j θ_j``."""
    n, a_dim = st["mu"].shape
    out = {"mu": np.zeros(a_dim), "sigma": np.zeros(a_dim), "value": 0.0}
    for j in range(n):
        for i in range(a_dim):
            out["mu"][i] += act[j] * st["mu"][j, i]
            out["sigma"][i] += act[j] * st["sigma"][j, i]
        out["value"] += act[j] * st["value"][j]
    return out


def floor_sigma(st: dict, sigma_min: float) -> None:
    """σ_j ≥ σ_min on active units [decision], in place."""
    n, a_dim = st["sigma"].shape
    for j in range(n):
        if st["active"][j]:
            for i in range(a_dim):
                st["sigma"][j, i] = max(st["sigma"][j, i], sigma_min)


def hebbian(st: dict, fwd: dict, p: dict) -> None:
    """Eq. 4 with the forgetting of §2.2 (non-symmetric; only the bmu's row decays), in place."""
    if not fwd["has_second"]:
        return
    b, s = fwd["bmu"], fwd["second"]
    lat = st["lateral"]
    n = lat.shape[0]
    row = [0.0] * n
    for i in range(n):
        r = lat[b, i] * p["alpha"]
        row[i] = 0.0 if r < p["theta"] else r  # deletion below θ
    row[s] = 1.0
    row[b] = 0.0
    for i in range(n):
        lat[b, i] = row[i]
    lat[s, b] = 1.0


def modulation(st: dict, fwd: dict) -> float:
    """The error modulation m of eq. 15 [decision]: 1 − min(τ_b, τ̄)/max(τ_b, τ̄)."""
    n = len(fwd["nh"])
    b = fwd["bmu"]
    k, tot = 0, 0.0
    for i in range(n):
        if fwd["nh"][i] and i != b:
            k += 1
            tot += st["resource"][i]
    if k == 0:
        return 1.0
    tau_bar = tot / k
    tau_b = st["resource"][b]
    hi = max(tau_b, tau_bar)
    if hi <= 0:
        return 0.0
    return 1.0 - min(tau_b, tau_bar) / hi


def kohonen(st: dict, x, fwd: dict, p: dict, mode: str) -> None:
    """Eq. 15: Δe_bmu = ε_b·m·(x − e_bmu), Δe_i = ε_n·m·(x − e_i) on Nh(bmu), in place."""
    if not fwd["any_active"]:
        return
    m = modulation(st, fwd) if mode == "modulated" else 1.0
    c = st["centers"]
    n, dim = c.shape
    for i in range(n):
        if i == fwd["bmu"]:
            rate = p["eps_b"] * m
        elif fwd["nh"][i]:
            rate = p["eps_n"] * m
        else:
            continue
        for k in range(dim):
            c[i, k] = c[i, k] + rate * (x[k] - c[i, k])


def insert_unit(st: dict, center, outs: dict, links, resource: float) -> tuple[bool, int]:
    """Write a unit into the first free slot (no-op when full), linked both ways to ``links``."""
    n = len(st["active"])
    slot = -1
    for i in range(n):
        if not st["active"][i]:
            slot = i
            break
    if slot < 0:
        return False, 0
    lat = st["lateral"]
    for i in range(n):
        w = 1.0 if (links[i] and st["active"][i] and i != slot) else 0.0
        lat[slot, i] = w
        lat[i, slot] = w
    for k in range(len(center)):
        st["centers"][slot, k] = center[k]
    st["active"][slot] = True
    st["resource"][slot] = resource
    for i in range(st["mu"].shape[1]):
        st["mu"][slot, i] = outs["mu"][i]
        st["sigma"][slot, i] = outs["sigma"][i]
    st["value"][slot] = outs["value"]
    return True, slot


def insert_error_driven(st: dict, p: dict) -> bool:
    """§2.1: a unit between the unit of largest resource ``l`` and its neighbour of largest
    resource ``n`` when τ_l > err_threshold (neighbours in either direction of C), in place."""
    active, tau, lat = st["active"], st["resource"], st["lateral"]
    n_slots = len(active)
    l_, best = -1, -INF
    for i in range(n_slots):
        if active[i] and tau[i] > best:
            l_, best = i, tau[i]
    if l_ < 0:
        return False
    n_, best_n = -1, -INF
    for i in range(n_slots):
        if active[i] and i != l_ and (lat[l_, i] > 0 or lat[i, l_] > 0) and tau[i] > best_n:
            n_, best_n = i, tau[i]
    if n_ < 0 or not tau[l_] > p["err_threshold"]:
        return False
    tl, tn = tau[l_], tau[n_]
    g = tn / max(tl + tn, 1e-30)
    center = [
        st["centers"][l_, k] + g * (st["centers"][n_, k] - st["centers"][l_, k])
        for k in range(st["centers"].shape[1])
    ]
    outs = {
        "mu": [
            st["mu"][l_, i] + g * (st["mu"][n_, i] - st["mu"][l_, i])
            for i in range(st["mu"].shape[1])
        ],
        "sigma": [
            st["sigma"][l_, i] + g * (st["sigma"][n_, i] - st["sigma"][l_, i])
            for i in range(st["sigma"].shape[1])
        ],
        "value": st["value"][l_] + g * (st["value"][n_] - st["value"][l_]),
    }
    d_l, d_n = 0.5 * (1.0 - g) * tl, 0.5 * g * tn
    links = [i in (l_, n_) for i in range(n_slots)]
    ok, _ = insert_unit(st, center, outs, links, d_l + d_n)
    if ok:
        lat[l_, n_] = 0.0
        lat[n_, l_] = 0.0
        tau[l_] -= d_l
        tau[n_] -= d_n
    return ok


def insert_distance_driven(st: dict, x, fwd: dict, p: dict) -> bool:
    """§2.2: when rbf_bmu(x) < act_threshold (or the network is empty) a unit at ``x`` whose
    outputs keep the network's output at ``x`` (footnote 2 solved for θ_r), in place.
    ``fwd`` is the forward pass of the step (before this step's updates) **as in the JAX
    code**: it decides the condition and weighs the target ``y``; the bmu and its rbf that
    make the output continuous are those of the network as it is now."""
    if not (fwd["rbf_bmu"] < p["act_threshold"] or not fwd["any_active"]):
        return False
    y = readout(st, fwd["act"])
    now = forward(st, x, p)
    h_b, b = now["rbf_bmu"], now["bmu"]
    theta = {
        "mu": [(1.0 + h_b) * y["mu"][i] - h_b * st["mu"][b, i] for i in range(len(y["mu"]))],
        "sigma": [
            (1.0 + h_b) * y["sigma"][i] - h_b * st["sigma"][b, i] for i in range(len(y["sigma"]))
        ],
        "value": (1.0 + h_b) * y["value"] - h_b * st["value"][b],
    }
    links = [i == b and now["any_active"] for i in range(len(st["active"]))]
    ok, _ = insert_unit(st, list(x), theta, links, 0.0)
    return ok


def diverged(st: dict, p: dict) -> bool:
    """Non-finite centers / resources / outputs (any slot), |V_j| > value_bound or
    σ_j > sigma_max on an active unit."""
    for name in ("centers", "resource", "mu", "sigma", "value"):
        for v in np.asarray(st[name]).ravel():
            if not math.isfinite(v):
                return True
    n, a_dim = st["sigma"].shape
    for j in range(n):
        if not st["active"][j]:
            continue
        if abs(st["value"][j]) > p["value_bound"]:
            return True
        for i in range(a_dim):
            if st["sigma"][j, i] > p["sigma_max"]:
                return True
    return False


# --------------------------------------------------------------------------------------------
# The controller step (paper §3): eqs. 8-16
# --------------------------------------------------------------------------------------------


def _judged(st: dict, now: dict):
    """``(u, μ, σ, a)`` of the step whose action ``r(t)`` judges: step t−1 (the ``prev_*``
    fields). ``now`` holds those of step t (unused; a seam the tests use to inject a wrong
    time index)."""
    return st["prev_u"], st["prev_mu"], st["prev_sigma"], st["prev_act"]


def _critic_trace(st: dict, now: dict):
    """The eligibility trace ``e(t−1)`` the critic update of eq. 11 uses (``now`` as above)."""
    return st["trace"]


def _eligibilities(u, mu, sigma, act):
    """Eq. 13: ``e_μ[j][i] = (u_i − μ_i)/σ_i² · a_j``, ``e_σ[j][i] = ((u_i − μ_i)² − σ_i²)/σ_i³
    · a_j`` (∂ ln g / ∂μ_ij and ∂ ln g / ∂σ_ij of the Gaussian g of eq. 10)."""
    n, a_dim = len(act), len(u)
    e_mu = [[0.0] * a_dim for _ in range(n)]
    e_sigma = [[0.0] * a_dim for _ in range(n)]
    for j in range(n):
        for i in range(a_dim):
            z = u[i] - mu[i]
            e_mu[j][i] = z / sigma[i] ** 2 * act[j]
            e_sigma[j][i] = (z * z - sigma[i] ** 2) / sigma[i] ** 3 * act[j]
    return e_mu, e_sigma


def controller_step(
    state: dict,
    obs,
    reward: float,
    done: bool,
    terminal: bool,
    params: dict,
    learn: bool,
    noise,
    kohonen_mode: str = "modulated",
) -> tuple[dict, np.ndarray, dict]:
    """One :meth:`ReinforceDCS.step <dcsjax.reinforce.ReinforceDCS.step>` for one agent.

    Args: ``state`` (:func:`agent_to_numpy` layout; not modified), ``obs`` = s_t, ``reward`` =
    r(t) (judges u_{t−1}), ``done`` (s_t ends the trial), ``terminal`` (s_t is a collision:
    V(s_t) = 0), ``params`` (:func:`params_to_numpy`), ``learn``, ``noise`` (standard normal,
    shape [A]), ``kohonen_mode`` ("modulated" or "plain").

    Returns ``(new_state, u_t, info)`` with ``info = {td_error, value, mu, sigma, inserted,
    units}`` as :class:`~dcsjax.reinforce.StepInfo`.
    """
    p = params
    old = state
    st = copy_state(state)
    x = [float(v) for v in np.asarray(obs, np.float64)]
    n, a_dim = st["mu"].shape

    # ---- eqs. 8, 9 at s_t on the network as it was; σ floored at σ_min [decision] ----
    fwd = forward(st, x, p)
    out = readout(st, fwd["act"])
    mu, value = out["mu"], out["value"]
    sigma = np.array([max(s, p["sigma_min"]) for s in out["sigma"]])
    # ---- eq. 10: u_t ~ N(μ, diag σ²), from the given standard-normal noise ----
    u = np.array([mu[i] + sigma[i] * float(noise[i]) for i in range(a_dim)])
    now = {"u": u, "mu": mu, "sigma": sigma, "act": fwd["act"], "value": value}

    ok = bool(learn) and not st["diverged"]
    has_prev = st["prev_valid"]

    # ---- TD error δ(t) = r(t) − b(t), b(t) = V(s_{t−1}) − γ V(s_t); V(s_t) = 0 when s_t is
    # terminal (a collision); a time-out bootstraps on V(s_t) (§3, eq. 11) ----
    v_next = 0.0 if terminal else value
    delta = float(reward) + p["gamma"] * v_next - st["prev_value"] if has_prev else 0.0

    # ---- actor, REINFORCE (eqs. 12-14) with u, μ, σ, a of step t−1 ----
    ju, jmu, jsig, jact = _judged(st, now)
    e_mu, e_sigma = _eligibilities(ju, jmu, jsig, jact)
    trace_prev = _critic_trace(st, now)
    # eq. 14 as printed uses beta_mu for sigma as well (the variant eq14_as_printed = 1)
    tie = p["eq14_as_printed"]
    beta_sigma = (1.0 - tie) * p["beta_sigma"] + tie * p["beta_mu"]
    for j in range(n):
        if not st["active"][j]:
            continue
        for i in range(a_dim):
            st["mu"][j, i] += p["beta_mu"] * delta * e_mu[j][i]  # eq. 14, Δμ_ij
            st["sigma"][j, i] += beta_sigma * delta * e_sigma[j][i]  # eq. 14, Δσ_ij
        # ---- critic, TD(λ) (eq. 11): ΔV_j = β·δ(t)·e_j(t−1) ----
        st["value"][j] += p["beta"] * delta * trace_prev[j]
    floor_sigma(st, p["sigma_min"])
    # ---- resource of the unit that was bmu at s_{t−1} += δ² (§3.2) [decision: decay first] --
    for j in range(n):
        tau = st["resource"][j] * p["resource_decay"]
        if j == st["prev_bmu"]:
            tau += delta * delta if has_prev else 0.0
        st["resource"][j] = tau if st["active"][j] else 0.0

    # ---- divergence: a bad update is dropped whole and the agent frozen from here on ----
    bad = diverged(st, p)
    newly = ok and bad
    accept = ok and not bad
    if not accept:
        for k in ("resource", "mu", "sigma", "value"):
            st[k] = old[k].copy()

    if accept:
        # ---- eq. 4 (Hebbian, with forgetting) and eq. 15 (Kohonen) at s_t ----
        hebbian(st, fwd, p)
        kohonen(st, x, fwd, p, kohonen_mode)
        # ---- growth: error-driven every insert_interval steps, else distance-driven ----
        interval = int(max(p["insert_interval"], 1.0))
        ins_e = insert_error_driven(st, p) if old["step"] % interval == 0 else False
        ins_d = False if ins_e else insert_distance_driven(st, x, fwd, p)
    else:
        ins_e = ins_d = False
    floor_sigma(st, p["sigma_min"])

    # ---- e(t) = γλ e(t−1) + a(t) (eq. 11's trace), cleared at the end of a trial ----
    gl = p["gamma"] * p["lambda_"]
    for j in range(n):
        e = (gl * old["trace"][j] if has_prev else 0.0) + fwd["act"][j]
        st["trace"][j] = 0.0 if done else e
    st["prev_act"] = fwd["act"].copy()
    st["prev_u"] = u.copy()
    st["prev_mu"] = mu.copy()
    st["prev_sigma"] = sigma.copy()
    st["prev_value"] = value
    st["prev_bmu"] = fwd["bmu"]
    st["prev_valid"] = not done
    st["step"] = old["step"] + 1
    st["diverged"] = old["diverged"] or newly
    st["diverged_at"] = old["step"] if newly else old["diverged_at"]
    units = 0
    for a in st["active"]:
        units += int(a)
    info = {
        "td_error": delta,
        "value": value,
        "mu": mu,
        "sigma": sigma,
        "inserted": bool(ins_e or ins_d),
        "units": units,
    }
    return st, u, info
