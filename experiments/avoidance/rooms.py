"""Trained controllers in rooms they never saw: the held-out set of :mod:`sim.family`.

    from experiments.avoidance.rooms import evaluate_rooms, rooms_summary
    ds = evaluate_rooms("runs/best128r", gap=1.1)      # seed x room, and the wanderer
    rooms_summary(ds)                                  # per least gap

Every seed's controller drives with the mean action (the headline condition), ``episodes``
episodes of ``steps`` steps in each room, from the room's ``free_poses(world, K,
seed=evaluation.pose_seed)``; the hand-coded wanderer drives the same episodes (the same start
poses and keys). Episode ``e`` of room ``m`` (its place in the list) draws from the run's
``rooms`` stream, episode ``(m, e)``. All rooms share one compiled program (their walls are
padded to the same slots). Per seed, room and episode: distance, collisions, driving steps and
the behaviour of :mod:`sim.behaviour` (coverage, radius of gyration, time turning on the spot).

**Useful in a room** ([decision]): the learned criterion on the room's pooled episodes (speed
≥ ``criterion.speed``, collisions per 100 m ≤ ``criterion.collisions_per_100m``) **and**
coverage ≥ ``coverage_ratio`` (0.5) times the wanderer's on the same episodes, so a robot that
circles in open space cannot pass.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

import sim
from dcsjax.validation import ConfigError, check_int, check_real
from experiments.avoidance import streams
from experiments.avoidance.datasets import load_agents
from experiments.avoidance.evaluation import meets_criterion, per_run_params, pooled

TOTALS = ("distance", "collisions", "steps", "coverage", "gyration", "turning_s")
COVERAGE_RATIO = 0.5  # [decision] useful needs coverage >= this x the wanderer's


def evaluate_rooms(
    source,
    rooms: list[dict] | None = None,
    *,
    gap: float | None = None,
    episodes: int = 8,
    steps: int | None = None,
    coverage_ratio: float = COVERAGE_RATIO,
    n_devices: int | None = None,
    log=print,
):
    """An :class:`xarray.Dataset` over ``seed``, ``room`` (and ``episode``) of the controllers
    of the run directory ``source`` (or a pair ``(config, agents)``, the agents with a leading
    seed axis) in ``rooms`` (default: the held-out set at least gap
    ``gap``, or all of it), with the wanderer on the same episodes (variables ``wanderer_*``)
    and whether each seed is ``useful`` in each room (see the module). The seeds are split
    over ``n_devices`` local devices (default: all, as training does with ``--cpu-devices``);
    the rooms are padded to the slots of the largest (:func:`sim.family.room_stack`), which
    gives the distances of any other padding."""
    from experiments.avoidance.setup import pad_runs, resolve

    rooms = check_protocol(rooms, gap, episodes, coverage_ratio)
    cfg, agents = source if isinstance(source, tuple) else load_agents(source)
    n_steps = protocol_steps(cfg, steps)
    n = int(np.asarray(agents.step).shape[0])
    s = resolve(cfg, n_devices=n_devices, n_seeds=n, eval_steps=n_steps)
    prog, params = s.program, s.params
    n_runs = s.static.n_seeds  # n, padded to a multiple of the devices
    agents = pad_runs(agents, n_runs - n)
    agent_p = per_run_params(prog, params["agent"], n_runs)

    def drive(policy, p, poses, keys):
        return prog.run_episodes(
            policy, agents, agent_p, p, poses, keys, n_steps, "sim_test", behaviour=True
        )

    # a run directory, or controllers given as (config, agents)
    name = "(config, agents)" if isinstance(source, tuple) else str(source)
    return drive_rooms(s, drive, n, rooms, episodes, n_steps, coverage_ratio, log, source=name)


def check_protocol(rooms, gap, episodes: int, coverage_ratio) -> list[dict]:
    """The rooms to drive (default: the held-out set at least gap ``gap``, or all of it),
    with the episodes and the coverage ratio checked, before any run is loaded."""
    check_int("evaluate_rooms: episodes", episodes, lo=1, hi=10_000)
    check_real("evaluate_rooms: coverage_ratio", coverage_ratio, lo=0.0, hi=10.0)
    rooms = sim.family.heldout_rooms(gap) if rooms is None else list(rooms)
    if not rooms:
        raise ConfigError("evaluate_rooms: no rooms")
    return rooms


def protocol_steps(cfg: dict, steps: int | None) -> int:
    """Steps per episode: ``steps``, or the run's ``run.eval_steps``, checked."""
    return check_int(
        "evaluate_rooms: steps", cfg["run"]["eval_steps"] if steps is None else steps, lo=1
    )


