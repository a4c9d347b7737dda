"""Neighbour lists (``DCSConfig(lateral="lists")``, :mod:`dcsjax.neighbours`) against the dense
lateral matrix and against a plain-Python model of the overflow rule.

Without an overflow the two forms must agree bit for bit (floats compared with ``==``, no
tolerance): the lists path computes the same float32 expressions on the same ``[N]`` arrays.
With one, the lists follow the documented rule: the weakest connection of the full row goes
(ties: the lowest unit index), and ``overflows`` counts it.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dcsjax import batching
from dcsjax import neighbours as nb
from dcsjax import network as net
from dcsjax.reinforce import ReinforceDCS, ReinforceParams
from dcsjax.supervised import Supervised, SupervisedParams
from dcsjax.validation import ConfigError

N, D, K = 16, 3, 5
OUT = {"y": 2, "v": ()}
DENSE = net.DCSConfig(n_max=N, dim=D, outputs=OUT)
LISTS = net.DCSConfig(n_max=N, dim=D, outputs=OUT, lateral="lists", max_degree=K)
P = net.DCSParams.create(d=0.4, alpha=0.8, theta=0.3, eps_b=0.2, eps_n=0.05, act_threshold=0.3)


def sparse_symmetric(rng, k: int, max_deg: int, one_way: float = 0.0) -> np.ndarray:
    """A random symmetric pattern of connections among ``k`` units, every degree <=
    ``max_deg``, with random (non-symmetric) strengths in (0, 1]; with ``one_way`` > 0 that
    fraction of the pairs keeps only one direction (as the decay of eq. 4 leaves them)."""
    lat = np.zeros((k, k), np.float32)
    for a, b in rng.permutation([(i, j) for i in range(k) for j in range(i + 1, k)]):
        if rng.random() < 0.5 and (lat[a] > 0).sum() < max_deg and (lat[b] > 0).sum() < max_deg:
            lat[a, b], lat[b, a] = rng.uniform(0.05, 1.0, 2)
            if rng.random() < one_way:
                lat[(a, b) if rng.random() < 0.5 else (b, a)] = 0.0
    return lat


def pair(seed: int, k: int = 11, max_deg: int = K - 1, one_way: float = 0.0):
    """The same random network in both forms (``k`` active units of ``N``)."""
    rng = np.random.default_rng(seed)
    args = (
        rng.random((k, D)),
        {"y": rng.normal(size=(k, 2)), "v": rng.normal(size=(k,))},
        sparse_symmetric(rng, k, max_deg, one_way),
        rng.uniform(0.0, 2.0, k),
    )
    return net.from_prototypes(DENSE, *args), net.from_prototypes(LISTS, *args), rng


def leaves(tree) -> list[np.ndarray]:
    """Every array of a pytree, neighbour lists as their dense matrix (overflows dropped)."""

    def conv(x):
        return np.asarray(x) if isinstance(x, nb.NeighbourLists) else x

    tree = jax.tree.map(conv, tree, is_leaf=lambda x: isinstance(x, nb.NeighbourLists))
    return [np.asarray(x) for x in jax.tree.leaves(tree)]


def assert_same(a, b):
    la, lb = leaves(a), leaves(b)
    assert len(la) == len(lb)
    for x, y in zip(la, lb):
        assert x.shape == y.shape and x.dtype == y.dtype
        assert np.array_equal(x, y), np.argwhere(x != y)[:5]


def overflows(state) -> int:
    return int(np.sum(np.asarray(state.lateral.overflows)))


# --------------------------------------------------------------------------------------------
# Converters and configuration
# --------------------------------------------------------------------------------------------


def test_converters_round_trip_and_keep_the_strongest():
    rng = np.random.default_rng(0)
    lat = sparse_symmetric(rng, N, K)
    lists, dropped = nb.from_dense_numpy(lat, K)
    assert dropped.sum() == 0 and int(lists.overflows) == 0
    assert np.array_equal(nb.to_dense_numpy(lists), lat)
    assert np.array_equal(np.asarray(jax.jit(nb.to_dense)(lists)), lat)
    assert np.array_equal(np.asarray(lists, np.float64), lat)  # __array__ for host code
    state = net.from_prototypes(LISTS, np.zeros((N, D)), {"y": np.zeros((N, 2)), "v": np.zeros(N)})
    state = state.replace(lateral=lists)
    assert np.array_equal(np.asarray(jax.jit(net.lateral_matrix)(state)), lat)
    # a row of 7 connections into 3 slots: the 3 strongest stay; equal strengths -> lower index
    row = np.zeros((8, 8), np.float32)
    row[0, 1:] = [0.5, 0.9, 0.5, 0.2, 0.9, 0.5, 0.1]
    lists, dropped = nb.from_dense_numpy(row, 3)
    want = np.zeros_like(row)
    want[0, [2, 5, 1]] = [0.9, 0.9, 0.5]
    assert np.array_equal(nb.to_dense_numpy(lists), want)
    assert dropped.tolist() == [4, 0, 0, 0, 0, 0, 0, 0] and int(lists.overflows) == 4
    # self-connections, and with `active` connections of inactive units, are left out
    m = np.ones((4, 4), np.float32)
    lists, _ = nb.from_dense_numpy(m, 3, active=[True, True, False, True])
    assert np.array_equal(
        nb.to_dense_numpy(lists), [[0, 1, 0, 1], [1, 0, 0, 1], [0] * 4, [1, 1, 0, 0]]
    )


def test_config_and_state_size():
    with pytest.raises(ConfigError, match="DCSConfig.lateral"):
        net.DCSConfig(n_max=4, dim=1, lateral="sparse")
    with pytest.raises(ConfigError, match="DCSConfig.max_degree"):
        net.DCSConfig(n_max=4, dim=1, lateral="lists", max_degree=1)
    with pytest.raises(ConfigError, match="ReinforceDCS.lateral"):
        ReinforceDCS(lateral="csr")
    s = net.init(net.DCSConfig(n_max=100, dim=8, lateral="lists", max_degree=16))
    assert s.lateral.index.dtype == jnp.int16 and s.lateral.strength.dtype == jnp.float32
    # 100 x 16 x (2 + 4) bytes + the counter, against 100 x 100 x 4 for the dense matrix
    assert sum(x.nbytes for x in jax.tree.leaves(s.lateral)) == 9_604
    assert net.init(net.DCSConfig(n_max=100, dim=8)).lateral.nbytes == 40_000


def test_experiment_config_selects_the_lists():
    from experiments.avoidance import resolve_config
    from experiments.avoidance.config import static_of
    from experiments.avoidance.program import get_program

    st = static_of(resolve_config(None, ["controller.lateral=lists", "controller.max_degree=9"]))
    assert (st.lateral, st.max_degree) == ("lists", 9)
    cfg = get_program(st).ctl.config
    assert (cfg.lateral, cfg.max_degree) == ("lists", 9)
    assert static_of(resolve_config(None, [])).lateral == "dense"
    with pytest.raises(ConfigError, match="controller.lateral"):
        resolve_config(None, ["controller.lateral=csr"])


# --------------------------------------------------------------------------------------------
# Each operation on random networks: lists == dense, bit for bit
# --------------------------------------------------------------------------------------------


@jax.jit
@jax.vmap
def every_op(state, x):
    """Each operation of :mod:`dcsjax.network` on one network and stimulus."""
    fwd = net.forward(state, x, P)
    y = net.readout(state, fwd.act)
    heb = net.hebbian(state, fwd, P)
    koh = [net.kohonen(state, x, fwd, P, mode) for mode in net.KOHONEN_MODES]
    proto = net.insert_prototype(state, x, {"y": jnp.ones(2), "v": 1.0}, P)
    dist = net.insert_distance_driven(state, x, fwd, P)
    err = net.insert_error_driven(state, P.replace(err_threshold=jnp.float32(0.5)))
    return fwd._replace(nbrs=None), y, heb, koh, proto, dist, err, fwd.nbrs


def test_every_operation_equals_the_dense_matrix():
    """forward, readout, hebbian, kohonen (both modes) and the three insertions on 12 random
    networks x 4 stimuli, batched as in the experiment (vmap); half of the networks have
    one-way connections."""
    pairs = [pair(s, one_way=0.5 * (s % 2)) for s in range(12)]
    rng = np.random.default_rng(99)
    deleted = 0
    for x in rng.uniform(-0.2, 1.2, (4, 12, D)):
        dense = every_op(batching.stack([p[0] for p in pairs]), x)
        lists = every_op(batching.stack([p[1] for p in pairs]), x)
        assert_same(dense[:-1], lists[:-1])
        # the lists' neighbours of the bmu are its row of the dense matrix
        for i, (d, _, _) in enumerate(pairs):
            row = np.asarray(d.lateral)[int(dense[0].bmu[i])]
            got = sorted(u for u in np.asarray(lists[-1][i]).tolist() if u >= 0)
            assert got == np.flatnonzero(row).tolist()
        for state in (lists[2], lists[4][0], lists[5][0], lists[6][0]):
            assert overflows(state) == 0
        # not vacuous: eq. 4 deleted connections, every insertion rule inserted units
        before = np.stack([np.asarray(p[0].lateral) for p in pairs])
        deleted += int(((before > 0) & (np.asarray(lists[2].lateral) == 0)).sum())
        assert bool(np.all(lists[4][1].inserted))
        assert bool(np.any(lists[5][1].inserted)) and bool(np.any(lists[6][1].inserted))
    assert deleted > 0


def test_error_driven_insertion_finds_a_neighbour_by_its_connection_back():
    """Neighbours count in either direction of C: unit 0 (the largest resource) has no
    connection of its own, unit 3 has one to it; r goes between 0 and 3 and 3 -> 0 is cut."""
    lat = np.zeros((5, 5), np.float32)
    lat[3, 0], lat[1, 2], lat[2, 1] = 0.7, 1.0, 1.0
    rng = np.random.default_rng(5)
    args = (rng.random((5, D)), {"y": np.zeros((5, 2)), "v": np.zeros(5)}, lat)
    res = np.array([2.0, 0.1, 1.5, 0.3, 0.2])
    p = P.replace(err_threshold=jnp.float32(1.0))
    ins = jax.jit(net.insert_error_driven)
    (sd, i_d), (sl, i_l) = (
        ins(net.from_prototypes(c, *args, resource=res), p) for c in (DENSE, LISTS)
    )
    assert_same((sd, i_d), (sl, i_l))
    want = np.zeros((N, N), np.float32)
    want[1, 2] = want[2, 1] = 1.0
    want[5, [0, 3]] = want[[0, 3], 5] = 1.0
    assert int(i_l.slot) == 5 and np.array_equal(np.asarray(sl.lateral), want)


def test_insert_unit_with_more_links_than_slots_keeps_the_lowest_indexed():
    dense, lists, _ = pair(3, k=9, max_deg=0)  # no connections
    links = jnp.zeros(N, bool).at[jnp.arange(1, 9)].set(True)  # 8 links, K = 5 slots
    s, ins = jax.jit(net.insert_unit)(lists, jnp.zeros(D), {"y": jnp.zeros(2), "v": 0.0}, links)
    lat = np.asarray(s.lateral)
    slot = int(ins.slot)
    assert slot == 9 and np.flatnonzero(lat[slot]).tolist() == [1, 2, 3, 4, 5]
    assert np.flatnonzero(lat[:, slot]).tolist() == [1, 2, 3, 4, 5]


# --------------------------------------------------------------------------------------------
# The overflow rule, against a plain-Python model
# --------------------------------------------------------------------------------------------


class RefLists:
    """Rows as ``{unit: strength}`` dicts; the module docstring's rules, written out."""

    def __init__(self, lat: np.ndarray, k: int):
        self.k, self.overflows = k, 0
        self.rows = [
            {int(j): np.float32(lat[i, j]) for j in np.flatnonzero(lat[i])}
            for i in range(lat.shape[0])
        ]

    def add(self, i, j):
        row = self.rows[i]
        if j not in row and len(row) == self.k:
            del row[min(row, key=lambda u: (row[u], u))]  # weakest, then lowest index
            self.overflows += 1
        row[j] = np.float32(1.0)

    def hebbian(self, bmu, sec, alpha, theta):
        row = {}
        for j, w in self.rows[bmu].items():
            w = np.float32(w * alpha)
            if j != sec and not w < theta and w > 0:
                row[j] = w
        self.rows[bmu] = row
        self.add(bmu, sec)
        self.add(sec, bmu)

    def insert(self, r, links):
        self.rows[r] = {}
        for u in links:
            self.rows[r][u] = np.float32(1.0)
            self.add(u, r)

    def neighbours(self, u):
        return set(self.rows[u]) | {i for i, row in enumerate(self.rows) if u in row}

    def dense(self) -> np.ndarray:
        out = np.zeros((len(self.rows),) * 2, np.float32)
        for i, row in enumerate(self.rows):
            for j, w in row.items():
                out[i, j] = w
        return out


