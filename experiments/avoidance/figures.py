"""The figures of a run (written by the command line, or by ``train(..., out=dir)``)."""

from __future__ import annotations

from pathlib import Path

import jax
import numpy as np

from dcsjax.stats import moving_average, quantile_band
from experiments.avoidance import streams
from experiments.avoidance.build import load_worlds
from sim import render


def write_run_plots(out: Path, cfg: dict, arrays: dict, run: dict, log=print) -> None:
    """The run's figures in ``out/plots/``: Fig. 6 analogues (TD error, reinforcement), units
    and collisions, trials to criterion, Fig. 5 analogues (seed 0's trajectories)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pdir = out / "plots"
    pdir.mkdir(exist_ok=True)
    trials = arrays["trial"]
    n = arrays["seed"].size
    show = list(range(min(3, n)))

    # Fig. 6 analogues
    fig, axes = plt.subplots(1, 2, figsize=(12, 4), layout="constrained")
    for ax, var, title in [
        (axes[0], "td_error", "TD error² (100-trial average)"),
        (axes[1], "reinforcement", "reinforcement per trial (100-trial average)"),
    ]:
        ma = moving_average(arrays[var], 100, axis=1)
        q = quantile_band(ma, (0.25, 0.5, 0.75), axis=0)
        ax.fill_between(trials, q[0], q[2], alpha=0.3, label="inter-quartile band over seeds")
        ax.plot(trials, q[1], lw=2, label=f"median of {n} seeds")
        for s in show:
            ax.plot(trials, ma[s], lw=0.7, alpha=0.8, label=f"seed {s}")
        ax.set_xlabel("trial")
        ax.set_title(title)
        if var == "td_error":
            ax.set_yscale("log")
        ax.legend(fontsize=7)
    fig.savefig(pdir / "fig6_td_error_reinforcement.png", dpi=110)
    plt.close(fig)

    # units and collisions over trials
    fig, axes = plt.subplots(1, 2, figsize=(12, 4), layout="constrained")
    for ax, var, title in [
        (axes[0], "units", "DCS units (rules)"),
        (axes[1], "collided", "collision rate (100-trial average)"),
    ]:
        v = moving_average(arrays[var], 100, axis=1) if var == "collided" else arrays[var]
        q = quantile_band(v, (0.1, 0.5, 0.9), axis=0)
        ax.fill_between(trials, q[0], q[2], alpha=0.3, label="10-90 % over seeds")
        ax.plot(trials, q[1], lw=2, label="median")
        ax.set_xlabel("trial")
        ax.set_title(title)
        ax.legend(fontsize=7)
    fig.savefig(pdir / "units_and_collisions.png", dpi=110)
    plt.close(fig)

    # trials to criterion
    ttc = arrays["trials_to_criterion"]
    fig, ax = plt.subplots(figsize=(6, 4), layout="constrained")
    ok = ttc[ttc >= 0]
    if ok.size:
        xs = np.sort(ok)
        ax.step(xs, np.arange(1, xs.size + 1) / n, where="post")
    ax.set_xlim(0, cfg["run"]["trials"])
    ax.set_ylim(0, 1)
    ax.set_xlabel("training trials")
    ax.set_ylabel("fraction of seeds that met the criterion")
    ax.set_title(f"trials to criterion ({ok.size} of {n} seeds met it)")
    fig.savefig(pdir / "trials_to_criterion.png", dpi=110)
    plt.close(fig)

    # Fig. 5 analogues: seed 0 at the start of training / after training in the test world
    prog, params = run["prog"], run["params"]
    traj = streams.stream(run["skeys"][:1], "trajectory")
    k_start, k_end = (streams.episode_keys(traj, i, 1)[0, 0] for i in (0, 1))
    agent0 = jax.tree.map(
        lambda x: x[0], jax.jit(prog.init_runs)(run["skeys"][:1], params)["agent"]
    )
    trained = jax.tree.map(lambda x: np.asarray(x)[0], run["carry"]["agent"])
    trained = trained.replace(prev_valid=np.zeros((), bool))
    p0, c0 = prog.trajectory(agent0, params, "sim_train", k_start, 600, True)
    p1, c1 = prog.trajectory(trained, params, "sim_test", k_end, 600, False)
    train_w, test_w = load_worlds(cfg)
    fig, axes = plt.subplots(1, 2, figsize=(11, 5.5), layout="constrained")
    for ax, w, p, col, title in [
        (axes[0], train_w, p0, c0, "start of training (training world)"),
        (axes[1], test_w, p1, c1, "after training (test world, learning frozen)"),
    ]:
        render.plot_world(ax, w)
        render.plot_trajectory(ax, p, col)
        ax.plot(
            [], [], "x", color="tab:red", label=f"robot centre at a collision ({int(col.sum())})"
        )
        ax.set_title(f"{title}: 60 s")
        ax.legend(fontsize=7, loc="upper right")
    fig.savefig(pdir / "fig5_trajectories.png", dpi=110)
    plt.close(fig)
    if "final_speed" in arrays:
        fig, axes = plt.subplots(1, 2, figsize=(11, 4.5), layout="constrained", sharey=True)
        for ax, cond in zip(axes, ("test_mean", "test_sample")):
            final_joint(ax, arrays, cfg, cond)
        fig.savefig(pdir / "final_speed_vs_collisions.png", dpi=110)
        plt.close(fig)
    log(f"plots written to {pdir}/")


def final_joint(ax, arrays: dict, cfg: dict, condition: str = "test_mean"):
    """The final evaluation's joint distribution over seeds: mean speed against collisions per
    100 m (95 % bootstrap intervals over episodes), the criterion's corner shaded, the
    hand-coded wanderer's episodes in the same world as a reference."""
    names = list(arrays["condition"])
    j = names.index(condition)
    world = condition.split("_")[0]
    w = names.index(f"wanderer_{world}")
    sp, c100 = arrays["final_speed"][:, j], arrays["final_collisions_per_100m"][:, j]
    sci, cci = arrays["final_speed_ci"][:, j], arrays["final_collisions_per_100m_ci"][:, j]
    crit = cfg["criterion"]
    ymax = max(float(np.max(cci[:, 1])), float(np.max(arrays["final_collisions_per_100m"][:, w])))
    ax.fill_between(
        [crit["speed"], max(0.6, float(np.max(sci[:, 1])))],
        0,
        crit["collisions_per_100m"],
        color="tab:green",
        alpha=0.12,
        label="criterion met",
    )
    ax.errorbar(
        sp,
        c100,
        xerr=np.abs(sci.T - sp),
        yerr=np.abs(cci.T - c100),
        fmt="o",
        ms=3,
        lw=0.6,
        alpha=0.7,
        label=f"controller, one point per seed (n={sp.size})",
    )
    ax.plot(
        arrays["final_speed"][:, w],
        arrays["final_collisions_per_100m"][:, w],
        "x",
        color="0.4",
        label="hand-coded wanderer",
    )
    ax.set_ylim(0, 1.05 * ymax + 1)
    ax.set_xlabel("mean speed (m/s)")
    ax.set_ylabel("collisions per 100 m")
    k = arrays["episode"].size
    ax.set_title(f"{condition.replace('_', ', ')} action: {k} episodes per seed")
    ax.legend(fontsize=7)
    return ax
