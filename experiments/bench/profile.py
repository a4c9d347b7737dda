"""Where a training step's time goes: jitted micro-benchmarks of its pieces (the command line:
``python -m experiments.bench.train --profile``; the rest of the benchmark:
:mod:`experiments.bench.measure`).

At ``--profile-batch`` seeds, after a warm-up chunk of training (grown networks, robots
mid-trial), each piece of a step is jitted on its own as a ``lax.scan`` of ``--profile-steps``
iterations over the vmapped batch whose carry feeds the piece's output back into its input (so
XLA cannot hoist the work out of the loop), with the per-iteration random keys precomputed;
compile excluded (one warm call), median of ``--repeats`` timed calls divided by the
iterations. Pieces: the whole step (``Program.chunk``), key derivation, ``step_core`` (drive +
sonars + trial end), the sonar cast alone, the controller forward + readout
(``ReinforceDCS.policy``), the controller step with learning on (as the program: a traced
per-seed flag) and with learning statically off (XLA then drops the updates; **[decision]** the
difference is reported as the learning updates' cost), the individual learning pieces of
``ReinforceDCS.step`` (actor/critic output update, resource, Hebbian, Kohonen, the two
insertions), ``orient_where`` at the measured trial-end rate and for every robot, and the trial
metrics (Ψ, accumulators, record writes). Pieces run in isolation, so their sum need not equal
the whole step (fusion, scheduling and memory traffic differ); the JSON reports both.
"""

from __future__ import annotations

import functools
import statistics
import time

import jax
import jax.numpy as jnp
import numpy as np

import sim as simlib
from dcsjax import network as net
from dcsjax.reinforce import eligibilities
from experiments.avoidance import streams
from experiments.avoidance.program import TRIAL_VARS, trial_record
from experiments.avoidance.setup import resolve
from experiments.bench.measure import bench_config
from sim import psi


def _per_step(ts, k_steps, batch) -> dict:
    """Median (and, as a check on a busy machine, minimum) time per scan iteration."""
    med = statistics.median(ts)
    return {
        "us_per_step": med / k_steps * 1e6,
        "us_per_step_min": min(ts) / k_steps * 1e6,
        "ns_per_agent_step": med / (k_steps * batch) * 1e9,
    }