def drive_rooms(
    s,
    drive,
    n: int,
    rooms,
    episodes: int,
    n_steps: int,
    coverage_ratio,
    log=print,
    *,
    source: str,
    learner: str = "dcs",
):
    """The seed x room dataset of :func:`evaluate_rooms` for any controller: ``drive(policy,
    p_sim, poses, keys)`` returns the host episode totals ``[R, K]`` (behaviour included, the
    first ``n`` rows the seeds) of the ``"mean"`` action or the ``"wanderer"`` in the world of
    ``p_sim``; ``s``: the run's :class:`experiments.avoidance.setup.Setup` (its configuration,
    the run keys' ``rooms`` stream, the test world's simulator). The DCS controllers and the
    baselines' learners (:mod:`experiments.baselines.heldout`) drive the same episodes: the
    same start poses and keys in each room, so the wanderer's numbers are the same.
    ``source`` (the controllers' run directory) and ``learner`` (their kind, for the report's
    labels) are kept in the attributes."""
    import xarray as xr

    cfg = s.config
    base = s.params["sim_test"]  # the run's sonar and robot; the room's walls replace the world
    keys_all = streams.stream(s.run_keys, "rooms")
    out = {f"{who}{v}": [] for who in ("", "wanderer_") for v in TOTALS}
    t0 = time.perf_counter()
    stack = sim.family.room_stack(rooms)  # every room in the same slots: one program
    for m in range(len(rooms)):
        world = stack.select(m)
        p = base.replace(world=world)
        poses = sim.free_poses(world, episodes, seed=cfg["evaluation"]["pose_seed"])
        keys = streams.episode_keys(keys_all, m, episodes)
        for who, policy in (("", "mean"), ("wanderer_", "wanderer")):
            tot = drive(policy, p, poses, keys)
            for v in TOTALS:
                out[f"{who}{v}"].append(np.asarray(tot[v])[:n])
        if log and ((m + 1) % 10 == 0 or m + 1 == len(rooms)):
            log(f"rooms: {m + 1}/{len(rooms)} ({time.perf_counter() - t0:.0f} s)")
    arrays = {k: np.stack(v, axis=1) for k, v in out.items()}  # [seed, room, episode]
    dt = float(np.asarray(base.dt))
    data = {k: (("seed", "room", "episode"), v) for k, v in arrays.items()}
    for who in ("", "wanderer_"):
        tot = {v: arrays[f"{who}{v}"] for v in ("distance", "collisions", "steps")}
        speed, c100 = pooled(tot, dt)
        data[f"{who}speed"] = (("seed", "room"), speed)
        data[f"{who}collisions_per_100m"] = (("seed", "room"), c100)
        data[f"{who}mean_coverage"] = (("seed", "room"), arrays[f"{who}coverage"].mean(-1))
    useful = meets_criterion(data["speed"][1], data["collisions_per_100m"][1], cfg["criterion"]) & (
        data["mean_coverage"][1] >= coverage_ratio * data["wanderer_mean_coverage"][1]
    )
    data["useful"] = (("seed", "room"), useful)
    return xr.Dataset(
        data,
        coords={
            "seed": np.arange(n),
            "room": [r.get("name", str(i)) for i, r in enumerate(rooms)],
            "min_gap": ("room", [float(r.get("min_gap", np.nan)) for r in rooms]),
            "difficulty": (
                "room",
                [float(r.get("wanderer_collisions_per_100m", np.nan)) for r in rooms],
            ),
        },
        attrs={
            "source": source,
            "learner": learner,
            "episodes": episodes,
            "steps": n_steps,
            "coverage_ratio": coverage_ratio,
            "devices": s.static.n_devices,
            "slots": int(stack.walls.shape[-3]),
            "seconds": round(time.perf_counter() - t0, 1),
            "config": json.dumps(cfg),
        },
    )


