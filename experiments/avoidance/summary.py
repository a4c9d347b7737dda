"""What a run's results say: the arrays of the results dataset, the JSON summary, provenance.

**"Learned"** (our criterion **[decision]**): at an evaluation in the test world, with learning
frozen, the robot drives with a mean forward speed of at least ``criterion.speed`` m/s *and* at
most ``criterion.collisions_per_100m`` collisions per 100 m travelled. Standing still and
spinning in place move (almost) no distance, so they fail the speed term; driving into walls
fails the collision term. ``trials_to_criterion`` is the training-trial count at the first
evaluation that meets it; ``learned`` is whether the run's *final* evaluation meets it.

[decision] A run's evaluations end with the first one after it completed its trials; the later
ones (made while other runs of the batch finish) are dropped (NaN, -1, False), so a run's
results do not depend on which runs share its batch. Its controller is frozen by then. The
progress line of the driver counts with the same rule (:func:`criterion_counts`).
"""

from __future__ import annotations

import json
import platform
import subprocess
from pathlib import Path

import jax
import numpy as np

from dcsjax import results as R
from dcsjax.results import pad_last_axis
from dcsjax.stats import lasting_start, wilson_interval
from experiments.avoidance.program import EVAL_VARS, TRIAL_VARS

VAR_ATTRS = {
    "collided": {"description": "trial ended by a collision (1) or the time limit (0)"},
    "steps": {"description": "controller steps in the trial"},
    "reinforcement": {"description": "summed reinforcement r(t) (eqs. 17-18, -100 at collision)"},
    "td_error": {"description": "mean squared TD error over the trial"},
    "units": {"description": "DCS units at the end of the trial"},
    "distance": {"description": "distance travelled in the trial (m)", "units": "m"},
    "speed": {"description": "mean commanded forward velocity executed (m/s)", "units": "m/s"},
    "sigma_v": {"description": "mean certainty sigma of the forward velocity"},
    "sigma_w": {"description": "mean certainty sigma of the turn rate"},
    "max_trapped_run": {"description": "longest run of consecutive trials of <= 2 steps"},
    "final_speed": {
        "description": "final evaluation: mean speed over the K episodes",
        "units": "m/s",
    },
    "final_collisions_per_100m": {"description": "final evaluation: collisions per 100 m"},
    "final_meets": {"description": "final evaluation: the criterion is met (pooled episodes)"},
    "learned_at_end": {"description": "final evaluation, test world, mean action: criterion met"},
    "check_meets": {"description": "periodic check (mean action, test world): criterion met"},
    "trials_to_first_check": {"description": "trials at the first check that met the criterion"},
    "trials_to_lasting_check": {
        "description": "trials at the first check from which every later check met it"
    },
    "stopped_early": {"description": "learning stopped at a check (criterion.early_stop)"},
    "prior_network": {
        "description": "pre-trained network the seed started from (controller.pretrain_networks)"
    },
}
FINAL_COORDS = ("condition", "episode", "bound")
# a seed is trapped after a run of >= TRAPPED_RUN trials of <= 2 steps in a row (trapped_runs);
# the summary, the report and the compare table count the same [decision]
TRAPPED_RUN = 20
# [decision] a lasting pass: the last LASTING_CHECKS (or more) periodic checks of a seed all meet
# the criterion. One passing last check is too little: a check of a few episodes is a noisy
# verdict (two disjoint sets of K episodes agree on a seed 65 % of the time at K = 1 and 82 % at
# K = 16; evaluation.episodes in config.py). The report's --lasting-checks changes it.
LASTING_CHECKS = 3


