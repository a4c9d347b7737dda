"""The compiled program: every seed's controller and robot in one vmapped ``lax.scan``.

Each loop iteration is one controller step: the agent sees ``s_t`` with the reinforcement of its
previous action, learns, and acts; the simulator then either drives (``step_core``) or, when
the trial has just ended, runs the orientation behaviour in a separate compacted pass over only
the robots that need it (docs/design.md §9: under ``vmap`` a ``cond`` would run it for every robot);
the reinforcement is the environment's (:mod:`sim.reward`, eqs. 17-18 and ``r_final``).
Per-trial metrics are accumulated in the loop and written once per trial (memory O(seeds × trials)).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

import sim
from dcsjax.batching import apply_where
from experiments.avoidance import streams
from experiments.avoidance.build import controller, initial_agent, sim_config
from experiments.avoidance.config import Static

TRIAL_VARS = (
    "collided",
    "steps",
    "reinforcement",
    "td_error",
    "units",
    "distance",
    "speed",
    "sigma_v",
    "sigma_w",
)
ACC = ("steps", "reinf", "td2", "tdn", "dist", "speed", "sv", "sw", "coll")
EVAL_VARS = ("speed", "collisions", "distance", "collisions_per_100m", "meets")


def fresh_carry(env, key, agent, p_sim, n_trials: int = 0) -> dict:
    """One robot's loop state at the start of a run: the robot reset in ``p_sim``'s world,
    ``agent`` with no previous action, empty accumulators, a trial buffer of ``n_trials``."""
    _, s = env.reset(key, p_sim)
    return {
        "agent": agent.replace(prev_valid=jnp.zeros((), bool), trace=jnp.zeros_like(agent.trace)),
        "sim": s,
        "reward": jnp.zeros((), jnp.float32),
        "done": jnp.zeros((), bool),
        "terminal": jnp.zeros((), bool),
        "psi": sim.psi(s.readings, p_sim),  # Ψ(s_t), the reward's potential (eq. 18)
        "acc": {k: jnp.zeros((), jnp.float32) for k in ACC},
        "trial": jnp.zeros((), jnp.int32),
        "steps": jnp.zeros((), jnp.int32),
        "buffer": {k: jnp.full((n_trials,), jnp.nan, jnp.float32) for k in TRIAL_VARS}
        if n_trials
        else {},
    }


def trial_record(acc: dict, units):
    """The per-trial variables (:data:`TRIAL_VARS`) from a trial's accumulators."""
    steps = jnp.maximum(acc["steps"], 1.0)
    return {
        "collided": acc["coll"],
        "steps": acc["steps"],
        "reinforcement": acc["reinf"],
        "td_error": acc["td2"] / jnp.maximum(acc["tdn"], 1.0),
        "units": jnp.asarray(units).astype(jnp.float32),
        "distance": acc["dist"],
        "speed": acc["speed"] / steps,
        "sigma_v": acc["sv"] / steps,
        "sigma_w": acc["sw"] / steps,
    }


def at(name: str) -> str:
    """The key path (``jax.tree_util.keystr``) of the traced parameters' entry ``name``, e.g.
    ``at("agent") == "['agent']"``: the ``prefix`` of :meth:`Program.axes`."""
    return jax.tree_util.keystr((jax.tree_util.DictKey(name),))


def by_sharing(tree, shared, f_run, f_shared, prefix: str = ""):
    """``tree`` (the traced parameters found at ``prefix``) with ``f_shared`` applied to the
    leaves whose key paths are in ``shared`` (``Static.shared_params``) and ``f_run`` to the
    others, those with a run axis."""
    names = set(shared)
    return jax.tree_util.tree_map_with_path(
        lambda path, x: f_shared(x) if prefix + jax.tree_util.keystr(path) in names else f_run(x),
        tree,
    )


def _walls_corner(world):
    """The lower-left corner ``(x, y)`` of a world's valid wall segments."""
    pts = jnp.where(world.valid[:, None, None], world.walls, jnp.inf)
    return jnp.min(pts, axis=(0, 1))