HELDOUT_NAME = "heldout"  # RUN/heldout.npz + .json: the run's seed x room dataset


def save_rooms(ds, run_dir) -> Path:
    """Store ``ds`` (:func:`evaluate_rooms` of the run ``run_dir``) in the run's directory as
    ``heldout.npz``/``.json`` (:func:`dcsjax.results.save_arrays`, atomic), merged with what
    is stored there: rooms evaluated before and not in ``ds`` are kept, those in ``ds``
    replaced. Both must have the same seeds, episodes, steps and coverage ratio (else a
    :class:`ConfigError` naming the mismatch, and nothing is written). ``experiments.report``
    reads it (a table per least gap)."""
    import xarray as xr

    from dcsjax import results as R

    old = load_rooms(run_dir)
    if old is not None:
        refuse_other_settings(old, run_dir, **{k: ds.attrs[k] for k in MERGE_KEYS})
        if old.sizes["seed"] != ds.sizes["seed"]:
            raise ConfigError(
                f"{Path(run_dir) / HELDOUT_NAME}.npz holds {old.sizes['seed']} seeds, this "
                f"evaluation {ds.sizes['seed']}"
            )
        keep = [r for r in old.room.values.tolist() if r not in set(ds.room.values.tolist())]
        ds = xr.concat([old.sel(room=keep), ds], dim="room", data_vars="all") if keep else ds
        ds.attrs = {**old.attrs, **ds.attrs}
    arrays = {f"var_{k}": np.asarray(v.values) for k, v in ds.data_vars.items()}
    arrays |= {f"coord_{k}": np.asarray(ds[k].values) for k in ("room", "min_gap", "difficulty")}
    dims = {k: list(v.dims) for k, v in ds.data_vars.items()}
    attrs = {k: v for k, v in ds.attrs.items() if k != "source"}
    path = Path(run_dir) / HELDOUT_NAME
    R.save_arrays(path, arrays, {"attrs": attrs, "dims": dims})
    return path.with_suffix(".npz")


MERGE_KEYS = ("episodes", "steps", "coverage_ratio")  # what stored rooms must share


def refuse_other_settings(stored, run_dir, **settings) -> None:
    """Raise :class:`ConfigError` when the stored dataset ``stored`` was evaluated with other
    ``settings`` (of :data:`MERGE_KEYS`; ``None`` values are not compared)."""
    for k, v in settings.items():
        if v is not None and stored.attrs[k] != v:
            raise ConfigError(
                f"{Path(run_dir) / HELDOUT_NAME}.npz holds rooms evaluated with {k} = "
                f"{stored.attrs[k]}, this evaluation has {v}: evaluate with the same settings, "
                "or move the stored file away"
            )


def load_rooms(run_dir):
    """The run's stored held-out dataset (:func:`save_rooms`), or ``None`` when it has none."""
    import xarray as xr

    from dcsjax import results as R

    path = Path(run_dir) / HELDOUT_NAME
    if not path.with_suffix(".json").exists():
        return None
    arrays, meta = R.load_arrays(path)
    data = {
        k[4:]: (tuple(meta["dims"][k[4:]]), v) for k, v in arrays.items() if k.startswith("var_")
    }
    n_seed = next(iter(data.values()))[1].shape[0]
    coords = {
        "seed": np.arange(n_seed),
        "room": arrays["coord_room"].astype(str),
        "min_gap": ("room", arrays["coord_min_gap"]),
        "difficulty": ("room", arrays["coord_difficulty"]),
    }
    return xr.Dataset(data, coords=coords, attrs=meta["attrs"])