def final_arrays(run: dict, cfg: dict, arrays: dict, dims: dict, summary: dict) -> None:
    """The final evaluation's variables (dims ``seed, condition[, episode | bound]``) and its
    summary: per condition the fraction meeting the criterion with its Wilson interval and the
    medians over seeds; the headline ``fraction_learned_at_end``."""
    from experiments.avoidance.evaluation import CONDITIONS, HEADLINE, metrics

    fin = run["final"]
    names = list(CONDITIONS)
    p = run["params"]
    m = metrics(fin, p["sim_test"].dt, p["criterion"])
    arrays["condition"] = np.array(names)
    arrays["episode"] = np.arange(fin[names[0]]["distance"].shape[1])
    arrays["bound"] = np.array(["lo", "hi"])
    for c in FINAL_COORDS:
        dims[c] = [c]
    for k in ("distance", "collisions"):
        arrays[f"final_episode_{k}"] = np.stack([fin[c][k] for c in names], 1).astype(np.float32)
        dims[f"final_episode_{k}"] = ["seed", "condition", "episode"]
    for k, v in m.items():
        arrays[f"final_{k}"] = v
        dims[f"final_{k}"] = ["seed", "condition"] + (["bound"] if k.endswith("_ci") else [])
    h = names.index(HEADLINE)
    arrays["learned_at_end"] = m["meets"][:, h]
    dims["learned_at_end"] = ["seed"]
    n = m["meets"].shape[0]
    rows = {}
    for j, c in enumerate(names):
        k_met = int(m["meets"][:, j].sum())
        q = lambda x: np.percentile(x, [25, 50, 75]).tolist()  # noqa: E731
        rows[c] = {
            "fraction_meeting": k_met / n,
            "fraction_meeting_wilson95": list(wilson_interval(k_met, n)),
            "speed_quartiles": q(m["speed"][:, j]),
            "collisions_per_100m_quartiles": q(m["collisions_per_100m"][:, j]),
        }
    k_end = int(arrays["learned_at_end"].sum())
    summary["fraction_learned_at_end"] = k_end / n
    summary["fraction_learned_at_end_wilson95"] = list(wilson_interval(k_end, n))
    summary["final_evaluation"] = {
        "episodes": int(arrays["episode"].size),
        "steps_per_episode": cfg["run"]["eval_steps"],
        "conditions": rows,
        "seconds": run.get("final_seconds"),
    }


def check_table(
    evals: list[dict], at: np.ndarray, keep: np.ndarray, start: dict | None = None
) -> dict[str, np.ndarray]:
    """The periodic checks among ``evals`` per run (``at``, ``keep``: :func:`eval_table`):
    ``check_trials`` (-1 where the run had finished its trials before that check),
    ``check_speed``, ``check_collisions_per_100m`` and ``check_meets`` (NaN / False there),
    each ``(run, check)``. ``start``: the check at trial 0 (``evaluation.check_at_start``), the
    first column when given."""
    cols = [i for i, e in enumerate(evals) if "check" in e]
    n = at.shape[0]
    kept = keep[:, cols]
    out = {"check_trials": np.where(kept, at[:, cols], -1)}
    for k in ("speed", "collisions_per_100m", "meets"):
        x = np.array([evals[i]["check"][k] for i in cols]).T.reshape(n, len(cols))
        out[f"check_{k}"] = np.where(kept, x, pad_last_axis(x[:, :0], 1))
    if start is not None:
        first = {"check_trials": np.zeros((n, 1), np.int64)}
        for k in ("speed", "collisions_per_100m", "meets"):
            first[f"check_{k}"] = np.asarray(start[k]).reshape(n, 1)
        out = {k: np.concatenate([first[k], v.astype(first[k].dtype)], 1) for k, v in out.items()}
    return out


