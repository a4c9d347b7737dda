"""DCS demonstration: supervised regression, a vmapped learning-rate batch, and topology
learning — the library's probes, with results and plots.

    python -m experiments.dcs_demo --out runs/demo

Writes ``results.json`` (RMSE, units, grid baseline, topology figures, timings, versions),
``supervised.png``, ``lr_batch.png``, ``topology.png`` and ``rules.txt`` (the trained
regression network read as fuzzy rules).
"""

from __future__ import annotations

import argparse
import json
import platform
import shutil
import sys
import time
from pathlib import Path

import numpy as np


def parse_args(argv=None):
    ap = argparse.ArgumentParser(
        prog="python -m experiments.dcs_demo",
        description="Dynamic cell structures on probe problems with known answers.",
    )
    ap.add_argument("--out", type=Path, default=Path("runs/demo"), help="results directory")
    ap.add_argument(
        "--overwrite", action="store_true", help="replace an existing results directory"
    )
    ap.add_argument("--n-max", type=int, default=40, help="capacity of the regression DCS")
    ap.add_argument("--samples", type=int, default=60_000, help="on-line samples per phase")
    ap.add_argument("--seed", type=int, default=0, help="data seed")
    ap.add_argument("--debug", action="store_true", help="show tracebacks")
    return ap.parse_args(argv)


def log(msg: str) -> None:
    print(msg, flush=True)


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        return run(args)
    except Exception as exc:  # one readable line for users, the traceback with --debug
        from dcsjax.validation import ConfigError

        if args.debug or not isinstance(exc, ConfigError | FileExistsError):
            raise
        print(f"error: {exc}", file=sys.stderr)
        return 2


def run(args) -> int:
    from dcsjax.validation import ConfigError, check_int

    check_int("--n-max", args.n_max, lo=2, hi=10_000)
    check_int("--samples", args.samples, lo=100, hi=100_000_000)
    out: Path = args.out
    if out.exists() and any(out.iterdir()) and not args.overwrite:
        raise FileExistsError(f"{out} exists and is not empty: pass --overwrite or another --out")
    tmp = out.with_name(out.name + ".partial")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    try:
        import jax

        results = _demo(args, tmp)
        results["versions"] = {
            "dcsjax": __import__("dcsjax").__version__,
            "jax": jax.__version__,
            "python": platform.python_version(),
            "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
            "devices": [str(d) for d in jax.devices()],
        }
        (tmp / "results.json").write_text(json.dumps(results, indent=2))
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if out.exists():
        if not args.overwrite:
            raise ConfigError(f"{out} appeared while running; results left in {tmp}")
        shutil.rmtree(out)
    tmp.rename(out)
    log(f"results written to {out}/")
    return 0


def _demo(args, out: Path) -> dict:
    import jax
    import jax.numpy as jnp

    from dcsjax import broadcast, fuzzy, probes, topology

    res: dict = {}
    # ---- 1. supervised regression of the bump function -------------------------------------
    log(f"[1/3] supervised DCS on the bump function (n_max={args.n_max}) ...")
    learner, grow, tune = probes.supervised_probe_setup(n_max=args.n_max)
    fit = jax.jit(learner.fit)
    rng_x = probes.uniform_square(2 * args.samples, seed=args.seed)
    ys = probes.bump_function(rng_x)[:, None].astype(np.float32)
    t0 = time.perf_counter()
    s, e1 = fit(learner.init(), rng_x[: args.samples], ys[: args.samples], grow)
    jax.block_until_ready(e1)
    t1 = time.perf_counter()
    s, e2 = fit(s, rng_x[args.samples :], ys[args.samples :], tune)
    jax.block_until_ready(e2)
    t2 = time.perf_counter()
    xt = probes.uniform_square(4000, seed=args.seed + 999)
    pred = np.asarray(learner.predict(s, jnp.asarray(xt), tune))[:, 0]
    rmse = float(np.sqrt(np.mean((pred - probes.bump_function(xt)) ** 2)))
    units = int(s.net.n_units)
    grid = {k * k: probes.rbf_grid_rmse(k) for k in range(4, 21)}
    need = min((n for n, r in grid.items() if r <= rmse), default=None)
    log(
        f"      RMSE {rmse:.4f} with {units} units; an optimal normalized-RBF grid needs "
        f"{need} units for that RMSE  ({t1 - t0:.1f} s grow incl. compile, "
        f"{t2 - t1:.1f} s tune, no recompilation: cache size {fit._cache_size()})"
    )
    res["supervised"] = {
        "function": "0.3*x1*x2 + exp(-|x-(0.7,0.3)|^2/0.003) on [0,1]^2",
        "rmse": rmse,
        "units": units,
        "grid_units_for_same_rmse": need,
        "grid_rmse_by_units": grid,
        "seconds_grow_incl_compile": t1 - t0,
        "seconds_tune": t2 - t1,
        "samples_per_phase": args.samples,
    }
    table = fuzzy.export_rules(s.net)
    (out / "rules.txt").write_text(table.to_text(input_names=["x1", "x2"], digits=3) + "\n")
    (out / "rules.json").write_text(table.to_json())

    # ---- 2. a vmapped batch of learning rates -----------------------------------------------
    lrs = [0.02, 0.05, 0.1, 0.2, 0.5, 1.0]
    log(f"[2/3] {len(lrs)} networks with learning rates {lrs} in one vmapped program")
    lrs = np.asarray(lrs, np.float32)
    batch = broadcast(grow, len(lrs)).replace(learning_rate=jnp.asarray(lrs))
    init = broadcast(learner.init(), len(lrs))
    vfit = jax.jit(jax.vmap(learner.fit, in_axes=(0, None, None, 0)))
    n_b = min(args.samples, 20_000)
    t0 = time.perf_counter()
    bs, be = vfit(init, rng_x[:n_b], ys[:n_b], batch)
    jax.block_until_ready(be)
    t_b = time.perf_counter() - t0
    curves = np.asarray(be).reshape(len(lrs), -1, 500).mean(-1)
    bpred = np.asarray(jax.vmap(lambda st, p: learner.predict(st, jnp.asarray(xt), p))(bs, batch))[
        ..., 0
    ]
    brmse = np.sqrt(np.mean((bpred - probes.bump_function(xt)) ** 2, axis=1))
    for lr, r, u in zip(lrs, brmse, np.asarray(bs.net.n_units)):
        log(f"      lr={lr:<5g} RMSE {r:.4f}  units {u}")
    res["lr_batch"] = {
        "learning_rates": [float(f"{v:g}") for v in lrs],
        "rmse": brmse.tolist(),
        "units": np.asarray(bs.net.n_units).tolist(),
        "samples": n_b,
        "seconds_incl_compile": t_b,
    }

    # ---- 3. topology: the three squares --------------------------------------------------------
    log("[3/3] unsupervised DCS on three squares (two joined by a line) ...")
    vq, vparams = probes.vq_probe_setup(n_max=60)
    t0 = time.perf_counter()
    vs, qe = jax.jit(vq.fit)(vq.init(), probes.three_squares(60_000, seed=args.seed), vparams)
    jax.block_until_ready(qe)
    t_v = time.perf_counter() - t0
    dense = probes.three_squares(100_000, seed=args.seed + 1)
    rep = topology.compare(vs.net, dense)
    log(f"      {rep}  ({t_v:.1f} s incl. compile)")
    res["topology"] = {**rep._asdict(), "manifold": "three_squares", "expected_components": 2}

    _plots(out, learner, s, tune, xt, e1, e2, lrs, curves, vs, dense, rep)
    log("      plots: supervised.png, lr_batch.png, topology.png; rules: rules.txt")
    return res