def test_hebbian_on_a_full_row_drops_the_weakest_connection():
    lat = np.zeros((6, 6), np.float32)
    lat[0, 1:5] = [0.6, 0.4, 0.4, 0.9]  # unit 0: a full row of K = 4
    cfg = net.DCSConfig(n_max=6, dim=1, outputs={}, lateral="lists", max_degree=4)
    state = net.from_prototypes(cfg, np.arange(6.0)[:, None], {}, lateral=lat)
    fwd = jax.jit(net.forward)(state, np.array([-0.2]), P)  # bmu 0, second 1
    fwd = fwd._replace(second=jnp.int32(5))  # a new neighbour for a full row
    p = P.replace(alpha=jnp.float32(0.5), theta=jnp.float32(0.1))
    out = jax.jit(net.hebbian)(state, fwd, p)
    want = np.zeros_like(lat)
    # decayed: 0.3, 0.2, 0.2, 0.45; the weakest 0.2 twice -> unit 2 (the lower index) goes
    want[0, [1, 3, 4, 5]] = [0.3, 0.2, 0.45, 1.0]
    want[5, 0] = 1.0
    assert np.array_equal(np.asarray(out.lateral), want) and overflows(out) == 1


P_OVERFLOW = P.replace(
    alpha=jnp.float32(0.9), theta=jnp.float32(0.2), err_threshold=jnp.float32(0.5)
)