@functools.lru_cache(maxsize=8)
def get_program(st: Static) -> Program:
    """One :class:`Program` (and so one compilation) per static configuration."""
    return Program(st)


class Program:
    """The compiled pieces for one static configuration (cached per :class:`Static`).

    ``init(seed_keys, params)`` and ``chunk(...)`` are jitted (and sharded over
    ``st.n_devices``); ``init_runs`` and ``steps`` are the same functions unjitted, for callers
    that compose them in their own jitted code (evaluation, trajectories, benchmarks)."""

    def __init__(self, st: Static):
        self.st = st
        self.env = sim.LabmateEnv(sim_config(st.max_segments, st.cull_slots))
        self.ctl = controller(st.n_max, st.kohonen, self.env.config, st.lateral, st.max_degree)
        self._chunks: dict = {}
        self._eval_jit = None
        self.init = jax.jit(self._sharded(self.init_runs, n_args=2))

    def map_runs(self, tree, prefix: str, f_run, f_shared=lambda x: x):
        """``tree`` (the traced parameters found at ``prefix`` of the whole tree: ``""``, or
        ``at("agent")``, ``at("sim_test")``, …) with ``f_run`` applied to the leaves that have
        a leading run axis and ``f_shared`` to those every run shares: all of them in a single
        run, ``st.shared_params`` in a sweep."""
        if not self.st.batched:
            return jax.tree.map(f_shared, tree)
        return by_sharing(tree, self.st.shared_params, f_run, f_shared, prefix)

    def axes(self, tree, prefix: str = ""):
        """The ``vmap`` in_axes prefix of ``tree`` (see :meth:`map_runs`): ``None`` in a single
        run, else a tree of per-leaf axes, ``0`` or ``None`` (shared)."""
        if not self.st.batched:
            return None
        return self.map_runs(tree, prefix, lambda _: 0, lambda _: None)

    def _sharded(self, fn, n_args: int, shared: tuple[int, ...] = (), prefix: str = ""):
        """``fn(*run_batched_args, params, ...)`` split over ``st.n_devices`` local devices
        along the run axis with ``jax.shard_map`` (identity for one device). The first
        ``n_args - 1`` arguments have a leading run axis; argument ``n_args - 1`` is the traced
        parameters found at ``prefix`` (their run axes as :meth:`axes` says); later arguments
        have a run axis unless their index is in ``shared`` (every device gets those whole)."""
        if self.st.n_devices <= 1:
            return fn
        from jax.sharding import Mesh
        from jax.sharding import PartitionSpec as P

        mesh = Mesh(np.array(jax.local_devices()[: self.st.n_devices]), ("runs",))
        n_total = max([n_args, *(i + 1 for i in shared)])

        def call(*args):
            specs = [P() if i in shared else P("runs") for i in range(n_total)]
            specs[n_args - 1] = self.map_runs(
                args[n_args - 1], prefix, lambda _: P("runs"), lambda _: P()
            )
            return jax.shard_map(
                fn, mesh=mesh, in_specs=tuple(specs), out_specs=P("runs"), check_vma=False
            )(*args)

        return call

    def chunk(self, carry, keys, params, sim_key: str, n_steps: int, learn: bool, record: bool):
        """``n_steps`` loop iterations for every run (one compiled program per static choice)."""
        k = (sim_key, n_steps, learn, record)
        if k not in self._chunks:
            f = functools.partial(
                self.steps, sim_key=sim_key, n_steps=n_steps, learn=learn, record=record
            )
            self._chunks[k] = jax.jit(self._sharded(f, n_args=3))
        return self._chunks[k](carry, keys, params)

    @property
    def compiled_chunks(self) -> tuple:
        """The jitted chunk functions made so far (one per static choice of :meth:`chunk`),
        e.g. to check their jit caches: a new traced value must not add an entry."""
        return tuple(self._chunks.values())

    # ---- state ------------------------------------------------------------------------------

    def init_runs(self, seed_keys, params):
        """Per-run initial carry (vmapped over runs) from the run keys: eq. 16's agent, the
        robot reset in the training world (the run's ``init`` stream)."""

        def one(key, p):
            k = jax.random.fold_in(key, streams.RUN_STREAMS["init"])
            agent = initial_agent(self.ctl, p, key)
            p_sim = p["sim_train"]
            if self.st.train_rooms:  # the first segment's room (the worlds stream)
                kw = jax.random.fold_in(key, streams.RUN_STREAMS["worlds"])
                room = self.draw_room(kw, 0, p.get("curriculum"))
                p_sim = p_sim.replace(world=p["rooms"].select(room))
            c = fresh_carry(self.env, k, agent, p_sim, self.st.trials)
            if self.st.train_rooms:
                # the room's walls ride in the carry: gathered from the stack only when the
                # room changes, not at every step
                c["room"], c["worlds_key"], c["world"] = room, kw, p_sim.world
            if self.st.check_episodes:
                # early stopping (criterion.early_stop): set by the driver after a check
                c["frozen"] = jnp.zeros((), bool)
            return c

        return jax.vmap(one, in_axes=(0, self.axes(params)))(seed_keys, params)

    def draw_room(self, worlds_key, segment, curriculum=None):
        """The room of one run's training segment ``segment`` from the run's ``worlds`` stream
        (:func:`streams.segment_keys`): uniform over the stack's rooms, or with a curriculum
        (``run.curriculum``; ``curriculum``: its traced ramp ``{"trials", "start"}``) uniform
        over the first ``ceil(N * share)`` rooms of the ordered stack, ``share = min(1, start
        + (1 - start) * t / trials)`` at the segment's first trial ``t``."""
        k_draw, _ = streams.segment_keys(worlds_key, segment)
        n = self.st.train_rooms
        if curriculum is None:
            return jax.random.randint(k_draw, (), 0, n, jnp.int32)
        t = jnp.asarray(segment, jnp.float32) * self.st.room_trials
        start = curriculum["start"]
        share = jnp.minimum(1.0, start + (1.0 - start) * t / curriculum["trials"])
        m = jnp.clip(jnp.ceil(share * n), 1, n).astype(jnp.int32)
        return jax.random.randint(k_draw, (), 0, m, jnp.int32)

    # ---- one chunk of loop iterations over all seeds -------------------------------------------

    def steps(self, carry, keys, params, sim_key, n_steps: int, learn: bool, record: bool):
        """``n_steps`` iterations for every seed; ``keys[S, 2]`` per-run step bases (step ``s``
        of a run draws from ``split(fold_in(key, s), 3)``, ``s`` counted in the carry: in
        training the run's ``train`` stream, :func:`streams.step_keys`)."""
        ctl, env, target = self.ctl, self.env, self.st.trials
        p_sim = params[sim_key]
        p_agent = params["agent"]
        a_ax, s_ax = self.axes(p_agent, at("agent")), self.axes(p_sim, at(sim_key))
        n = keys.shape[0]
        # training across rooms (run.train_family): each run drives in its own room of the
        # stack params["rooms"], the world gathered by the run's room index
        rooms = bool(self.st.train_rooms) and sim_key == "sim_train" and "room" in carry
        if rooms:
            stack = params["rooms"]
            w_ax = jax.tree.map(lambda _: None, p_sim) if s_ax is None else s_ax
            w_ax = w_ax.replace(world=jax.tree.map(lambda _: 0, p_sim.world))
            # the curriculum's ramp (run.curriculum; absent: uniform draws), shared or per run
            # as its leaves are
            curriculum = params.get("curriculum")
            cur_ax = self.axes(curriculum, at("curriculum"))

        def body(c, t):
            # [decision] the step's key folds in the run's own step count, not the position in
            # the chunk, so the training records do not depend on the chunk size
            k = streams.step_keys(keys, c["steps"])
            k_agent, k_env, k_or = k[:, 0], k[:, 1], k[:, 2]
            active = c["trial"] < target if record else jnp.ones((n,), bool)
            learns = active & learn
            if "frozen" in c:  # a seed stopped early drives on without learning
                learns = learns & ~c["frozen"]
            # 1. the agent sees s_t and r(t), learns from δ(t), draws u_t
            step = functools.partial(ctl.step, grow=False)
            agent, u, info, req = jax.vmap(step, in_axes=(0, 0, 0, 0, 0, 0, a_ax, 0))(
                k_agent,
                c["agent"],
                c["sim"].readings,
                c["reward"],
                c["done"],
                c["terminal"],
                p_agent,
                learns,
            )
            # growth only for the agents that may insert (a compacted pass; the same result)
            agent = ctl.grow_where(agent, req, p_agent, params_axis=a_ax)
            acc = dict(c["acc"])
            had_prev = c["agent"].prev_valid
            acc["td2"] = acc["td2"] + jnp.where(had_prev, info.td_error**2, 0.0)
            acc["tdn"] = acc["tdn"] + had_prev.astype(jnp.float32)
            # 2. a trial that ended at s_t is recorded now (its last TD error included)
            done = c["done"]
            buf = c["buffer"]
            if record:
                rec = trial_record(acc, agent.net.n_units)
                write = done & active
                idx = jnp.where(write, c["trial"], target)  # out of range -> dropped
                buf = {
                    kname: jax.vmap(lambda b, i, v: b.at[i].set(v, mode="drop"))(
                        buf[kname], idx, rec[kname]
                    )
                    for kname in TRIAL_VARS
                }
            trial = c["trial"] + (done & active).astype(jnp.int32)
            acc = jax.tree.map(lambda a: jnp.where(done, 0.0, a), acc)
            # 3. the simulator's one transition (sim.LabmateEnv.advance, shared with the
            # evaluations): drive (not done) or orientation behaviour (done: the trial ended
            # at the previous iteration; ``done`` equals ``c["sim"].pending > 0``). u is the
            # pre-clip sample (eq. 10): the simulator clips it to the actuator limits for
            # execution only
            if rooms:
                # a trial counted now that completes a segment of st.room_trials trials draws
                # the next segment's room; where it differs, the robot starts the next trial
                # at that room's start (env.reset) instead of orienting where it is
                seg, at_end = jnp.divmod(trial, self.st.room_trials)
                switch = done & active & (at_end == 0)
                # the draws, in a compacted pass over the runs whose segment ended (a few per
                # step), not on every run's step
                room = apply_where(
                    lambda _, kw, j, cur: self.draw_room(kw, j, cur),
                    switch,
                    c["room"],
                    (c["worlds_key"], seg, curriculum),
                    arg_axes=(0, 0, cur_ax),
                )
                moved = room != c["room"]
                # the robots that move skip the orientation pass (their transition is
                # replaced by the reset; ``done`` masks what they report in the accumulators)
                sim_in = c["sim"].replace(pending=jnp.where(moved, 0, c["sim"].pending))
                p_run = p_sim.replace(world=c["world"])
                new_sim, cinfo = env.advance(k_env, k_or, sim_in, u, p_run, params_axis=w_ax)

                def reset(_, kw, j, r, p):
                    w = stack.select(r)
                    _, k_reset = streams.segment_keys(kw, j)
                    return env.reset(k_reset, p.replace(world=w))[1], w

                new_sim, world = apply_where(
                    reset,
                    moved,
                    (new_sim, c["world"]),
                    (c["worlds_key"], seg, room, p_sim),
                    arg_axes=(0, 0, 0, s_ax),
                )
            else:
                new_sim, cinfo = env.advance(k_env, k_or, c["sim"], u, p_sim, params_axis=s_ax)
            # the environment's reward (sim.reward, eqs. 17-18 and r_final) from the carried
            # potential Ψ(s_{t-1}) and Ψ(s_t) of the new readings. [decision] Ψ is computed
            # once per step, here, on the merged readings and carried: recomputing Ψ(s_{t-1})
            # inside step_core (its reward hook) rounds the 8-term sum differently in another
            # XLA fusion, which changes trajectories at the float32 rounding level
            psi_new = jax.vmap(sim.psi, in_axes=(0, s_ax))(new_sim.readings, p_sim)
            collision = cinfo["collision"] & ~done
            r = sim.from_potentials(c["psi"], psi_new, collision, p_sim, cinfo["distance"])
            r = jnp.where(done, 0.0, r)  # the orientation behaviour earns nothing
            stepped = (~done).astype(jnp.float32)
            acc["steps"] = acc["steps"] + stepped
            acc["reinf"] = acc["reinf"] + r
            acc["dist"] = acc["dist"] + jnp.where(done, 0.0, cinfo["distance"])
            acc["speed"] = acc["speed"] + stepped * cinfo["vel"][:, 0]
            acc["sv"] = acc["sv"] + stepped * info.sigma[:, 0]
            acc["sw"] = acc["sw"] + stepped * info.sigma[:, 1]
            acc["coll"] = jnp.where(done, 0.0, collision.astype(jnp.float32))
            new = {
                "agent": agent,
                "sim": new_sim,
                "reward": r,
                "done": jnp.where(done, False, cinfo["done"]),
                "terminal": jnp.where(done, False, collision),
                "psi": psi_new,
                "acc": acc,
                "trial": trial,
                "steps": c["steps"] + 1,
                "buffer": buf,
            }
            if "frozen" in c:
                new["frozen"] = c["frozen"]
            if "room" in c:
                new["room"] = room if rooms else c["room"]
                new["world"] = world if rooms else c["world"]
                new["worlds_key"] = c["worlds_key"]
            return new, None

        out, _ = jax.lax.scan(body, carry, jnp.arange(n_steps))
        return out

    # ---- evaluation ----------------------------------------------------------------------------

    def evaluate(self, carry, keys, params):
        """Frozen controllers in the test world for ``eval_steps`` steps from its start pose.
        Returns per-run host arrays :data:`EVAL_VARS`: ``speed`` (m/s), ``collisions``,
        ``distance`` (m), ``collisions_per_100m`` and ``meets`` (the learned criterion)."""
        if self._eval_jit is None:
            self._eval_jit = jax.jit(self._sharded(self.eval_runs, n_args=3))
        tot = self._eval_jit(carry["agent"], keys, params)
        return self._finish_eval(tot, params)

    def eval_runs(self, agents, keys, params):
        """Totals (collisions, distance, steps) of ``eval_steps`` frozen steps per run;
        ``keys[R, 2]``: one episode key per run (:func:`streams.episode_keys`)."""

        def start(key, agent, p):
            return fresh_carry(self.env, streams.reset_key(key), agent, p["sim_test"])

        ev = jax.vmap(start, in_axes=(0, 0, self.axes(params)))(keys, agents, params)
        base = jax.vmap(streams.step_base)(keys)

        # count collisions/distance with an accumulator outside the trial records
        def body(c, t):
            st, tot = c
            st2 = self.steps(st, base, params, "sim_test", 1, False, False)
            coll = st2["terminal"] & ~st["done"]
            dist = st2["acc"]["dist"] - jnp.where(st["done"], 0.0, st["acc"]["dist"])
            tot = {
                "collisions": tot["collisions"] + coll.astype(jnp.float32),
                "distance": tot["distance"] + jnp.maximum(dist, 0.0),
                "steps": tot["steps"] + (~st["done"]).astype(jnp.float32),
            }
            return (st2, tot), None

        z = jnp.zeros(keys.shape[0], jnp.float32)
        (_, tot), _ = jax.lax.scan(
            body, (ev, {"collisions": z, "distance": z, "steps": z}), jnp.arange(self.st.eval_steps)
        )
        return tot

    def _finish_eval(self, tot, params):
        tot = {k: np.asarray(v) for k, v in tot.items()}
        dt = np.asarray(params["sim_test"].dt)  # a scalar, or per run in a sweep
        tot["speed"] = tot["distance"] / np.maximum(tot["steps"] * dt, 1e-9)
        tot["collisions_per_100m"] = 100.0 * tot["collisions"] / np.maximum(tot["distance"], 1.0)
        crit = params["criterion"]
        tot["meets"] = (tot["speed"] >= np.asarray(crit["speed"])) & (
            tot["collisions_per_100m"] <= np.asarray(crit["collisions_per_100m"])
        )
        return tot

    # ---- the final evaluation: K episodes per run at once -------------------------------------

    POLICIES = ("mean", "sample", "wanderer")

    def episodes(
        self,
        agents,
        p_agent,
        p_sim,
        poses,
        keys,
        which,
        n_steps: int,
        sim_key: str = "sim_test",
        behaviour: bool = False,
    ):
        """Frozen-policy episodes: for run ``r`` and start pose ``k``, ``n_steps`` controller
        steps from ``poses[k]`` in ``p_sim``'s world; a trial that ends (collision or time-out)
        is followed by the orientation behaviour at the next iteration, through the transition
        training uses (:meth:`sim.LabmateEnv.advance`). ``which`` (traced, an index
        into :data:`POLICIES`): the controller's mean action u = μ, a sampled action
        u ~ N(μ, σ²) (eq. 10), or the simulator's hand-coded wanderer. ``agents`` and
        ``p_agent`` have a leading run axis; ``p_sim`` (``params[sim_key]``, or a world padded
        from it) has the run axes :meth:`axes` gives; ``keys[R, K, 2]`` episode keys
        (:func:`streams.episode_keys`: the reset draws from :func:`streams.reset_key`, step
        ``t`` from ``streams.step_keys(streams.step_base(key), t)``). Returns totals
        ``{distance, collisions, steps}`` of shape ``[R, K]`` (``steps``: the driving
        iterations, those that did not orient). With ``behaviour`` (static) also each
        episode's ``coverage`` (cells), ``gyration`` (m) and ``turning_s`` (s) of
        :mod:`sim.behaviour` over its driving iterations, on a grid whose corner is the lower
        left of the world's walls; without it the program is the one before these measures
        existed. Unjitted; see :meth:`run_episodes`."""
        env, ctl = self.env, self.ctl
        k = keys.shape[1]
        # one parameter set per run -> per episode (the shared leaves stay shared)
        p_ax = self.axes(p_sim, at(sim_key))
        p_flat = self.map_runs(p_sim, at(sim_key), lambda x: jnp.repeat(x, k, axis=0))

        def controller(agent, pa, obs, key):
            mu, sigma, _, _ = ctl.policy(agent, obs, pa)
            return jnp.where(which == 0, mu, mu + sigma * jax.random.normal(key, mu.shape))

        act = jax.vmap(jax.vmap(controller, in_axes=(None, None, 0, 0)), in_axes=(0, 0, 0, 0))
        return drive_episodes(
            env,
            lambda obs, key: act(agents, p_agent, obs, key),
            p_flat,
            p_ax,
            poses,
            keys,
            which,
            n_steps,
            behaviour,
        )

    def run_episodes(
        self,
        policy: str,
        agents,
        p_agent,
        p_sim,
        poses,
        keys,
        n_steps: int,
        sim_key: str = "sim_test",
        behaviour: bool = False,
    ):
        """:meth:`episodes` jitted (and sharded over the run axis) for ``policy`` in
        :data:`POLICIES`: one compilation serves every policy, and every world whose walls
        have the same number of slots and whose parameters have the same run axes. Host
        arrays ``[R, K]``."""
        per_run = self.map_runs(p_sim, at(sim_key), lambda _: True, lambda _: False)
        fkey = ("episodes", n_steps, tuple(jax.tree.leaves(per_run)), behaviour)
        if fkey not in self._chunks:
            f = functools.partial(
                self.episodes, n_steps=n_steps, sim_key=sim_key, behaviour=behaviour
            )
            # (agents, p_agent, p_sim, poses, keys, which): the poses and the policy are shared
            self._chunks[fkey] = jax.jit(
                self._sharded(f, n_args=3, shared=(3, 5), prefix=at(sim_key))
            )
        which = jnp.asarray(self.POLICIES.index(policy), jnp.int32)
        return jax.device_get(self._chunks[fkey](agents, p_agent, p_sim, poses, keys, which))

    def trajectory(self, agent, params, sim_key: str, key, n_steps: int, learn: bool):
        """Poses and collision flags of one robot driven by ``agent`` (a single seed's
        AgentState) for ``n_steps`` steps in ``params[sim_key]``'s world (host arrays);
        ``key``: an episode key (:func:`streams.episode_keys`)."""
        c = jax.tree.map(
            lambda x: x[None],
            fresh_carry(self.env, streams.reset_key(key), agent, params[sim_key]),
        )
        base = streams.step_base(key)[None]

        @jax.jit
        def run(c):
            def body(c, t):
                c2 = self.steps(c, base, params, sim_key, 1, learn, False)
                return c2, (c2["sim"].pose[0], c2["terminal"][0])

            return jax.lax.scan(body, c, jnp.arange(n_steps))[1]

        poses, coll = run(c)
        return np.asarray(poses), np.asarray(coll)