def profile(
    batch: int, k_steps: int, repeats: int, trials: int, warm_steps: int, sets=(), log=None
) -> dict:
    """The pieces of one step timed at ``batch`` seeds after ``warm_steps`` of training, each
    as a scan of ``k_steps`` iterations, median of ``repeats`` (see the module docstring)."""
    cfg = bench_config(batch, warm_steps, trials, sets)
    s = resolve(cfg, n_devices=1)
    st, prog, params = s.static, s.program, s.params
    train_keys = s.keys("train")
    carry = prog.init(s.run_keys, params)
    carry = jax.block_until_ready(
        prog.chunk(
            carry,
            train_keys,
            params,
            "sim_train",
            n_steps=warm_steps,
            learn=True,
            record=True,
        )
    )
    trial_rate = float(np.asarray(carry["trial"]).sum()) / (batch * warm_steps)
    ctl, env = prog.ctl, prog.env
    p_agent, p_sim = params["agent"], params["sim_train"]
    # per-iteration keys, precomputed: [K, B, 3, 2] as the chunk derives them (the steps
    # after the warm-up's, of each run's train stream)
    steps0 = carry["steps"]
    all_keys = jax.jit(
        lambda b: jax.vmap(lambda t: streams.step_keys(b, steps0 + t))(jnp.arange(k_steps))
    )(train_keys)
    rng = np.random.default_rng(0)
    n_mask = max(1, int(round(trial_rate * batch)))
    mask_real = np.zeros(batch, bool)
    mask_real[rng.choice(batch, n_mask, replace=False)] = True
    mask_real = jnp.asarray(mask_real)
    agent, sim_s = carry["agent"], carry["sim"]
    obs = sim_s.readings
    fwd0 = jax.jit(jax.vmap(net.forward, in_axes=(0, 0, None)))(agent.net, obs, p_agent.dcs)
    lo = jnp.stack([p_sim.v_min, -p_sim.omega_max])
    hi = jnp.stack([p_sim.v_max, p_sim.omega_max])
    u_exec = jnp.clip(agent.prev_u, lo, hi)
    learn_arr = jnp.ones((batch,), bool)

    def program_step(k, agent, learn):
        """The controller step as the program runs it (growth in the compacted pass);
        ``learn``: a per-seed array, or a constant ``False``."""
        v_step = jax.vmap(
            functools.partial(ctl.step, grow=False),
            in_axes=(0, 0, 0, 0, 0, 0, None, None if learn is False else 0),
        )
        a, u, _, req = v_step(
            k, agent, obs, carry["reward"], carry["done"], carry["terminal"], p_agent, learn
        )
        return ctl.grow_where(a, req, p_agent), u

    def timed(fn, init, xs=all_keys):
        run = jax.jit(lambda c, x: jax.lax.scan(lambda c, k: (fn(c, k), None), c, x)[0])
        jax.block_until_ready(run(init, xs))
        ts = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            jax.block_until_ready(run(init, xs))
            ts.append(time.perf_counter() - t0)
        return _per_step(ts, k_steps, batch)

    def full_step():
        keys = train_keys

        def f():
            return prog.chunk(
                carry,
                keys,
                params,
                "sim_train",
                n_steps=k_steps,  # noqa: E731
                learn=True,
                record=True,
            )

        jax.block_until_ready(f())
        ts = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            jax.block_until_ready(f())
            ts.append(time.perf_counter() - t0)
        return _per_step(ts, k_steps, batch)

    def keys_piece(c, t):  # as the chunk derives each iteration's keys (legacy uint32 keys)
        k = streams.step_keys(train_keys, jnp.full((batch,), t, jnp.int32))
        return c + k[:, 0, 0]

    def step_core(c, k):
        term, _, info, _ = jax.vmap(env.step_core, in_axes=(0, 0, 0, None))(
            k[:, 1], c, u_exec, p_sim
        )
        return term

    def sonar(c, k):
        d = jax.vmap(simlib.sonar_distances, in_axes=(0, None))(c["pose"], p_sim)
        return {
            "pose": c["pose"].at[:, 2].add(1e-3),
            "acc": c["acc"] + jnp.sum(jnp.minimum(d, 100.0), axis=1),
        }

    def policy(c, k):
        mu, sigma, v, _ = jax.vmap(ctl.policy, in_axes=(0, 0, None))(c["agent"], c["obs"], p_agent)
        return {
            "agent": c["agent"],
            "obs": c["obs"] + 1e-6 * (mu[:, :1] + sigma[:, :1] + v[:, None]),
        }

    def ctl_step(learn):
        def f(c, k):
            # learn: a traced per-seed flag, as in the program; else statically off, so XLA
            # drops the updates
            a, u = program_step(k[:, 0], c["agent"], learn_arr if learn else False)
            return {"agent": a, "acc": c["acc"] + u[:, 0]}

        return f

    def actor_critic(c, k):
        a = c["agent"]

        def one(a, delta):
            e_mu, e_sigma = eligibilities(a.prev_u, a.prev_mu, a.prev_sigma, a.prev_act)
            grads = {"mu": -delta * e_mu, "sigma": -delta * e_sigma, "value": -delta * a.trace}
            upd, _ = ctl.optimizer.update(grads, a.opt_state, a.net.outputs)
            rates = {"mu": p_agent.beta_mu, "sigma": p_agent.beta_sigma, "value": p_agent.beta}
            outs = {
                kk: a.net.outputs[kk] + rates[kk] * upd[kk] * net.unit_mask(a.net.active, upd[kk])
                for kk in upd
            }
            return a.replace(net=a.net.replace(outputs=outs))

        return {"agent": jax.vmap(one)(a, 1e-3 * carry["reward"])}

    def net_piece(which):
        def f(c, k):
            n = c["net"]
            vm = jax.vmap
            if which == "resource":
                n = vm(net.accumulate_resource, in_axes=(0, 0, 0, None))(
                    n, agent.prev_bmu, 1e-3 * jnp.abs(carry["reward"]), p_agent.dcs
                )
            elif which == "hebbian":
                n = vm(net.hebbian, in_axes=(0, 0, None))(n, fwd0, p_agent.dcs)
            elif which == "kohonen":
                n = vm(lambda n, x, fw: net.kohonen(n, x, fw, p_agent.dcs, st.kohonen))(
                    n, obs, fwd0
                )
            elif which == "insert_error_driven":
                n, _ = vm(net.insert_error_driven, in_axes=(0, None))(n, p_agent.dcs)
            elif which == "insert_distance_driven":
                n, _ = vm(net.insert_distance_driven, in_axes=(0, 0, 0, None))(
                    n, obs, fwd0, p_agent.dcs
                )
            return {"net": n}

        return f

    def orient(mask):
        def f(c, k):
            new, _ = simlib.orient_where(k[:, 2], c, mask, p_sim, env.config)
            return new

        return f

    def metrics(c, k):
        acc, buf = c["acc"], c["buffer"]
        psi_new = jax.vmap(psi, in_axes=(0, None))(c["readings"], p_sim)
        rec = trial_record(acc, jnp.sum(c["active"], axis=-1))
        idx = jnp.where(mask_real, c["trial"], st.trials)
        buf = {
            kk: jax.vmap(lambda b, i, v: b.at[i].set(v, mode="drop"))(buf[kk], idx, rec[kk])
            for kk in TRIAL_VARS
        }
        acc = jax.tree.map(lambda a: jnp.where(mask_real, 0.0, a + psi_new), acc)
        return {
            **c,
            "acc": acc,
            "buffer": buf,
            "trial": c["trial"] + mask_real,
            "readings": c["readings"] + 1e-7 * psi_new[:, None],
        }  # not loop-invariant

    zb = jnp.zeros((batch,), jnp.float32)
    pieces = {}
    if log:
        log(f"profile at {batch} seeds, {k_steps} iterations per timed scan")
    pieces["full_step"] = full_step()
    pieces["keys"] = timed(keys_piece, jnp.zeros((batch,), jnp.uint32), jnp.arange(k_steps))
    pieces["sim_step_core"] = timed(step_core, sim_s)
    pieces["sonar_cast"] = timed(sonar, {"pose": sim_s.pose, "acc": zb})
    pieces["controller_forward_readout"] = timed(policy, {"agent": agent, "obs": obs})
    pieces["controller_step_learning"] = timed(ctl_step(True), {"agent": agent, "acc": zb})
    pieces["controller_step_no_learning"] = timed(ctl_step(False), {"agent": agent, "acc": zb})
    pieces["learn_actor_critic_update"] = timed(actor_critic, {"agent": agent})
    for w in ("resource", "hebbian", "kohonen", "insert_error_driven", "insert_distance_driven"):
        pieces[f"learn_{w}"] = timed(net_piece(w), {"net": agent.net})
    pieces["orient_where_trial_end_rate"] = timed(orient(mask_real), sim_s)
    pieces["orient_where_every_robot"] = timed(orient(jnp.ones((batch,), bool)), sim_s)
    pieces["trial_metrics"] = timed(
        metrics,
        {
            "acc": carry["acc"],
            "buffer": carry["buffer"],
            "trial": carry["trial"],
            "readings": obs,
            "active": agent.net.active,
        },
    )
    full = pieces["full_step"]["us_per_step"]
    for v in pieces.values():
        v["fraction_of_full_step"] = v["us_per_step"] / full
    main_parts = (
        "keys",
        "sim_step_core",
        "controller_step_learning",
        "orient_where_trial_end_rate",
        "trial_metrics",
    )
    learning = (
        pieces["controller_step_learning"]["us_per_step"]
        - pieces["controller_step_no_learning"]["us_per_step"]
    )
    return {
        "batch": batch,
        "iterations_per_scan": k_steps,
        "repeats": repeats,
        "warmup_steps": warm_steps,
        "trial_end_rate": trial_rate,
        "robots_oriented_per_step_in_realistic_mask": n_mask,
        "pieces": pieces,
        "sum_of_main_pieces_us": sum(pieces[k]["us_per_step"] for k in main_parts),
        "main_pieces": list(main_parts),
        "learning_updates_us_estimate": learning,
        "learning_updates_fraction_estimate": learning / full,
    }