@jax.jit
def _overflow_step(state, x, kind, p):
    """kind 0: forward + eq. 4; 1: distance-driven insertion (always due); 2: error-driven."""
    fwd = net.forward(state, x, p)
    s1 = net.hebbian(state, fwd, p)
    s2, ins2 = net.insert_distance_driven(state, x, fwd, p.replace(act_threshold=1.0 - 1e-6))
    s3, ins3 = net.insert_error_driven(state, p)
    pick = lambda a, b, c: jnp.where(kind == 0, a, jnp.where(kind == 1, b, c))  # noqa: E731
    return jax.tree.map(pick, s1, s2, s3), fwd, (ins2.slot, ins3)


@pytest.mark.parametrize("seed", range(3))
def test_random_training_with_overflows_follows_the_rule(seed):
    """Hebbian steps and both insertions with K = 3 slots (overflows on most rows), checked
    after every step against :class:`RefLists`: connections, strengths, the counter, and the
    forward pass's neighbourhood."""
    k_slots, n = 3, 14
    cfg = net.DCSConfig(n_max=n, dim=2, outputs={"y": 1}, lateral="lists", max_degree=k_slots)
    rng = np.random.default_rng(seed)
    k = 6
    lat = sparse_symmetric(rng, k, k_slots)
    state = net.from_prototypes(
        cfg, rng.random((k, 2)), {"y": rng.normal(size=(k, 1))}, lat, rng.random(k)
    )
    ref = RefLists(np.asarray(state.lateral), k_slots)
    inserted = {1: 0, 2: 0}
    for t in range(60):
        x = rng.random(2)
        kind = 0 if t % 4 else int(rng.integers(1, 3))
        tau = np.asarray(state.resource)
        active = np.asarray(state.active)
        state, fwd, (slot2, ins3) = _overflow_step(state, x, kind, P_OVERFLOW)
        bmu = int(fwd.bmu)
        assert set(np.flatnonzero(np.asarray(fwd.nh)).tolist()) == {bmu} | set(ref.rows[bmu])
        if kind == 0:
            ref.hebbian(bmu, int(fwd.second), np.float32(0.9), np.float32(0.2))
        elif kind == 1 and active.sum() < n:
            ref.insert(int(slot2), [bmu])
            inserted[1] += 1
        elif kind == 2 and bool(ins3.inserted):
            inserted[2] += 1
            l_ = int(np.argmax(np.where(active, tau, -np.inf)))
            nbrs = sorted(ref.neighbours(l_) - {l_})
            n_ = nbrs[int(np.argmax(tau[nbrs]))]
            ref.rows[l_].pop(n_, None)
            ref.rows[n_].pop(l_, None)
            ref.insert(int(ins3.slot), [l_, n_])
        assert np.array_equal(np.asarray(state.lateral), ref.dense()), t
        assert overflows(state) == ref.overflows
        assert all(len(r) <= k_slots for r in ref.rows)
    assert ref.overflows > 5 and min(inserted.values()) > 0  # the rules were exercised