def _draw_net(ax, state, **kw):
    from dcsjax import topology

    c = np.asarray(state.centers)
    for i, j in topology.undirected_edges(state):
        ax.plot(c[[i, j], 0], c[[i, j], 1], "-", color="k", lw=0.8, alpha=0.7)
    a = np.asarray(state.active)
    ax.plot(c[a, 0], c[a, 1], "o", ms=4, mfc="tab:red", mec="k", **kw)


def _plots(out, learner, s, params, xt, e1, e2, lrs, curves, vs, dense, rep):
    import jax.numpy as jnp
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dcsjax import probes

    g = np.stack(np.meshgrid(np.linspace(0, 1, 120), np.linspace(0, 1, 120)), -1).reshape(-1, 2)
    truth = probes.bump_function(g).reshape(120, 120)
    fit = np.asarray(learner.predict(s, jnp.asarray(g, jnp.float32), params))[:, 0]
    fit = fit.reshape(120, 120)
    fig, ax = plt.subplots(1, 4, figsize=(18, 4.2), layout="constrained")
    for a, img, title in [(ax[0], truth, "target"), (ax[1], fit, "DCS output")]:
        m = a.imshow(img, origin="lower", extent=(0, 1, 0, 1), vmin=-0.05, vmax=1.3)
        a.set_title(title)
    fig.colorbar(m, ax=ax[:2], shrink=0.8)
    ax[2].imshow(np.abs(fit - truth), origin="lower", extent=(0, 1, 0, 1), cmap="magma")
    _draw_net(ax[2], s.net)
    ax[2].set_title(f"|error| and units ({int(s.net.n_units)})")
    err = np.concatenate([np.asarray(e1), np.asarray(e2)])
    w = 500
    ax[3].semilogy(np.arange(len(err) // w) * w, err[: len(err) // w * w].reshape(-1, w).mean(1))
    ax[3].axvline(len(e1), color="gray", ls="--", lw=1)
    ax[3].set_xlabel("on-line sample")
    ax[3].set_ylabel("squared error (500-sample mean)")
    ax[3].set_title("learning curve (grow | tune)")
    fig.savefig(out / "supervised.png", dpi=110, bbox_inches="tight")
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 4))
    for lr, c in zip(lrs, curves):
        ax.semilogy(np.arange(len(c)) * 500, c, label=f"lr={lr:g}")
    ax.set_xlabel("on-line sample")
    ax.set_ylabel("squared error (500-sample mean)")
    ax.set_title("one vmapped program, six learning rates")
    ax.legend()
    fig.savefig(out / "lr_batch.png", dpi=110, bbox_inches="tight")
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(5.5, 5.5))
    ax.plot(dense[:20000, 0], dense[:20000, 1], ",", color="tab:blue", alpha=0.4)
    _draw_net(ax, vs.net)
    ax.set_aspect("equal")
    ax.set_title(
        f"learned topology: precision {rep.precision:.2f}, recall {rep.recall:.2f},\n"
        f"{rep.components} components (manifold: 2)"
    )
    fig.savefig(out / "topology.png", dpi=110, bbox_inches="tight")
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