def levels(ds):
    """``(least gap, the rooms of that gap)`` of a seed x room dataset, by increasing gap."""
    for g in sorted(set(np.asarray(ds.min_gap).tolist())):
        yield g, ds.where(ds.min_gap == g, drop=True)


def rooms_summary(ds, share: float = 0.9) -> list[dict]:
    """Per least gap: the fraction of seed-room pairs useful, the fraction of seeds useful in
    at least ``share`` of the rooms, each seed's fraction of rooms useful (in seed order: what
    a comparison of two runs tests), and medians over rooms of the learned controllers' and
    the wanderer's collisions per 100 m, speed and coverage."""
    rows = []
    for g, d in levels(ds):
        useful = np.asarray(d.useful, bool)
        per_seed = useful.mean(1)

        def med(v, d=d):
            return float(np.nanmedian(np.asarray(d[v])))

        rows.append(
            {
                "min_gap": g,
                "rooms": int(d.sizes["room"]),
                "seeds": int(d.sizes["seed"]),
                "pairs_useful": float(useful.mean()),
                f"seeds_useful_in_{round(100 * share)}pct_of_rooms": float(
                    (per_seed >= share).mean()
                ),
                "rooms_useful_per_seed": [float(v) for v in per_seed],
                "collisions_per_100m": med("collisions_per_100m"),
                "wanderer_collisions_per_100m": med("wanderer_collisions_per_100m"),
                "speed": med("speed"),
                "wanderer_speed": med("wanderer_speed"),
                "coverage": med("mean_coverage"),
                "wanderer_coverage": med("wanderer_mean_coverage"),
            }
        )
    return rows


def write_room_plots(source, rooms: list[dict], out, *, seed: int = 0, steps: int = 600) -> Path:
    """Trajectories of seed ``seed``'s trained controller (mean action, learning frozen) and of
    the wanderer, ``steps`` steps from each room's start, one panel per room (at most four),
    written to ``out`` (a PNG path). Collisions are red crosses. The controller drives through
    the training program's step (:meth:`Program.trajectory`), the wanderer through
    :func:`sim.render.simulate`; both start from the room's start pose with the episode key
    ``(m, 0)`` of the seed's ``rooms`` stream."""
    import jax
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from experiments.avoidance.setup import resolve
    from sim import render

    cfg, agents = source if isinstance(source, tuple) else load_agents(source)
    n = int(np.asarray(agents.step).shape[0])
    check_int("write_room_plots: seed", seed, lo=0, hi=n - 1)
    rooms = list(rooms)[:4]
    if not rooms:
        raise ConfigError("write_room_plots: no rooms")
    s = resolve(cfg, n_devices=1, n_seeds=n)
    agent = jax.tree.map(lambda x: np.asarray(x)[seed], agents)
    agent = agent.replace(prev_valid=np.zeros((), bool))
    keys = streams.stream(s.run_keys[seed : seed + 1], "rooms")
    fig, axes = plt.subplots(1, len(rooms), figsize=(4.2 * len(rooms), 4.6), layout="constrained")
    for m, (ax, room) in enumerate(zip(np.atleast_1d(axes), rooms)):
        world = sim.family.room_world(room)
        params = dict(s.params, sim_test=s.params["sim_test"].replace(world=world))
        key = streams.episode_keys(keys, m, 1)[0, 0]
        p_l, c_l = s.program.trajectory(agent, params, "sim_test", key, steps, False)
        p_w, c_w = render.simulate(s.program.env, params["sim_test"], key, steps)[:2]
        render.plot_world(ax, world)
        render.plot_trajectory(ax, p_w, c_w, color="0.6")
        render.plot_trajectory(ax, p_l, c_l, color="tab:green")
        ax.plot([], [], color="tab:green", label=f"seed {seed}, learned ({int(c_l.sum())} coll.)")
        ax.plot([], [], color="0.6", label=f"wanderer ({int(np.asarray(c_w).sum())} coll.)")
        ax.set_title(f"{room.get('name', m)} (gap {room.get('min_gap', float('nan')):g} m)")
        ax.legend(fontsize=7, loc="upper right")
    fig.suptitle(f"{steps * float(np.asarray(s.params['sim_test'].dt)):.0f} s from the start")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def summary_table(rows: list[dict]) -> str:
    """A Markdown table of :func:`rooms_summary` rows (what the docs print)."""
    head = (
        "| least gap | rooms | seeds useful in ≥ 90 % of rooms | seed-room pairs useful "
        "| collisions / 100 m (median seed-room pair): learned / wanderer | speed (m/s): learned / "
        "wanderer | coverage (cells): learned / wanderer |\n|---|---|---|---|---|---|---|\n"
    )
    lines = [
        f"| {r['min_gap']:g} m | {r['rooms']} | {100 * r['seeds_useful_in_90pct_of_rooms']:.0f} % "
        f"| {100 * r['pairs_useful']:.0f} % | {r['collisions_per_100m']:.1f} / "
        f"{r['wanderer_collisions_per_100m']:.1f} | {r['speed']:.2f} / {r['wanderer_speed']:.2f} "
        f"| {r['coverage']:.0f} / {r['wanderer_coverage']:.0f} |"
        for r in rows
    ]
    return head + "\n".join(lines) + "\n"