# --------------------------------------------------------------------------------------------
# Whole learners: hundreds of steps, the same trajectory in both forms
# --------------------------------------------------------------------------------------------


def test_supervised_trajectory_is_identical():
    def learner(form):
        cfg = net.DCSConfig(n_max=40, dim=2, outputs={"y": 1}, lateral=form, max_degree=12)
        return Supervised(cfg, kohonen="modulated")

    params = SupervisedParams.create(
        learning_rate=0.3,
        insert_interval=25.0,
        dcs=net.DCSParams.create(d=0.2, alpha=0.9, theta=0.1, err_threshold=0.2, act_threshold=0.2),
    )
    rng = np.random.default_rng(4)
    xs = jnp.asarray(rng.random((400, 2)), jnp.float32)
    ys = jnp.sin(3 * xs[:, :1]) * jnp.cos(2 * xs[:, 1:])
    runs = {}
    for form in ("dense", "lists"):
        ln = learner(form)
        runs[form] = jax.jit(ln.fit)(ln.init(), xs, ys, params)
    assert_same(runs["dense"], runs["lists"])
    final = runs["lists"][0].net
    deg = (np.asarray(final.lateral) > 0).sum(1)
    assert overflows(final) == 0
    assert int(final.n_units) >= 20 and deg.max() >= 5  # grown, with real neighbourhoods


