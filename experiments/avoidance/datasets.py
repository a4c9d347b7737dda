"""Results directories of the experiment and the sweep: loading (sweep parts merged), the
trained agents, and the controller read as fuzzy rules.

A run's directory holds ``config.json``, ``results.npz/json`` (see :mod:`dcsjax.results`),
``checkpoint.npz/json`` (the final training state), ``summary.json`` and ``plots/``. A sweep
split with ``--part I/N`` or ``--distributed`` writes ``OUT/part-I-of-N/`` directories, each a
results directory of its grid points; :func:`load` merges them.
"""

from __future__ import annotations

import json
from pathlib import Path

import jax
import numpy as np

from dcsjax import fuzzy
from dcsjax import results as R
from dcsjax.results import ResultsError, pad_last_axis
from dcsjax.validation import ConfigError
from experiments.avoidance.config import with_defaults


def _result_dirs(path) -> list[Path]:
    """A results directory, a sweep directory holding ``part-I-of-N/`` parts, or a list."""
    if isinstance(path, list | tuple):
        return [d for p in path for d in _result_dirs(p)]
    path = Path(path)
    if not path.is_dir():
        raise ResultsError(f"{path} is not a results directory")
    if (path / "results.json").exists() or (path / "results.npz").exists():
        return [path]
    parts = sorted(path.glob("part-*-of-*"))
    if not parts:
        running = any(path.glob("checkpoint*.json"))
        raise ResultsError(
            f"{path} holds no results (no results.npz, no part-I-of-N/ directories); "
            + (
                "it has a checkpoint: a run in progress or stopped (`python -m experiments.report "
                f"{path} --interim` reports its periodic checks so far; resume it with --resume)"
                if running
                else "did the run finish?"
            )
        )
    return parts


def load(path):
    """Load results into an :class:`xarray.Dataset` (one call).

    ``path`` is a results directory of ``experiments.avoidance`` — variables carry their dims,
    e.g. ``collided(seed, trial)``, ``learned(seed)``, ``eval_speed(seed, eval)`` — or of
    ``experiments.sweep``, whose variables get one leading dim per grid axis
    (``learned(beta_mu, beta_sigma, seed)``, coordinates holding the grid values). A sweep split
    into parts (``--part I/N`` or ``--distributed``) is merged: pass the sweep's ``--out``
    (holding ``part-I-of-N/``) or a list of part directories; a missing or repeated grid point
    is an error. ``ds.attrs`` hold the resolved config (JSON text under ``config``), the
    package version, the code's git commit and the JAX version; a sweep adds ``grid_axes``.
    """
    dirs = _result_dirs(path)
    loaded = [(d, *R.read_results(d)) for d in dirs]
    sweeps = [json.loads(m.get("attrs", {}).get("sweep", "null")) for _, _, m, _ in loaded]
    if sweeps[0] is None:
        if len(loaded) > 1:
            raise ResultsError(f"{[str(d) for d in dirs]}: only sweep parts can be merged")
        _, arrays, meta, cfg = loaded[0]
        return R.to_dataset(arrays, meta, cfg)
    arrays, dims, meta, cfg = _merge_sweep(loaded, sweeps)
    return R.to_dataset(arrays, dict(meta, dims=dims), cfg)