def _check_arrays(c, evals, at, keep, arrays: dict, dims: dict, summary: dict, start=None) -> None:
    """The periodic checks (``evaluation.check_episodes``; dims ``seed, check``; ``start``: the
    check at trial 0 or None) and early stopping: per seed the trial count at the first check
    that met the criterion, at the first check from which every later one met it (a lasting
    policy), and whether it stopped early."""
    arrays.update(check_table(evals, at, keep, start))
    n, n_checks = arrays["check_trials"].shape
    kept = arrays["check_trials"] >= 0  # -1 marks a check after the run had finished
    arrays["check"] = np.arange(n_checks)
    dims["check"] = ["check"]
    meets = arrays["check_meets"].astype(bool)
    idx = np.arange(n)
    # a lasting pass: the last LASTING_CHECKS or more kept checks all meet the criterion
    starts = {
        "first": first_true(meets),
        "lasting": lasting_start(meets, kept, LASTING_CHECKS),
    }
    for name, j in starts.items():
        arrays[f"trials_to_{name}_check"] = np.where(j >= 0, arrays["check_trials"][idx, j], -1)
    stopped = np.asarray(c["frozen"], bool) if "frozen" in c else np.zeros(n, bool)
    arrays["stopped_early"] = stopped
    for k in ("check_trials", "check_speed", "check_collisions_per_100m", "check_meets"):
        dims[k] = ["seed", "check"]
    for k in ("trials_to_first_check", "trials_to_lasting_check", "stopped_early"):
        dims[k] = ["seed"]

    k_stop = int(stopped.sum())
    summary["checks"] = {
        "number": n_checks,
        "fraction_met_at_a_check": float((arrays["trials_to_first_check"] >= 0).mean()),
        "trials_to_first_check_quartiles": reached_quartiles(arrays["trials_to_first_check"]),
        "lasting_checks": LASTING_CHECKS,
        "fraction_lasting": float((arrays["trials_to_lasting_check"] >= 0).mean()),
        "trials_to_lasting_check_quartiles": reached_quartiles(arrays["trials_to_lasting_check"]),
        "fraction_stopped_early": k_stop / n,
        "fraction_stopped_early_wilson95": list(wilson_interval(k_stop, n)),
    }


def first_true(mask: np.ndarray) -> np.ndarray:
    """Per run (rows of ``mask``), the index of its first true entry (e.g. its first check that
    met the criterion); -1 where none is."""
    mask = np.asarray(mask, bool)
    return np.where(mask.any(1), mask.argmax(1), -1)


def reached_quartiles(x) -> list[float] | None:
    """The quartiles of the runs' counts that were reached (``x >= 0``; -1 marks a run that
    never got there); None when none was."""
    x = np.asarray(x)
    x = x[x >= 0]
    return np.percentile(x, [25, 50, 75]).tolist() if x.size else None


def env_steps_done(steps: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Per run, the env steps (driving steps, the trial records' ``steps``) of the trials it
    had finished at each trial count of ``at`` (``(run, k)``; counts beyond the records are
    clipped). [decision] A DCS run's env steps at an evaluation count its finished trials: the
    trial in progress (at most ``run.max_trial_steps``) is not in them."""
    steps = np.clip(np.nan_to_num(np.asarray(steps, np.float64)), 0, None)
    before = np.concatenate([np.zeros((steps.shape[0], 1)), np.cumsum(steps, axis=1)], axis=1)
    at = np.clip(np.asarray(at), 0, steps.shape[1])
    return np.take_along_axis(before, at, axis=1)


def training_cost(c, evals, at, arrays: dict, summary: dict, start: bool = False) -> None:
    """What training costs the runs, as a baseline's summary gives it
    (:mod:`experiments.baselines`): ``summary["training"]`` with the throughput with learning
    (env steps per second over the chunks after the first, which compiles: their training time
    without the evaluations and checks, all runs of the program together), the learned
    parameters of one run's network at capacity (centers, lateral weights and output weights,
    ``controller.n_max`` units: [decision] every slot counts, as every seed fills its units),
    the bytes of one run's training state (agent, optimizer, traces, robot; without the trial
    records, counted apart as ``record_bytes_per_seed``); and ``seconds_to_first_check``, a list
    over the runs (the training time until the chunk of its first check that met the criterion;
    None where none did; 0 for a run whose check at trial 0, ``start``, met it). [decision] The
    times stay in the summary, out of the results arrays, so that a resumed run's arrays are
    the uninterrupted run's bit for bit. Nothing for a run from before its chunks were timed (no
    ``seconds`` in its evaluations)."""
    if not evals or any("seconds" not in e for e in evals):
        return
    n = int(np.asarray(c["trial"]).shape[0])
    seconds = np.array([e["seconds"] for e in evals], np.float64)
    done = env_steps_done(arrays["steps"], at).sum(axis=0)  # all runs, at each chunk's end
    timed = slice(1, None) if seconds.size > 1 else slice(None)
    steps_timed = done[-1] - (done[0] if seconds.size > 1 else 0.0)
    summary["training"] = {
        "env_steps_per_second": float(steps_timed / max(seconds[timed].sum(), 1e-9)),
        "seconds": float(seconds.sum()),
        **training_sizes(c, n),
    }
    if "trials_to_first_check" in arrays:
        cols = [i for i, e in enumerate(evals) if "check" in e]
        elapsed = np.cumsum(seconds)[cols]
        if start:  # the check at trial 0 comes before any chunk
            elapsed = np.concatenate([[0.0], elapsed])
        summary["training"]["seconds_to_first_check"] = [
            float(elapsed[j]) if j >= 0 else None for j in first_true(arrays["check_meets"])
        ]


def training_sizes(carry, n: int) -> dict:
    """Per run of a DCS carry of ``n`` runs: the learned parameters of its network at capacity
    (centers, lateral weights, output weights of all ``controller.n_max`` slots), the bytes of
    its training state without the trial records, and those of the records."""
    net = carry["agent"].net

    def total(tree, attr: str) -> float:
        return sum(getattr(np.asarray(x), attr) for x in jax.tree.leaves(tree)) / n

    state = {k: v for k, v in carry.items() if k != "buffer"}
    return {
        "parameters_per_seed": int(total((net.centers, net.lateral, net.outputs), "size")),
        "state_bytes_per_seed": total(state, "nbytes"),
        "record_bytes_per_seed": total(carry["buffer"], "nbytes"),
    }


def eval_table(evals: list[dict], n_seeds: int, trials: int):
    """``(eval_trials[seed, eval], keep[seed, eval], last[seed])``: the trial counts at each
    evaluation, which evaluations count for each run, and each run's last counted one."""
    n_e = len(evals)
    at = np.array([e["trials"] for e in evals], np.int64).T.reshape(n_seeds, n_e)
    finished = at >= trials
    last = np.where(finished.any(1), finished.argmax(1), n_e - 1)
    keep = np.arange(n_e)[None, :] <= last[:, None]
    return at, keep, last