def test_reinforce_trajectory_is_identical_under_vmap_with_compacted_growth():
    """300 steps of 3 agents as the experiment runs them: step(grow=False), then grow_where."""
    obs_dim, n_agents, steps = 3, 3, 300
    params = ReinforceParams.create(
        beta=0.05,
        beta_mu=0.01,
        beta_sigma=0.002,
        insert_interval=20.0,
        dcs=net.DCSParams.create(
            d=0.3,
            alpha=0.85,
            theta=0.1,
            eps_b=0.05,
            eps_n=0.01,
            err_threshold=0.5,
            act_threshold=0.25,
        ),
    )
    rng = np.random.default_rng(7)
    obs = jnp.asarray(rng.random((steps, n_agents, obs_dim)), jnp.float32)
    rew = jnp.asarray(rng.normal(size=(steps, n_agents)), jnp.float32)
    done = jnp.asarray(rng.random((steps, n_agents)) < 0.05)
    term = done & jnp.asarray(rng.random((steps, n_agents)) < 0.5)
    keys = jax.random.split(jax.random.PRNGKey(0), steps * n_agents).reshape(steps, n_agents, -1)

    def run(form):
        ctl = ReinforceDCS(n_max=48, obs_dim=obs_dim, lateral=form, max_degree=12)
        init = jax.vmap(lambda v0: ctl.prior(0.5, v0, 0.1, 0.3))(jnp.array([0.2, 0.3, 0.4]))

        def body(s, xs):
            k, o, r, d, tm = xs
            s, u, info, req = jax.vmap(lambda *a: ctl.step(*a, params=params, grow=False))(
                k, s, o, r, d, tm
            )
            return ctl.grow_where(s, req, params), (u, info)

        return jax.jit(lambda s: jax.lax.scan(body, s, (keys, obs, rew, done, term)))(init)

    dense, lists = run("dense"), run("lists")
    assert_same(dense, lists)
    final = lists[0].net
    assert overflows(final) == 0
    units = np.asarray(final.n_units)
    assert units.min() >= 10 and (np.asarray(final.lateral) > 0).sum(-1).max() >= 4
