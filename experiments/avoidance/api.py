"""Training and evaluation from Python.

    from experiments.avoidance import train, evaluate, load, load_agent

    ds = train(seeds=8, trials=300)                   # an xarray.Dataset, nothing on disk
    ds = train({"reinforce": {"beta_mu": 3e-4}}, seeds=8, out="runs/x")  # and a directory
    ev = evaluate("runs/x", episodes_steps=1500)      # the trained controllers, frozen
    agent = load_agent("runs/x", seed=0)

:func:`train` is what ``python -m experiments.avoidance`` runs; the command line adds only
argument parsing, Ctrl-C handling and printing.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

import jax
import numpy as np

from dcsjax import results as R
from experiments.avoidance import driver, streams
from experiments.avoidance.config import (
    DEFAULTS,
    resolve_config,
    static_of,
    update_config,
    with_defaults,
)
from experiments.avoidance.datasets import explain, load_agents
from experiments.avoidance.outdir import claim
from experiments.avoidance.program import EVAL_VARS
from experiments.avoidance.setup import resolve
from experiments.avoidance.summary import provenance, summarize, write_results


def make_config(config: dict | str | Path | None = None, **settings) -> dict:
    """A validated configuration: the defaults, updated by ``config`` (a dict of sections
    and/or bare keys, or a JSON file) and then by keyword ``settings`` (bare keys such as
    ``seeds=8``, ``beta_mu=3e-4``, or ``section__key=value``)."""
    if isinstance(config, str | Path):
        return resolve_config(config, **settings)
    base = copy.deepcopy(DEFAULTS)
    if config is not None:
        update_config(base, config)
    return resolve_config(base=base, **settings)


def train(
    config: dict | str | Path | None = None,
    out: str | Path | None = None,
    *,
    resume: bool = False,
    overwrite: bool = False,
    plots: bool = True,
    log=None,
    handle_sigint: bool = False,
    return_agents: bool = False,
    argv: list[str] | None = None,
    stop_after_chunks: int | None = None,
    **settings,
):
    """Train every seed of ``config`` (see :func:`make_config`) and return the results dataset.

    ``out``: a results directory (optional). With it, training checkpoints after every chunk,
    can be resumed (``resume=True``, same configuration) and writes ``config.json``,
    ``results.npz/json``, ``summary.json``, ``plots/`` (unless ``plots=False``) and
    ``rules_seed0.txt``; a non-empty directory is refused unless ``overwrite``, and a directory
    another process is writing is always refused. Without it nothing touches the disk.

    ``log``: a function taking one progress line per chunk (default: print; ``False``: quiet).
    ``handle_sigint``: turn Ctrl-C into "finish the chunk, checkpoint, stop" (the command line
    does; off by default, so a notebook's interrupt works as usual). ``stop_after_chunks``:
    stop (raising :class:`driver.Stop`) after that many chunks, leaving a checkpoint to resume
    (for tests of resuming). ``return_agents``: also
    return the trained controllers (an ``AgentState`` with a leading seed axis), for
    :func:`evaluate`. ``ds.attrs["summary"]`` holds the JSON summary.
    """
    cfg = make_config(config, **settings)
    say = (lambda m: None) if log is False else (log or (lambda m: print(m, flush=True)))
    with claim(out, resume, overwrite, {"config": cfg}) as odir:
        prov = provenance(argv if argv is not None else [])
        record = {"config": cfg, "provenance": prov}
        if odir is not None and not resume:
            R.atomic_write_text(odir / "config.json", json.dumps(record, indent=1))
        elif odir is not None and (odir / "config.json").exists():
            # resumed: the starting process's provenance, as A.load(out) will give it
            record = {**json.loads((odir / "config.json").read_text()), "config": cfg}
        st = static_of(cfg)
        say(
            f"training {st.n_seeds} seeds x {st.trials} trials ({cfg['sim']['sonar']} sonar) in "
            f"one vmapped program; chunks of {st.chunk_steps} steps"
            + (f"; results in {odir}/" if odir is not None else "")
        )
        run = driver.run(
            cfg,
            resolve(cfg, odir),
            resume=resume,
            log=say,
            stop_after_chunks=stop_after_chunks,
            handle_sigint=handle_sigint,
        )
        arrays, meta, summary = summarize(cfg, run)
        write_results(odir, arrays, meta, summary, prov)
        if odir is not None:
            if plots:
                from experiments.avoidance.figures import write_run_plots

                write_run_plots(odir, cfg, arrays, run, log=say)
            R.atomic_write_text(odir / "rules_seed0.txt", explain(odir, 0) + "\n")
    ds = R.to_dataset(arrays, meta, record)
    return (ds, run["carry"]["agent"]) if return_agents else ds


def load(path):
    """The results dataset of a run or sweep directory (see :func:`experiments.avoidance.
    results.load`)."""
    from experiments.avoidance.datasets import load as _load

    return _load(path)


def evaluate(
    source,
    config: dict | None = None,
    *,
    steps: int | None = None,
    world: str = "test",
    root_seed: int = 0,
):
    """Evaluate trained controllers with learning frozen, each seed from the world's start.

    ``source``: a run directory (its checkpoint's controllers and its configuration), or an
    ``AgentState`` with a leading seed axis (from ``train(..., return_agents=True)``) together
    with its ``config``. ``steps``: controller steps per seed (default ``run.eval_steps``);
    ``world``: ``"test"`` or ``"train"``; ``root_seed``: the runs' keys the evaluation's
    episodes derive from (episode ``(0, 0)`` of each run's ``reeval`` stream).
    Returns an :class:`xarray.Dataset` over ``seed`` of :data:`EVAL_VARS` (speed in m/s,
    collisions, distance in m, collisions per 100 m, whether the criterion is met).
    """
    import xarray as xr

    from dcsjax.validation import ConfigError, check_choice, check_int

    if isinstance(source, str | Path):
        cfg, agents = load_agents(source)
    else:
        if config is None:
            raise ConfigError("evaluate(agents, config): the agents' configuration is needed")
        cfg, agents = make_config(config), source
    check_choice("evaluate: world", world, ["test", "train"])
    n_steps = check_int(
        "evaluate: steps", cfg["run"]["eval_steps"] if steps is None else steps, lo=1
    )
    n = int(np.asarray(agents.step).shape[0])
    cfg = update_config(copy.deepcopy(cfg), {"run": {"root_seed": root_seed}})
    s = resolve(cfg, n_devices=1, n_seeds=n, eval_steps=n_steps)
    params = s.params
    if world == "train":
        params = dict(params, sim_test=params["sim_train"])
    keys = streams.episode_keys(s.keys("reeval"), 0, 1)[:, 0]
    tot = s.program.evaluate({"agent": jax.device_put(agents)}, keys, params)
    return xr.Dataset(
        {k: (("seed",), np.asarray(tot[k])) for k in EVAL_VARS},
        coords={"seed": np.arange(n)},
        attrs={"world": world, "steps": n_steps, "config": json.dumps(cfg)},
    )


def evaluate_initial(config: dict | str | Path | None = None, **settings):
    """The final evaluation of the controllers the seeds *start* from, before any learning.

    The same protocol as the end of :func:`train` (``evaluation.episodes`` episodes per seed
    from fixed poses, every condition of the final evaluation: test and training world, mean
    and sampled actions, the wanderer), applied to the initial agents of ``config`` (eq. 16's
    rule, a rules file or the pre-trained network: ``controller.init``). With the same
    ``run.root_seed`` and seeds, each seed's episodes use the keys its trained controller is
    evaluated with, so ``evaluate_initial(cfg)`` vs ``train(cfg)`` says whether learning
    improved on the prior or forgot it. Returns an :class:`xarray.Dataset` of the final
    evaluation's variables of the results (``final_speed``, ``final_collisions_per_100m`` and
    their ``_ci``, ``final_meets``, ``final_episode_*``, ``learned_at_end``; dims ``seed,
    condition[, episode | bound]``) and their summary (``attrs["summary"]``).
    """
    import xarray as xr

    from experiments.avoidance.evaluation import run_final_evaluation
    from experiments.avoidance.summary import FINAL_COORDS, final_arrays

    cfg = make_config(config, **settings)
    s = resolve(cfg, n_devices=1)
    carry = s.program.init(s.run_keys, s.params)
    totals = run_final_evaluation(s.program, carry["agent"], s.params, s.run_keys, cfg)
    # the results' own variables of the final evaluation (final_*, learned_at_end)
    arrays, dims, summary = {}, {}, {}
    run = {"final": jax.tree.map(np.asarray, totals), "params": s.params}
    final_arrays(run, cfg, arrays, dims, summary)
    coords = {c: arrays.pop(c) for c in FINAL_COORDS}
    return xr.Dataset(
        {k: (dims[k], v) for k, v in arrays.items()},
        coords={"seed": np.arange(s.n_real), **coords},
        attrs={"config": json.dumps(cfg), "summary": json.dumps(summary)},
    )


def train_or_load(out, config: dict | str | Path | None = None, **settings):
    """The results of ``config`` in ``out``: loaded when ``out`` holds a finished run of exactly
    this configuration, trained there otherwise (resumed from its checkpoint when one is
    there). For notebooks that should reuse a long run. A finished run of another
    configuration is refused, naming what differs."""
    from dcsjax.validation import ConfigError
    from experiments.avoidance.outdir import config_diff

    cfg = make_config(config, **settings)
    out = Path(out)
    if (out / "results.npz").exists():
        ds = load(out)
        diff = config_diff(cfg, with_defaults(json.loads(ds.attrs["config"])), "config")
        if diff:
            raise ConfigError(f"{out} holds a run of another configuration ({', '.join(diff)})")
        return ds
    resume = any(out.glob("checkpoint*.json"))
    return train(cfg, out, resume=resume, plots=False, log=False)
