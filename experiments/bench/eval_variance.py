r"""How many evaluation episodes, of what length, can rank a seed? A variance study.

    python -m experiments.bench.eval_variance --run runs/v32 --episodes 64 \
        --lengths 500,1000,1500,3000

For the trained controllers of a results directory (``--run``), every seed drives ``--episodes``
episodes of each length from as many start poses (test world, mean action u = μ, the final
evaluation's protocol). For K episodes per verdict (K = 1, 2, 4, … up to half of them) the
episodes are split into disjoint halves many times (seeded); per half, each seed's pooled speed
and collisions per 100 m give its verdict (the criterion of the run's configuration). Reported
per (length, K): how often the two verdicts of a seed agree, the median over seeds of the
standard deviation of collisions per 100 m between halves, and the fraction of seeds whose
verdict is certain (the same in every split). Prints JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from dcsjax.validation import ConfigError, check_int
from experiments.avoidance import load_agents, streams
from experiments.avoidance.setup import resolve


def episodes_of(out: Path, n_episodes: int, length: int) -> dict:
    """Per-seed, per-episode totals ``[S, E]`` of the run's frozen controllers (test world,
    mean action) for ``n_episodes`` episodes of ``length`` steps."""
    cfg, agents = load_agents(out)
    cfg = {**cfg, "evaluation": {**cfg["evaluation"], "episodes": n_episodes}}
    s = resolve(cfg, n_devices=1)
    prog, params, n = s.program, s.params, s.n_real
    # fresh evaluation streams of each run (streams: "reeval"), not the final evaluation's
    keys = streams.episode_keys(s.keys("reeval"), 1, n_episodes)
    agent_p = jax.tree.map(lambda x: jnp.broadcast_to(x, (n,) + jnp.shape(x)), params["agent"])
    poses = s.poses()["sim_test"]
    tot = prog.run_episodes(
        "mean", jax.device_put(agents), agent_p, params["sim_test"], poses, keys, length
    )
    tot["dt"] = float(np.asarray(params["sim_test"].dt))
    tot["criterion"] = cfg["criterion"]
    return tot


def split_half(tot: dict, k: int, n_splits: int, seed: int = 0) -> dict:
    """Verdict agreement between disjoint sets of ``k`` episodes, over ``n_splits`` splits."""
    d, c, t = tot["distance"], tot["collisions"], tot["steps"] * tot["dt"]
    s, e = d.shape
    rng = np.random.default_rng(seed)
    crit = tot["criterion"]
    agree, sd, verdicts = [], [], []
    for _ in range(n_splits):
        perm = rng.permutation(e)
        a, b = perm[:k], perm[k : 2 * k]
        out = []
        for idx in (a, b):
            speed = d[:, idx].sum(1) / t[:, idx].sum(1)
            c100 = 100 * c[:, idx].sum(1) / np.maximum(d[:, idx].sum(1), 1.0)
            ok = (speed >= crit["speed"]) & (c100 <= crit["collisions_per_100m"])
            out.append((ok, c100))
        agree.append(out[0][0] == out[1][0])
        sd.append(np.abs(out[0][1] - out[1][1]) / np.sqrt(2))
        verdicts.extend([out[0][0], out[1][0]])
    v = np.array(verdicts)
    return {
        "episodes_per_verdict": k,
        "verdict_agreement": float(np.mean(agree)),
        "collisions_per_100m_sd_median": float(np.median(np.mean(sd, 0))),
        "seeds_with_a_certain_verdict": float(np.mean(v.all(0) | (~v).all(0))),
        "fraction_meeting": float(v.mean()),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m experiments.bench.eval_variance",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--run", type=Path, required=True, help="a results directory")
    ap.add_argument("--episodes", type=int, default=64, help="episodes per seed and length")
    ap.add_argument("--lengths", default="500,1000,1500,3000", help="episode lengths (steps)")
    ap.add_argument("--splits", type=int, default=200, help="random half splits")
    ap.add_argument("--out", type=Path, help="also write the JSON here")
    args = ap.parse_args(argv)
    try:
        e = check_int("--episodes", args.episodes, lo=2, hi=4096)
        lengths = [
            check_int("--lengths", int(x), lo=1, hi=100_000) for x in args.lengths.split(",")
        ]
        check_int("--splits", args.splits, lo=1)
        t0 = time.perf_counter()
        rows = []
        for length in lengths:
            tot = episodes_of(args.run, e, length)
            ks = [k for k in (1, 2, 4, 8, 16, 32, 64, 128, 256) if 2 * k <= e]
            for k in ks:
                rows.append({"steps_per_episode": length, **split_half(tot, k, args.splits)})
    except (ConfigError, ValueError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    text = json.dumps(
        {
            "run": str(args.run),
            "episodes": e,
            "rows": rows,
            "seconds": time.perf_counter() - t0,
            "command": " ".join(
                ["python -m experiments.bench.eval_variance", *(argv or sys.argv[1:])]
            ),
        },
        indent=1,
    )
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
