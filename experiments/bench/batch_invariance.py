r"""How far a seed's run depends on the batch it shares (prints JSON).

    python -m experiments.bench.batch_invariance [--batches 1,2,4,6,8,16,64] [--seeds 4] \
        [--trials 200]

Seed ``k`` gets the same key in every batch (``fold_in(root, k)``) and no computation mixes
runs, so in exact arithmetic its run cannot depend on the other runs. XLA's CPU code, however,
is compiled per batch shape, and vectorized and scalar loops can round the last bit of an
operation differently; the chaotic closed loop (controller → robot → sonar) then amplifies a
one-ulp difference. This program runs the first ``--seeds`` seeds inside batches of each size
(the extra runs are seeds ``seeds, seeds+1, …``) and reports, against the largest batch:

* ``identical``: whether every per-trial record of those seeds is bit-identical;
* ``first_trial_differing``: per seed, the first trial whose record differs (-1: none), and
  ``relative_difference_there``: the largest relative difference in that trial's record;
* ``first_trial_outcome_differs``: the first trial whose length or collision differs;
* ``collision_rate`` of those seeds over all trials, which should agree within noise.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np


def run_batch(n_batch: int, trials: int, chunk_steps: int) -> dict:
    from experiments.avoidance import driver, resolve_config
    from experiments.avoidance.setup import resolve

    cfg = resolve_config(seeds=n_batch, trials=trials, chunk_steps=chunk_steps, eval_steps=0)
    run = driver.run(cfg, resolve(cfg, n_devices=1), log=lambda m: None)
    return {k: np.asarray(v) for k, v in run["carry"]["buffer"].items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.bench.batch_invariance")
    ap.add_argument("--batches", default="1,2,4,6,8,16,64")
    ap.add_argument("--seeds", type=int, default=4, help="seeds compared (the first ones)")
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--chunk-steps", type=int, default=5000)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args(argv)
    import jax

    batches = sorted({int(b) for b in args.batches.split(",")})
    if batches[0] < args.seeds:
        print(f"note: batches below --seeds {args.seeds} are skipped", file=sys.stderr)
        batches = [b for b in batches if b >= args.seeds] or [args.seeds]
    t0 = time.perf_counter()
    bufs = {b: run_batch(b, args.trials, args.chunk_steps) for b in batches}
    ref = bufs[batches[-1]]
    k = args.seeds
    rows = []
    for b in batches:
        buf = bufs[b]
        differs = np.zeros((k, args.trials), bool)
        rel = np.zeros((k, args.trials))
        for v in buf:
            x, y = buf[v][:k].astype(np.float64), ref[v][:k].astype(np.float64)
            d = ~((x == y) | (np.isnan(x) & np.isnan(y)))
            differs |= d
            with np.errstate(invalid="ignore", divide="ignore"):
                r = np.where(d, np.abs(x - y) / np.maximum(np.abs(y), 1e-30), 0.0)
            rel = np.maximum(rel, np.nan_to_num(r, nan=np.inf))
        outcome = (buf["steps"][:k] != ref["steps"][:k]) | (
            buf["collided"][:k] != ref["collided"][:k]
        )
        first = np.where(differs.any(1), differs.argmax(1), -1)
        first_outcome = np.where(outcome.any(1), outcome.argmax(1), -1)
        rows.append(
            {
                "batch": b,
                "identical": bool(not differs.any()),
                "first_trial_differing": first.tolist(),
                "relative_difference_there": [
                    float(rel[i, f]) if f >= 0 else 0.0 for i, f in enumerate(first)
                ],
                "first_trial_outcome_differs": first_outcome.tolist(),
                "collision_rate": float(np.nanmean(buf["collided"][:k])),
            }
        )
    out = {
        "reference_batch": batches[-1],
        "seeds_compared": k,
        "trials": args.trials,
        "rows": rows,
        "seconds": time.perf_counter() - t0,
        "machine": {
            "platform": platform.platform(),
            "jax": jax.__version__,
            "devices": [str(d) for d in jax.devices()],
        },
        "command": " ".join(
            ["python -m experiments.bench.batch_invariance", *(argv or sys.argv[1:])]
        ),
    }
    text = json.dumps(out, indent=1)
    print(text)
    if args.out:
        args.out.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
