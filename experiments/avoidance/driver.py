"""The host driver: chunks of the compiled program, evaluations, checkpoints, progress.

:func:`run` trains (or resumes) a :class:`~experiments.avoidance.setup.Setup` chunk by chunk.
A checkpoint is written after every chunk when the setup has a checkpoint path; SIGINT is
turned into "finish the chunk, write the checkpoint, stop" only when the caller asks (the
command line does; a notebook does not).
"""

from __future__ import annotations

import contextlib
import math
import signal
import time

import jax
import jax.numpy as jnp
import numpy as np

from dcsjax import results as R
from experiments.avoidance import streams
from experiments.avoidance.config import with_defaults
from experiments.avoidance.evaluation import run_check, run_final_evaluation
from experiments.avoidance.setup import Setup, pad_runs
from experiments.avoidance.summary import criterion_counts


def eval_keys(skeys, chunk: int):
    """The episode key of each run's evaluation after chunk ``chunk`` (the ``eval`` stream)."""
    return streams.episode_keys(streams.stream(skeys, "eval"), chunk, 1)[:, 0]


class Stop(Exception):
    """Raised by :func:`run` after ``stop_after_chunks`` chunks (tests of resuming)."""


@contextlib.contextmanager
def _sigint_to_flag(enabled: bool, log):
    """While active, the first Ctrl-C sets ``flag["set"]`` (the chunk finishes and the
    checkpoint is written); a second one aborts."""
    flag = {"set": False}
    if not enabled:
        yield flag
        return

    def on_sigint(signum, frame):
        flag["set"] = True
        log(
            "\ninterrupt: finishing the current chunk and writing a checkpoint "
            "(Ctrl-C again to abort)"
        )
        signal.signal(signal.SIGINT, signal.default_int_handler)

    old = signal.signal(signal.SIGINT, on_sigint)
    try:
        yield flag
    finally:
        signal.signal(signal.SIGINT, old)


def _resume_state(setup: Setup, check_cfg: dict, n_chunks_max: int, log, prefix: str):
    """The carry, evaluations, first chunk, earlier wall time and the check at trial 0 (None
    without one) from the checkpoint."""
    ckpt = setup.checkpoint
    template = setup.real(jax.device_get(setup.program.init(setup.run_keys, setup.params)))
    carry, meta = R.load_checkpoint(ckpt, template)
    carry = pad_runs(carry, setup.static.n_seeds - setup.n_real)
    if with_defaults(meta.get("config")) != check_cfg:
        raise R.ResultsError(
            f"{ckpt.parent}: the checkpoint was written with a different configuration; "
            "resume with the same options (the saved config is in config.json)"
        )
    saved_chunk, evals = meta.get("chunk"), meta.get("evals")
    if (
        not isinstance(saved_chunk, int)
        or not 0 <= saved_chunk < n_chunks_max
        or not isinstance(evals, list)
        or len(evals) != saved_chunk + 1
    ):
        raise R.ResultsError(
            f"{ckpt.with_suffix('.json')}: chunk {saved_chunk!r} does not match its "
            "evaluations (edited or damaged?); refusing to resume from it"
        )
    log(
        f"{prefix}resuming after chunk {saved_chunk} ({meta['trials_min']} trials done on "
        "every run)"
    )
    return (
        carry,
        evals,
        saved_chunk + 1,
        float(meta.get("wall_seconds", 0.0)),
        meta.get("start_check"),
    )