def drive_episodes(env, act, p_flat, p_ax, poses, keys, which, n_steps: int, behaviour: bool):
    """The frozen-policy episodes of :meth:`Program.episodes` for any controller: ``act(obs,
    keys) -> u`` maps readings ``[R, K, n_sonars]`` and the agent's step keys ``[R, K, 2]`` to
    actions ``[R, K, 2]`` (``which`` 2, the wanderer, replaces them); ``p_flat``: the
    simulator's parameters per episode (run-major, axes ``p_ax``, or shared with ``None``).
    The DCS controller and the baselines' learners (:mod:`experiments.baselines`) drive the
    same episodes through this one loop, the one transition of training
    (:meth:`sim.LabmateEnv.advance`). Returns totals ``[R, K]``."""
    from sim.render import wander_policy

    r, k = keys.shape[:2]
    b = r * k
    pose = jnp.tile(jnp.asarray(poses, jnp.float32), (r, 1))  # [B, 3], run-major
    kflat = keys.reshape(b, 2)

    def start(key, pose, p):
        # [decision] the robot starts at the pose itself (no heading jitter)
        at = p.replace(world=p.world.replace(start=pose), heading_jitter=0.0 * p.dt)
        return env.reset(streams.reset_key(key), at)[1]

    wander = jax.vmap(wander_policy, in_axes=(0, p_ax))
    states = jax.vmap(start, in_axes=(0, 0, p_ax))(kflat, pose, p_flat)
    base = jax.vmap(streams.step_base)(kflat)

    def body(c, t):
        states, tot = c
        # the agent's, the simulator's and the orientation's keys, as in training
        kt = streams.step_keys(base, jnp.full((b,), t, jnp.int32))
        obs = states.readings
        u = act(obs.reshape(r, k, -1), kt[:, 0].reshape(r, k, 2))
        u = jnp.where(which == 2, wander(obs, p_flat), u.reshape(b, -1))
        # the one transition of training (sim.LabmateEnv.advance): a trial that ended at
        # the previous iteration is followed by the orientation behaviour now
        states, info = env.advance(kt[:, 1], kt[:, 2], states, u, p_flat, params_axis=p_ax)
        drove = ~info["pending"]  # only driving iterations count (distance, time)
        new = {
            "distance": tot["distance"] + jnp.where(drove, info["distance"], 0.0),
            "collisions": tot["collisions"] + (info["collision"] & drove).astype(jnp.float32),
            "steps": tot["steps"] + drove.astype(jnp.float32),
        }
        if behaviour:
            new["behaviour"] = jax.vmap(sim.behaviour.update)(
                tot["behaviour"], states.pose, info["vel"], drove, origin
            )
        return (states, new), None

    z = jnp.zeros((b,), jnp.float32)
    tot0 = {"distance": z, "collisions": z, "steps": z}
    if behaviour:
        tot0["behaviour"] = jax.vmap(lambda _: sim.behaviour.init())(z)
        origin = jax.vmap(lambda _, p: _walls_corner(p.world), in_axes=(0, p_ax))(z, p_flat)
    (_, tot), _ = jax.lax.scan(body, (states, tot0), jnp.arange(n_steps))
    if behaviour:
        dt = jnp.broadcast_to(jax.vmap(lambda _, p: p.dt, in_axes=(0, p_ax))(z, p_flat), (b,))
        tot.update(sim.behaviour.summary(tot.pop("behaviour"), dt))
    return jax.tree.map(lambda x: x.reshape(r, k), tot)