def criterion_counts(evals: list[dict], trials: int) -> tuple[int, int]:
    """Seeds that meet the criterion at their last counted evaluation, and at any counted
    evaluation (the summary's ``fraction_learned`` and ``fraction_ever_met_criterion`` times
    the number of seeds)."""
    if not evals or "meets" not in evals[0]:
        return 0, 0
    n = len(evals[0]["trials"])
    _, keep, last = eval_table(evals, n, trials)
    meets = np.array([e["meets"] for e in evals], bool).T.reshape(n, len(evals)) & keep
    return int(meets[np.arange(n), last].sum()), int(meets.any(1).sum())


def summarize(cfg: dict, run: dict) -> tuple[dict, dict, dict]:
    """Arrays (with dims) for the results dataset, their description, and a JSON summary."""
    trials = cfg["run"]["trials"]
    c = run["carry"]
    evals = run["evals"]
    n = int(np.asarray(c["trial"]).shape[0])
    arrays: dict[str, np.ndarray] = {}
    dims: dict[str, list[str]] = {}
    for k in TRIAL_VARS:
        arrays[k] = np.asarray(c["buffer"][k], np.float32)
        dims[k] = ["seed", "trial"]
    arrays["seed"] = np.arange(n)
    arrays["trial"] = np.arange(trials)
    ev_keys = [k for k in EVAL_VARS if evals and k in evals[0]]
    n_e = len(evals)
    arrays["eval"] = np.arange(n_e)
    for k in ("seed", "trial", "eval"):
        dims[k] = [k]
    at, keep, last = eval_table(evals, n, trials)
    arrays["eval_trials"] = np.where(keep, at, -1)
    dims["eval_trials"] = ["seed", "eval"]
    for k in ev_keys:
        x = np.array([e[k] for e in evals]).T.reshape(n, n_e)
        missing = pad_last_axis(x[:, :0], 1)  # NaN / False for this dtype
        arrays[f"eval_{k}"] = np.where(keep, x, missing)
        dims[f"eval_{k}"] = ["seed", "eval"]
    meets = arrays.get("eval_meets", np.zeros((n, max(n_e, 1)), bool)).astype(bool)
    idx = np.arange(n)
    learned = meets[idx, last] if n_e else np.zeros(n, bool)
    first = first_true(meets)
    ttc = np.where(first >= 0, arrays["eval_trials"][idx, first], -1)
    agent = c["agent"]
    diverged = np.asarray(agent.diverged)
    trapped = trapped_runs(arrays["steps"])
    per_seed = {
        "learned": learned,
        "trials_to_criterion": ttc.astype(np.int64),
        "diverged": diverged,
        "diverged_at_step": np.asarray(agent.diverged_at).astype(np.int64),
        "final_units": np.asarray(agent.net.n_units).astype(np.int64),
        "trials_done": np.asarray(c["trial"]).astype(np.int64),
        "max_trapped_run": trapped,
    }
    n_nets = cfg["controller"]["pretrain_networks"]
    if n_nets > 1:  # which pre-trained network each seed started from (the driver's run keys)
        per_seed["prior_network"] = prior_networks(run["skeys"], n_nets)
    for k, v in per_seed.items():
        arrays[k] = v
        dims[k] = ["seed"]
    lo, hi = wilson_interval(int(learned.sum()), n)
    dlo, dhi = wilson_interval(int(diverged.sum()), n)
    t_ok = ttc[ttc >= 0]

    def final(name):  # None without per-chunk evaluations (run.eval_steps = 0: no eval_* arrays)
        return float(np.median(arrays[name][idx, last])) if name in arrays else None

    summary = {
        "seeds": n,
        "trials": trials,
        "fraction_learned": float(learned.mean()),
        "fraction_learned_wilson95": [lo, hi],
        "fraction_ever_met_criterion": float((first >= 0).mean()),
        "trials_to_criterion_quartiles": (
            np.percentile(t_ok, [25, 50, 75]).tolist() if t_ok.size else None
        ),
        "fraction_diverged": float(diverged.mean()),
        "fraction_diverged_wilson95": [dlo, dhi],
        "final_units_median": float(np.median(per_seed["final_units"])),
        "final_units_max": int(per_seed["final_units"].max()),
        f"seeds_with_trapped_run_ge_{TRAPPED_RUN}": int((trapped >= TRAPPED_RUN).sum()),
        "final_eval_speed_median": final("eval_speed"),
        "final_eval_collisions_per_100m_median": final("eval_collisions_per_100m"),
        "wall_seconds": run["wall_seconds"],
    }
    start = run.get("start_check")  # the check at trial 0 (evaluation.check_at_start)
    if start is not None or any("check" in e for e in evals):
        _check_arrays(c, evals, at, keep, arrays, dims, summary, start)
    training_cost(c, evals, at, arrays, summary, start is not None)
    if "final" in run:
        final_arrays(run, cfg, arrays, dims, summary)
    crit = cfg["criterion"]
    attrs = {
        "criterion": (
            f"learned: at a frozen evaluation in the test world, mean speed >= "
            f"{crit['speed']} m/s and <= {crit['collisions_per_100m']} collisions per 100 m"
        ),
    }
    coords = ["seed", "trial", "eval"] + [c for c in ("check", *FINAL_COORDS) if c in arrays]
    meta = {"dims": dims, "coords": coords, "attrs": attrs}
    meta["var_attrs"] = VAR_ATTRS
    return arrays, meta, summary