def run(
    cfg: dict,
    setup: Setup,
    resume: bool = False,
    log=print,
    stop_after_chunks=None,
    check_cfg: dict | None = None,
    handle_sigint: bool = False,
) -> dict:
    """Run (or resume) ``setup``; checkpoint after every chunk (if ``setup.checkpoint``);
    return ``{carry, evals, wall_seconds, prog, params, skeys}`` (host arrays of the real runs;
    ``skeys``: their run keys).

    ``check_cfg`` is what a checkpoint must have been written with (default ``cfg``)."""
    check_cfg = cfg if check_cfg is None else check_cfg
    st, params, skeys, n_real = setup.static, setup.params, setup.run_keys, setup.n_real
    prog = setup.program
    max_steps = cfg["run"]["max_steps"] or st.trials * 201 + 1
    n_chunks_max = math.ceil(max_steps / st.chunk_steps)
    prefix = f"{setup.label} " if setup.label else ""
    real = setup.real
    ckpt = setup.checkpoint
    if resume and ckpt is not None and ckpt.with_suffix(".json").exists():
        carry, evals, chunk0, wall_before, start = _resume_state(
            setup, check_cfg, n_chunks_max, log, prefix
        )
    else:
        carry, evals, chunk0, wall_before, start = prog.init(skeys, params), [], 0, 0.0, None
        if st.check_episodes and cfg["evaluation"]["check_at_start"]:
            carry, start = _check(prog, carry, params, skeys, cfg, 0, n_real, "start_check")
            log(
                f"{prefix}check at trial 0, before learning: met the criterion "
                f"{int(np.sum(start['meets']))} of {n_real}"
            )
    train_keys = setup.keys("train")
    t_start = time.perf_counter()
    with _sigint_to_flag(handle_sigint, log) as interrupted:
        chunk = chunk0
        if int(np.asarray(carry["trial"])[:n_real].min()) >= st.trials:
            chunk = n_chunks_max + 1  # resumed a finished run: nothing left to train
        while chunk < n_chunks_max:
            t0 = time.perf_counter()
            # the runs' train streams; each step folds in the run's step count
            carry = prog.chunk(
                carry,
                train_keys,
                params,
                "sim_train",
                n_steps=st.chunk_steps,
                learn=True,
                record=True,
            )
            trials = np.asarray(carry["trial"])[:n_real]  # waits for the chunk
            # the chunk's training time, without its evaluation and check: the throughput with
            # learning and the wall time to the first passing check (summary.training_cost)
            ev = {"chunk": chunk, "trials": trials.tolist(), "seconds": time.perf_counter() - t0}
            if st.eval_steps > 0:
                e = prog.evaluate(carry, eval_keys(skeys, chunk), params)
                ev.update({k: np.asarray(v)[:n_real].tolist() for k, v in e.items()})
            every = cfg["evaluation"]["check_every"]
            if st.check_episodes and (chunk + 1) % every == 0:
                carry, ev["check"] = _check(prog, carry, params, skeys, cfg, chunk // every, n_real)
            evals.append(ev)
            dt = time.perf_counter() - t0
            div = np.asarray(carry["agent"].diverged)[:n_real]
            now, ever = criterion_counts(evals, st.trials)  # as the summary counts them
            stopped = (
                f"stopped early {int(np.asarray(carry['frozen'])[:n_real].sum())} | "
                if "frozen" in carry
                else ""
            )
            frac = float(trials.clip(max=st.trials).sum()) / (st.trials * n_real)
            log(
                f"{prefix}chunk {chunk:4d} |{_bar(frac)}| trials {int(trials.min())}/"
                f"{int(np.median(trials))}/{int(trials.max())} of {st.trials} (min/median/max) | "
                f"met the criterion: at the last evaluation {now}, ever {ever} of {n_real} | "
                f"diverged {int(div.sum())} | {stopped}"
                f"{st.chunk_steps * st.n_seeds / dt:,.0f} agent-steps/s",
            )
            if ckpt is not None:
                R.save_checkpoint(
                    ckpt,
                    real(carry),
                    {
                        "chunk": chunk,
                        "evals": evals,
                        "config": check_cfg,
                        "trials_min": int(trials.min()),
                        "wall_seconds": wall_before + time.perf_counter() - t_start,
                        **({"start_check": start} if start is not None else {}),
                    },
                )
            chunk += 1
            if int(trials.min()) >= st.trials:
                break
            if interrupted["set"]:
                raise KeyboardInterrupt
            if stop_after_chunks is not None and chunk - chunk0 >= stop_after_chunks:
                raise Stop
        else:
            if chunk == n_chunks_max:
                log(f"warning: stopped at run.max_steps = {max_steps} before every seed finished")
    wall = wall_before + time.perf_counter() - t_start  # summed over resumes
    out = {
        "carry": real(jax.device_get(carry)),
        "evals": evals,
        "wall_seconds": wall,
        "prog": prog,
        "params": params,
        "skeys": skeys[:n_real],
    }
    if start is not None:
        out["start_check"] = start
    if cfg["evaluation"]["episodes"] > 0:
        t0 = time.perf_counter()
        totals = run_final_evaluation(prog, carry["agent"], params, skeys, cfg)
        out["final"] = jax.tree.map(lambda x: np.asarray(x)[:n_real], totals)
        out["final_seconds"] = time.perf_counter() - t0
        log(f"{prefix}final evaluation: {out['final_seconds']:.1f} s")
    return out


def _check(prog, carry, params, skeys, cfg: dict, index: int, n_real: int, stream="check"):
    """The periodic check (:func:`~experiments.avoidance.evaluation.run_check`) and early
    stopping: where ``criterion.early_stop`` is on, a seed that meets the criterion is frozen
    from now on (its trials go on, learning off). Returns the carry and the check's values of
    the ``n_real`` real runs (host lists, as the evaluations and the checkpoint hold them)."""
    check = run_check(prog, carry["agent"], params, skeys, cfg, index, stream)
    stop = np.broadcast_to(
        np.asarray(params["criterion"]["early_stop"]) > 0.5, check["meets"].shape
    )
    if stop.any():
        frozen = carry["frozen"] | jnp.asarray(check["meets"] & stop)
        if prog.st.n_devices > 1:  # keep the carry's layout over the devices
            frozen = jax.device_put(frozen, carry["frozen"].sharding)
        # [decision] on one device the flag stays uncommitted like the rest of the carry: a
        # committed argument is another jit cache entry, so the chunk would compile again
        carry = {**carry, "frozen": frozen}
    return carry, {k: np.asarray(v)[:n_real].tolist() for k, v in check.items()}


def _bar(frac: float, width: int = 20) -> str:
    k = int(round(frac * width))
    return "#" * k + "." * (width - k)