def _merge_sweep(loaded, sweeps):
    """Concatenate sweep parts along their grid points and unstack them into grid dims."""
    first = sweeps[0]
    cfg0 = loaded[0][3].get("config")
    for (d, _, _, cfg), sw in zip(loaded, sweeps):
        if sw is None or sw["axes"] != first["axes"] or sw["n_points"] != first["n_points"]:
            raise ResultsError(f"{d} is not a part of the same sweep as {loaded[0][0]}")
        if cfg.get("config") != cfg0:
            raise ResultsError(f"{d} was run with a different configuration than {loaded[0][0]}")
    points = np.concatenate([a["point"] for _, a, _, _ in loaded])
    n_points = first["n_points"]
    seen = np.bincount(points, minlength=n_points)
    if (seen > 1).any():
        raise ResultsError(f"grid points {np.flatnonzero(seen > 1).tolist()} appear twice")
    if (seen == 0).any():
        missing = np.flatnonzero(seen == 0).tolist()
        parts = sorted({tuple(s["part"]) for s in sweeps})
        raise ResultsError(
            f"the sweep has {n_points} grid points but {len(missing)} are missing "
            f"({missing[:10]}{' ...' if len(missing) > 10 else ''}); parts found: "
            f"{', '.join(f'{i}/{n}' for i, n in parts)}"
        )
    order = np.argsort(points)
    meta = loaded[0][2]
    n_eval = max(a["eval"].size for _, a, _, _ in loaded)
    axes = first["axes"]
    shape = tuple(len(ax["values"]) for ax in axes)
    arrays, dims = {}, {}
    for name, d in meta["dims"].items():
        if d[0] != "point" or name == "point":
            continue
        parts = [a[name] for _, a, _, _ in loaded]
        if "eval" in d:
            parts = [pad_last_axis(x, n_eval) for x in parts]
        x = np.concatenate(parts, axis=0)[order]
        arrays[name] = x.reshape(shape + x.shape[1:])
        dims[name] = [ax["name"] for ax in axes] + list(d[1:])
    for ax in axes:
        arrays[ax["name"]] = np.asarray(ax["values"])
        dims[ax["name"]] = [ax["name"]]
    arrays["seed"] = loaded[0][1]["seed"]
    arrays["trial"] = loaded[0][1]["trial"]
    arrays["eval"] = np.arange(n_eval)
    for c in ("seed", "trial", "eval"):
        dims[c] = [c]
    extra = [c for c in meta.get("coords", []) if c not in ("point", "seed", "trial", "eval")]
    for c in extra:  # coordinates of their own (the final evaluation's condition, episode, ...)
        arrays[c], dims[c] = loaded[0][1][c], [c]
    attrs = dict(meta.get("attrs", {}))
    attrs["sweep"] = json.dumps(dict(first, part=[0, 1], points=list(range(n_points))))
    attrs["parts"] = json.dumps([str(d) for d, _, _, _ in loaded])
    attrs["grid_axes"] = json.dumps([ax["name"] for ax in axes])
    coords = [ax["name"] for ax in axes] + ["seed", "trial", "eval", *extra]
    return arrays, dims, dict(meta, attrs=attrs, coords=coords), loaded[0][3]


def read_config(out) -> dict:
    """The resolved configuration a run directory was written with (``config.json``)."""
    cfg_file = Path(out) / "config.json"
    if not cfg_file.exists():
        raise ConfigError(f"{out} is not a results directory (no config.json)")
    data = R.read_json_object(cfg_file, "a run's configuration")
    if "sweep" in data:
        raise ConfigError(f"{out} is a sweep; load_agent/explain read one run's directory")
    return with_defaults(data["config"])


def load_agents(out, initial: bool = False):
    """``(config, agents)``: the configuration and every seed's trained controller (an
    ``AgentState`` with a leading seed axis, host arrays) from the run's checkpoint;
    ``initial``: the controllers the seeds *started* from, before any learning (eq. 16's rule,
    a rules file or the pre-trained network: ``controller.init``), from the run's
    configuration alone."""
    from experiments.avoidance.setup import resolve

    s = resolve(read_config(out), n_devices=1)
    template = jax.device_get(s.program.init(s.run_keys, s.params))
    if initial:
        return s.config, template["agent"]
    carry, _ = R.load_checkpoint(Path(out) / "checkpoint", template)
    return s.config, carry["agent"]


def load_agent(out, seed: int):
    """One seed's trained controller (a single ``AgentState``) from a run directory."""
    cfg, agents = load_agents(out)
    n = cfg["run"]["seeds"]
    if not isinstance(seed, int | np.integer) or not 0 <= seed < n:
        raise ConfigError(f"seed {seed!r} is out of range: seeds are 0..{n - 1}")
    return jax.tree.map(lambda x: x[seed], agents)


def explain(out, seed: int) -> str:
    """The trained controller of ``seed`` as fuzzy rules with certainties (paper §2.3, §3.2)."""
    state = load_agent(out, seed).net
    table = fuzzy.export_rules(state)
    head = (
        f"seed {seed}: {len(table)} rules. IF the eight sonar readings (m) are about ... THEN "
        "forward velocity v (m/s) and turn rate ω (rad/s) are about ..., with certainty σ "
        "(small σ: a confident rule); V: the critic's value.\n"
    )
    return head + table.to_text(
        input_names=[f"s{k}" for k in range(state.centers.shape[-1])],
        output_names={"mu": ["v", "ω"], "value": ["V"]},
        certainty={"mu": "sigma"},
        digits=2,
    )