def prior_networks(run_keys, n_networks: int) -> np.ndarray:
    """The pre-trained network each run started from (``controller.pretrain_networks`` =
    ``n_networks`` > 1): :func:`~experiments.avoidance.streams.prior_index` of its key."""
    from experiments.avoidance import streams

    pick = jax.vmap(lambda k: streams.prior_index(k, n_networks))
    return np.asarray(pick(np.asarray(run_keys))).astype(np.int64)


def trapped_runs(steps: np.ndarray, short: int = 2) -> np.ndarray:
    """Per seed, the longest run of consecutive trials with at most ``short`` steps (a robot
    trapped by the simulator, docs/design.md §5)."""
    out = np.zeros(steps.shape[0], np.int64)
    for i, row in enumerate(steps):
        best = cur = 0
        for s in row:
            if np.isfinite(s) and s <= short:
                cur += 1
                best = max(best, cur)
            else:
                cur = 0
        out[i] = best
    return out


def _git(*args: str) -> str:
    here = Path(__file__).resolve().parent
    return subprocess.run(
        ["git", *args], capture_output=True, text=True, timeout=5, cwd=here
    ).stdout.strip()


def write_results(odir: Path | None, arrays: dict, meta: dict, summary: dict, prov: dict) -> None:
    """The run's provenance and summary into its dataset attributes (``meta["attrs"]``), and
    with a results directory ``odir`` its ``results.npz/json`` and ``summary.json``."""
    meta["attrs"].update({k: v if isinstance(v, str) else json.dumps(v) for k, v in prov.items()})
    meta["attrs"]["summary"] = json.dumps(summary)
    if odir is not None:
        R.save_arrays(odir / "results", arrays, meta)
        R.atomic_write_text(odir / "summary.json", json.dumps(summary, indent=1))


