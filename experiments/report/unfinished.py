"""Runs and sweeps that have not finished (still running, or stopped to be resumed): their
trials done and periodic checks so far, read from ``config.json`` and the checkpoints
(``python -m experiments.report DIR --interim``; rendered by
:func:`experiments.report.formatting.interim_markdown`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from experiments.report.tables import GOAL_COLLISIONS, GOAL_SPEED, check_progress, label_of


def interim(
    path: Path, goal_speed: float = GOAL_SPEED, goal_collisions: float = GOAL_COLLISIONS
) -> list[dict]:
    """Per condition of a run or sweep that has not finished (still running, or stopped to be
    resumed), from its ``config.json`` and its checkpoints: the trials done so far (min,
    median, max over seeds), the last chunk, and the periodic checks so far
    (:func:`~experiments.report.tables.check_progress`; ``evaluation.check_episodes`` > 0).
    The final evaluation comes only with the results; a sweep split into programs run one
    after the other has checks only for the programs that have started."""
    import xarray as xr

    from dcsjax.results import ResultsError, load_meta, pad_last_axis, read_json_object
    from experiments.avoidance.config import with_defaults
    from experiments.avoidance.grid import Axis, grid_configs
    from experiments.avoidance.summary import check_table, eval_table

    path = Path(path)
    if not (path / "config.json").exists():
        raise ResultsError(f"{path} holds no config.json: not a run or sweep directory")
    rec = read_json_object(path / "config.json", "a run's configuration")
    base = with_defaults(rec["config"])  # an older run's: the keys added since at their defaults
    trials = int(base["run"]["trials"])
    sweep = rec.get("sweep")
    if sweep is None:
        cfgs, names = [(base, {})], ["checkpoint"]
    else:
        # the sweep's own grid: the same configurations, in the same order, as it ran
        axes = [
            Axis(a["name"], *a["key"].split("."), values=tuple(a["values"])) for a in sweep["axes"]
        ]
        grid = grid_configs(base, axes)
        cfgs = [
            (grid[g], {a.name: grid[g][a.section][a.key] for a in axes}) for g in sweep["points"]
        ]
        # one program: "checkpoint"; several: "checkpoint-<k>", in program order
        names = sorted(
            (f.stem for f in path.glob("checkpoint*.json")),
            key=lambda n: int(n.rsplit("-", 1)[1]) if "-" in n else -1,
        )
    metas = [load_meta(path / n) for n in names if (path / f"{n}.json").exists()]
    if not metas:
        raise ResultsError(f"{path} holds no checkpoint yet")
    # the programs cover the runs in order (point-major, seed-minor); a program not started
    # yet has no checkpoint
    tables, done, chunks = [], [], []
    for m in metas:
        n = len(m["evals"][0]["trials"]) if m["evals"] else 0
        if n == 0:
            continue
        at, keep, _ = eval_table(m["evals"], n, trials)
        tables.append(check_table(m["evals"], at, keep, m.get("start_check")))
        done.append(at[:, -1])
        chunks.append(int(m["chunk"]))
    if not tables:
        raise ResultsError(f"{path}: its checkpoints hold no evaluation yet")
    width = max(t["check_trials"].shape[1] for t in tables)
    table = {k: np.concatenate([pad_last_axis(t[k], width) for t in tables]) for k in tables[0]}
    done = np.concatenate(done)
    seeds = int(base["run"]["seeds"])
    out = []
    for g, (cfg, point) in enumerate(cfgs):
        rows = slice(g * seeds, (g + 1) * seeds)
        if rows.start >= done.size:
            break
        label = {**label_of(path.name, cfg), **point}
        ds = xr.Dataset({k: (("seed", "check"), x[rows]) for k, x in table.items()})
        out.append(
            {
                **label,
                "label": dict(label),
                "seeds": int(ds.sizes["seed"]),
                "trials": trials,
                "trials_done": np.percentile(done[rows], [0, 50, 100]).tolist(),
                "chunk": max(chunks),
                "checks": check_progress(ds, goal_speed, goal_collisions),
            }
        )
    return out