def main(argv=None, *, prog: str = "python -m experiments.avoidance.rooms", evaluate=None) -> int:
    """The command line. ``evaluate(run, rooms, episodes=, steps=)``: another learner's
    evaluation in place of :func:`evaluate_rooms` (``python -m experiments.baselines.heldout``
    passes the baselines'); it has no ``--initial``, ``--plot`` or ``--cpu-devices``."""
    import argparse

    ap = argparse.ArgumentParser(
        prog=prog,
        description="Trained controllers in the held-out rooms of sim.family.",
    )
    ap.add_argument("run", help="a finished run directory")
    ap.add_argument("--gap", type=float, action="append", help="least gap(s); default all")
    ap.add_argument(
        "--validation",
        default=None,
        metavar="FAMILY",
        help="instead of the held-out set: --rooms N validation rooms of this training family "
        "(sim.family.validation_rooms: seeds no training stack holds), for tuning",
    )
    ap.add_argument("--rooms", type=int, default=None, help="first N rooms per gap")
    ap.add_argument("--episodes", type=int, default=8)
    ap.add_argument("--steps", type=int, default=None, help="default run.eval_steps")
    ap.add_argument("--json", default=None, help="write the summary here")
    ap.add_argument(
        "--save",
        action="store_true",
        help="store the seed x room dataset in the run directory (heldout.npz, merged with "
        "rooms stored before), which python -m experiments.report RUN then reports",
    )
    ap.add_argument(
        "--cpu-devices",
        type=int,
        default=None,
        help="split the seeds over N host devices (as the experiment's --cpu-devices)",
    )
    ap.add_argument(
        "--plot", default=None, help="a PNG of seed 0 and the wanderer in one room per gap"
    )
    ap.add_argument(
        "--initial",
        action="store_true",
        help="the controllers the run's seeds started from (eq. 16, a rules file or the "
        "pre-trained network), before any learning, instead of the trained ones",
    )
    a = ap.parse_args(argv)
    try:
        if evaluate is not None:
            for flag, given in (
                ("--initial", a.initial),
                ("--plot", a.plot),
                ("--cpu-devices", a.cpu_devices is not None),
            ):
                if given:
                    raise ConfigError(
                        f"{flag} is for DCS runs (python -m experiments.avoidance.rooms)"
                    )
        elif (Path(a.run) / "config.json").exists() and "baseline" in json.loads(
            (Path(a.run) / "config.json").read_text()
        ):
            raise ConfigError(
                f"{a.run} is a baseline run: evaluate it with "
                "python -m experiments.baselines.heldout"
            )
        store = (Path(a.run) / HELDOUT_NAME).resolve()
        if a.json and Path(a.json).resolve() in (
            store.with_suffix(".json"),
            store.with_suffix(".npz"),
        ):
            # the run's stored rooms (--save) live there: a summary must not replace them
            raise ConfigError(
                f"--json {a.json} is the run's stored rooms dataset ({HELDOUT_NAME}.npz/.json, "
                "--save): write the summary elsewhere, e.g. --json "
                f"{Path(a.run) / 'heldout-summary.json'}"
            )
        if a.cpu_devices is not None:
            from experiments.avoidance.cli import use_cpu_devices

            use_cpu_devices(a.cpu_devices)
        if a.plot:
            gaps = a.gap or list(sim.family.HELDOUT_GAPS)
            shown = [sim.family.heldout_rooms(g)[0] for g in gaps]
            print(f"wrote {write_room_plots(a.run, shown, a.plot)}")
            return 0
        gaps = a.gap or list(sim.family.HELDOUT_GAPS)
        rooms = []
        if a.validation is not None:
            if a.gap:
                raise ConfigError("--validation rooms have their family's gap: leave out --gap")
            if a.save:
                # [decision] the stored rooms are the held-out set's: the report shows them per
                # least gap as rooms never seen, which validation rooms (tuning's) are not
                raise ConfigError(
                    "--save stores held-out rooms (the report shows them as held out), not "
                    "--validation ones: leave out --save (--json keeps the validation summary)"
                )
            fam = sim.family.load_family(a.validation)
            rooms = sim.family.validation_rooms(fam, a.rooms or 20)
        for g in [] if a.validation is not None else gaps:
            level = sim.family.heldout_rooms(g)
            rooms += level[: a.rooms] if a.rooms else level
        if a.initial and (a.save or a.plot):
            raise ConfigError(
                "--initial evaluates the controllers before learning: leave out --save and "
                "--plot (they hold and draw the trained ones)"
            )
        stored = load_rooms(a.run) if a.save else None
        if stored is not None:  # a mismatch is refused before the work, not after it
            refuse_other_settings(stored, a.run, episodes=a.episodes, steps=a.steps)
        if evaluate is not None:
            ds = evaluate(a.run, rooms, episodes=a.episodes, steps=a.steps)
        else:
            source = load_agents(a.run, initial=True) if a.initial else a.run
            ds = evaluate_rooms(source, rooms, episodes=a.episodes, steps=a.steps)
        if a.save:
            print(f"stored {save_rooms(ds, a.run)}")
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    rows = rooms_summary(ds)
    print(summary_table(rows), end="")  # --json keeps every number, per seed included
    if a.json:
        from experiments.avoidance.summary import provenance

        rec = {"summary": rows, **{k: ds.attrs[k] for k in ("source", "episodes", "steps")}}
        if a.initial:  # the controllers before learning, of the run's configuration
            rec["source"], rec["initial"] = a.run, True
        if a.validation is not None:
            rec["validation"] = a.validation
            rec["rooms"] = len(rooms)
        else:
            rec["rooms_per_gap"] = a.rooms or sim.family.HELDOUT_ROOMS
            rec["heldout"] = sim.family.HELDOUT_VERSION
        rec["seconds"] = ds.attrs["seconds"]
        rec["devices"], rec["slots"] = ds.attrs["devices"], ds.attrs["slots"]
        rec["provenance"] = provenance(
            sys.argv[1:] if argv is None else list(argv), "python -m experiments.avoidance.rooms"
        )
        Path(a.json).write_text(json.dumps(rec, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