def cpu_info(cpuinfo: str | None = None) -> dict:
    """The host CPU's model name and its vector extensions (the ``sse4*``, ``avx*``, ``fma``
    and ``amx*`` flags of ``/proc/cpuinfo``; ``platform.processor()`` and no flags where it
    does not exist). XLA's CPU code is compiled for the host's extensions, so the same program
    can round differently on another CPU: results are bit-identical only on the same kind
    (docs/reliability.md)."""
    if cpuinfo is None:
        try:
            cpuinfo = Path("/proc/cpuinfo").read_text()
        except OSError:
            cpuinfo = ""
    fields = {}
    for line in cpuinfo.splitlines():
        k, sep, v = line.partition(":")
        if sep and k.strip() not in fields:
            fields[k.strip()] = v.strip()
    flags = fields.get("flags", "").split()
    vector = sorted(f for f in flags if f.startswith(("sse4", "avx", "amx")) or f == "fma")
    return {
        "model": fields.get("model name") or platform.processor() or "unknown",
        "vector": vector,
    }


def provenance(argv: list[str], program: str = "python -m experiments.avoidance") -> dict:
    """Package version, the code's git commit (``unknown`` outside a checkout), JAX version,
    Python, machine, CPU (:func:`cpu_info`), devices and the command line."""
    import jax

    import dcsjax

    try:
        commit = _git("rev-parse", "HEAD") or "unknown"
        dirty = bool(_git("status", "--porcelain", "--untracked-files=no"))
    except Exception:
        commit, dirty = "unknown", False
    return {
        "dcsjax_version": dcsjax.__version__,
        "git_commit": commit + ("-dirty" if dirty else ""),
        "jax_version": jax.__version__,
        "python": platform.python_version(),
        "machine": platform.machine(),
        "cpu": cpu_info(),
        "devices": [str(d) for d in jax.devices()],
        "command": " ".join([program, *argv]),
    }


def final_collision_rate(ds, last: int = 500):
    """Per run, the collision rate over its last ``last`` reached trials (a metric for
    :mod:`dcsjax.plots`, e.g. ``plots.sensitivity(ds, "beta_mu", final_collision_rate)``)."""
    from dcsjax.plots import final_mean

    out = final_mean(ds, "collided", last).rename("final_collision_rate")
    out.attrs = {"long_name": f"collision rate, last {last} trials"}
    return out


def trials_to_criterion(ds):
    """Per run, the trial at which it first met the learning criterion, right-censored at the
    trial budget (+inf: never met; a metric for :mod:`dcsjax.plots`, e.g.
    ``plots.distribution(ds, trials_to_criterion)``)."""
    from dcsjax.plots import censored

    return censored(ds, "trials_to_criterion", long_name="trials to criterion")


def met_criterion(ds):
    """Per run, whether it ever met the learning criterion (a rate for :mod:`dcsjax.plots`)."""
    from dcsjax.plots import reached

    out = reached(ds, "trials_to_criterion", long_name="fraction that ever met the criterion")
    return out.rename("met_criterion")


def markdown_table(head: list[str], rows: list[list[str]]) -> str:
    """A Markdown table: a header row, the separator, one line per row of cells (the one
    helper of the sweep's table and the report's tables)."""
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    return "\n".join(lines + ["| " + " | ".join(cells) + " |" for cells in rows])
