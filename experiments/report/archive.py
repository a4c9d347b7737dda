"""The archive of stored results (``results/`` in the repository): a small record per run the
docs quote, a ledger of each root seed's use, and the docs' tables generated from them.

Records
    ``python -m experiments.report RUN --archive NAME --use USE --what TEXT`` writes
    ``results/NAME/`` (:func:`archive_run`): ``config.json`` and ``summary.json`` as the run
    wrote them (its configuration and provenance: command, commit, machine, devices,
    versions; its wall time) and ``report.json`` (the report's JSON record), no heavy arrays.
    It also enters the run in ``results/ledger.json``: its root seed and its use (:data:`USES`).
    [decision] A confirmation on a root seed that the ledger lists for tuning is written, with a
    warning (:func:`ledger_warnings`): the record is kept, and the docs must say so.
Generated tables
    A Markdown block between ``<!-- generated: KEY -->`` and ``<!-- /generated -->`` (each on a
    line of its own) in ``README.md``, ``docs/*.md`` or ``results/README.md`` is rendered from
    the archive by the entry KEY of ``results/tables.json``: a renderer of :data:`RENDERERS`,
    the record it reads and the renderer's arguments. ``python -m experiments.report.archive``
    checks every block (exit 1 naming each block that differs) and ``--write`` (``make
    tables``) rewrites them; ``tests/test_docs.py`` runs the check, so a number typed by hand,
    or a record replaced without its docs, fails the suite.
"""

from __future__ import annotations

import json
import re
import shutil
import sys
from collections.abc import Callable
from pathlib import Path

from dcsjax.results import atomic_write_text
from dcsjax.validation import ConfigError

# [decision] what a root seed was used for; only "tuning" and "confirmation" are checked
# against each other (a confirmation must use a root seed no tuning used)
USES = {
    "tuning": "its results chose a setting (root seed 1 by the project's rule)",
    "confirmation": "it confirms a tuned setting on a root seed no tuning used",
    "experiment": "a condition reported as it fell; it tuned nothing",
    "evaluation": "another evaluation of an archived run's controllers",
    "benchmark": "a speed measurement",
}
LEDGER = "ledger.json"
TABLES = "tables.json"
START = re.compile(r"^<!-- generated: (?P<key>[\w./-]+) -->$")
END = "<!-- /generated -->"
# the files that may hold generated blocks, relative to the repository root
DOC_GLOBS = ("README.md", "docs/*.md", "results/README.md")


# ---- records and the ledger -------------------------------------------------------------------


def load_ledger(archive: Path) -> list[dict]:
    path = Path(archive) / LEDGER
    if not path.exists():
        return []
    return json.loads(path.read_text())["entries"]


def ledger_warnings(entries: list[dict], entry: dict) -> list[str]:
    """What is wrong with adding ``entry`` to the ledger ``entries``: a confirmation on a root
    seed that another entry used for tuning."""
    if entry["use"] != "confirmation":
        return []
    seed = entry["root_seed"]
    tuned = [e["name"] for e in entries if e["use"] == "tuning" and e["root_seed"] == seed]
    if not tuned:
        return []
    return [
        f"warning: {entry['name']} is a confirmation on root seed {seed}, which the ledger "
        f"lists for tuning ({', '.join(tuned)}): it is not a fresh root seed"
    ]


def _check_use(use: str) -> None:
    if use not in USES:
        raise ConfigError(f"--use = {use!r}: expected one of {', '.join(USES)}")


def archive_run(
    run_dir: Path, name: str, record: dict, *, use: str, what: str, archive: Path = Path("results")
) -> list[str]:
    """Store ``run_dir``'s record in ``archive/name/`` and enter it in the ledger (replacing an
    entry of the same name). Returns the ledger's warnings. Everything is checked before
    anything is written: the name, the use and the run's own files."""
    _check_use(use)
    if not re.fullmatch(r"[A-Za-z0-9][\w.-]*", name):
        raise ConfigError(f"--archive = {name!r}: a folder name (letters, digits, '.', '_', '-')")
    run_dir = Path(run_dir)
    files = {f: run_dir / f for f in ("config.json", "summary.json")}
    for f, path in files.items():
        if not path.exists():
            raise ConfigError(f"--archive: {run_dir} has no {f} (is it a finished run?)")
    cfg = json.loads(files["config.json"].read_text())
    summary = json.loads(files["summary.json"].read_text())
    prov = cfg.get("provenance", {})
    run = cfg["config"]["run"]
    entry = {
        "name": name,
        "root_seed": run["root_seed"],
        "use": use,
        "what": what,
        "seeds": run["seeds"],
        "trials": run["trials"],
        **_baseline_budget(cfg, summary),
        "commit": prov.get("git_commit"),
        "machine": prov.get("machine"),
        "devices": prov.get("devices"),
        "command": prov.get("command"),
        "wall_seconds": summary.get("wall_seconds"),
    }
    entries = [e for e in load_ledger(archive) if e["name"] != name]
    warnings = ledger_warnings(entries, entry)
    out = Path(archive) / name
    out.mkdir(parents=True, exist_ok=True)
    for f, path in files.items():
        shutil.copyfile(path, out / f)
    atomic_write_text(out / "report.json", json.dumps(record, indent=2) + "\n")
    entries.append(entry)
    write_ledger(archive, entries)
    return warnings


def _baseline_budget(cfg: dict, summary: dict) -> dict:
    """A baseline's ledger fields (:mod:`experiments.baselines`): its learner, no trials, its
    env steps per seed."""
    if "baseline" not in cfg:
        return {}
    return {
        "learner": cfg["baseline"]["algo"],
        "trials": None,
        "env_steps": summary.get("env_steps_per_seed"),
    }


def write_ledger(archive: Path, entries: list[dict]) -> None:
    text = json.dumps({"entries": entries}, indent=2, ensure_ascii=False) + "\n"
    atomic_write_text(Path(archive) / LEDGER, text)


# ---- the docs' generated blocks ---------------------------------------------------------------


def _condition_card(archive: Path, record: str, label: str, column: str) -> str:
    from experiments.report.formatting import condition_card

    (row,) = json.loads((archive / record).read_text())["conditions"]
    return condition_card(row, label, column)


def _rooms_summary(archive: Path, record: str) -> str:
    from experiments.avoidance.rooms import summary_table

    return summary_table(json.loads((archive / record).read_text())["summary"])


def _rooms_versus(archive: Path, reference: dict, rows: list[dict], share: float = 0.9) -> str:
    """Archived rooms summaries (``rooms --json``: validation or held-out rooms) against a
    reference's, one row each (``{"record": NAME/FILE.json, "label": TEXT}``), at each record's
    one least gap: seeds useful in at least ``share`` of the rooms and its difference from the
    reference's (Newcombe), each seed's share of rooms useful (quartiles), its median
    difference and Mann-Whitney p with Holm's correction over the table's rows (a summary
    without the per-seed shares, written before they were stored, gets dashes there), the
    seed-room pairs useful, and the medians of collisions, speed and coverage. A record of
    several least gaps needs ``"gap"`` in its spec: the level the row reads."""
    import numpy as np

    from dcsjax.stats import wilson_interval
    from experiments.avoidance.summary import markdown_table
    from experiments.report.formatting import p_text, points_text
    from experiments.report.tables import shares_versus, useful_in_share, with_holm

    def level(spec):
        summary = json.loads((archive / spec["record"]).read_text())["summary"]
        gaps = [r["min_gap"] for r in summary]
        if "gap" in spec:
            if spec["gap"] not in gaps:
                raise ConfigError(
                    f"{TABLES}: {spec['record']} has no least gap {spec['gap']} (it has {gaps})"
                )
            return summary[gaps.index(spec["gap"])]
        if len(summary) != 1:
            raise ConfigError(
                f"{TABLES}: {spec['record']} holds {len(summary)} least gaps {gaps}: give the "
                'row\'s "gap"'
            )
        return summary[0]

    ref, levels = level(reference), [level(spec) for spec in rows]
    tests = []
    for r in levels:
        both = "rooms_useful_per_seed" in r and "rooms_useful_per_seed" in ref
        tests.append(
            shares_versus(r["rooms_useful_per_seed"], ref["rooms_useful_per_seed"], share)
            if both
            else None
        )
    done = with_holm([t for t in tests if t is not None])
    tests = [done.pop(0) if t is not None else None for t in tests]
    body = []
    counts = [dict(zip("kn", useful_in_share(r, share))) for r in [ref, *levels]]
    for spec, r, c, t in zip([reference, *rows], [ref, *levels], counts, [None, *tests]):
        lo, hi = wilson_interval(c["k"], c["n"])
        shares = r.get("rooms_useful_per_seed")
        q = (
            "—"
            if shares is None
            else " / ".join(f"{100 * v:.0f}" for v in np.quantile(shares, [0.25, 0.5, 0.75]))
        )
        if spec is reference:
            diff = median = p = "—"
        else:
            diff = _useful_difference(c, counts[0])
            median = "—" if t is None else points_text(t["rooms_useful_per_seed_median_difference"])
            p = "—" if t is None else p_text(t)
        body.append(
            [
                spec["label"],
                f"{r['min_gap']:g} m",
                f"{r['seeds']} × {r['rooms']}",
                f"{100 * c['k'] / c['n']:.0f} % [{100 * lo:.0f}, {100 * hi:.0f}]",
                diff,
                q,
                median,
                p,
                f"{100 * r['pairs_useful']:.0f} %",
                f"{r['collisions_per_100m']:.1f} / {r['wanderer_collisions_per_100m']:.1f}",
                f"{r['speed']:.2f} / {r['wanderer_speed']:.2f}",
            ]
        )
    head = [
        "setting",
        "least gap",
        "seeds × rooms",
        f"seeds useful in ≥ {100 * share:.0f} % of rooms",
        f"difference from {reference['label']} (95 % Newcombe)",
        "rooms useful per seed, % (q25 / median / q75)",
        "median difference",
        "Mann-Whitney p (Holm)",
        "seed-room pairs useful",
        "collisions / 100 m: learned / wanderer (medians)",
        "speed m/s: learned / wanderer",
    ]
    return markdown_table(head, body)


def _versus(archive: Path, record: str) -> str:
    """The run-against-reference table of an archived ``report --versus`` JSON (its
    ``versus`` rows: :func:`~experiments.report.formatting.versus_markdown`)."""
    from experiments.report.formatting import versus_markdown

    rows = json.loads((archive / record).read_text()).get("versus")
    if not rows:
        raise ConfigError(f"{TABLES}: {record} holds no versus rows (report ... --versus REF)")
    return versus_markdown(rows)


def _heldout(archive: Path, record: str) -> str:
    from experiments.report.formatting import heldout_markdown

    return heldout_markdown(json.loads((archive / record).read_text())["heldout"])


def _heldout_versus(archive: Path, record: str) -> str:
    from experiments.report.formatting import heldout_versus_markdown

    return heldout_versus_markdown(json.loads((archive / record).read_text())["heldout_versus"])


def _ledger_table(archive: Path) -> str:
    from experiments.avoidance.summary import markdown_table

    head = ["record", "what", "root seed", "use", "seeds × trials", "commit", "wall time"]
    body = []
    for e in load_ledger(archive):
        link = f"[{e['name']}]({e['name']}/)" if (archive / e["name"]).is_dir() else e["name"]
        size = "—"
        if e.get("seeds") and e.get("trials"):
            size = f"{e['seeds']} × {e['trials']:,}"
        elif e.get("seeds") and e.get("env_steps"):
            size = f"{e['seeds']} × {e['env_steps']:,} env steps ({e['learner'].upper()})"
        wall = f"{e['wall_seconds']:,.0f} s" if e.get("wall_seconds") else "—"
        seed = "—" if e["root_seed"] is None else str(e["root_seed"])
        commit = (e.get("commit") or "—")[:7]
        body.append([link, e["what"], seed, e["use"], size, commit, wall])
    return markdown_table(head, body)


def _condition(archive: Path, spec: dict) -> dict:
    """The archived report's condition that ``spec`` names: its ``"run"``, else the only one,
    else the one of the record's own run (its folder's name; a report made with ``--versus``
    holds its reference's too). A sweep's record holds one condition per grid point: ``"where":
    {KEY: VALUE}`` picks the point by its grid values (the condition's label)."""
    rows = json.loads((archive / spec["record"]).read_text())["conditions"]
    where = spec.get("where")
    if where is not None:
        rows = [r for r in rows if all(r["label"].get(k) == v for k, v in where.items())]
        if not rows:
            raise ConfigError(f"{TABLES}: {spec['record']} has no condition where {where}")
    want = spec.get("run") or (None if len(rows) == 1 else Path(spec["record"]).parent.name)
    found = [r for r in rows if want is None or r["run"] == want]
    if len(found) != 1:
        more = "" if where is None else f" where {where}"
        raise ConfigError(
            f"{TABLES}: {spec['record']} holds the conditions {[r['run'] for r in rows]}{more}: "
            'name one with "run" (a sweep\'s grid point with "where")'
        )
    return found[0]


def _with_config(archive: Path, spec: dict) -> tuple[dict, dict]:
    """The archived condition ``spec`` names (:func:`_condition`) and its record's run
    configuration (``config.json``'s ``config``)."""
    cfg = json.loads((archive / Path(spec["record"]).parent / "config.json").read_text())
    return _condition(archive, spec), cfg["config"]


def _useful_difference(u: dict, r: dict) -> str:
    """The difference of two useful fractions (``{k, n}``) with Newcombe's interval, in points:
    the runs' seeds are independent samples."""
    from dcsjax.stats import newcombe_interval
    from experiments.report.formatting import points_text

    return points_text(newcombe_interval(u["k"], u["n"], r["k"], r["n"]))


def _versus_table(
    archive: Path, reference: dict, rows: list[dict], start: bool = False, stopped: bool = False
) -> str:
    """Archived runs against an archived reference, one row each (``rows``, ``reference``:
    ``{"record": NAME/report.json, "label": TEXT}``): root seed, seeds × budget, useful at
    the end with its Wilson interval and its difference from the reference's (Newcombe: the
    runs' seeds are independent samples), speed and collisions per 100 m, training collisions
    over the run and until the first passing check. Each record holds one condition. With
    ``start``: a column of the seeds useful at the check at trial 0
    (``evaluation.check_at_start``; a dash for a run without one); with ``stopped``: a column
    of the seeds that stopped learning early (``criterion.early_stop``) and the median trial
    of the check that stopped them (a dash for a run where none stopped)."""
    from experiments.avoidance.summary import markdown_table
    from experiments.report.formatting import budget, pct

    def one(spec):
        row, cfg = _with_config(archive, spec)
        return row, cfg["run"]["root_seed"]

    ref, _ = one(reference)
    head = [
        "setting",
        "root seed",
        "seeds × budget",
        "**useful at the end**",
        f"difference from {reference['label']} (95 % Newcombe)",
        "speed m/s, collisions / 100 m (medians)",
        "training collisions: whole run; until the first passing check (medians)",
    ]
    if start:
        head.insert(3, "useful at the check at trial 0")
    if stopped:
        head.append("stopped learning early (criterion.early_stop); trial of the stop (median)")
    body = []
    for spec in [reference, *rows]:
        row, seed = one(spec)
        u = row["useful_at_end"]
        diff = "—" if spec is reference else _useful_difference(u, ref["useful_at_end"])
        total, first = row["collisions_total"], row.get("collisions_to_first_check")
        cells = [
            spec["label"],
            str(seed),
            budget(row),
            f"**{pct(u)}**",
            diff,
            f"{row['speed'][1]:.2f}, {row['collisions_per_100m'][1]:.1f}",
            f"{total[1]:,.0f}; {'—' if first is None else f'{first[1]:,.0f}'}",
        ]
        if start:
            checks = row.get("checks") or [{}]
            at0 = checks[0].get("trials_median") == 0
            cells.insert(3, pct(checks[0]["useful"]) if at0 else "—")
        if stopped:
            st = row.get("stopped_early")
            cells.append("—" if st is None else f"{pct(st)}; {row['trials_to_stop'][1]:,.0f}")
        body.append(cells)
    return markdown_table(head, body)


# [decision] a baseline's hyper-parameters that change its values, not its work per env step:
# a row whose settings differ from the benchmark's in these alone is priced by the benchmark
COST_NEUTRAL = frozenset(
    {"learning_rate", "ent_coef", "vf_coef", "clip_eps", "gae_lambda", "max_grad_norm", "polyak"}
)


def _benchmarked(archive: Path, spec: dict, measured: dict | None) -> bool:
    """Whether the benchmark's entry ``measured`` timed the settings of ``spec``'s record: the
    record's baseline hyper-parameters (its ``config.json``'s ``baseline.hyper``) equal the
    benchmark's (``settings.hyper``) on every key outside :data:`COST_NEUTRAL`. An entry
    without settings (DCS: the benchmark runs the archived setting) prices every row."""
    if measured is None:
        return False
    if "settings" not in measured:
        return True
    path = archive / Path(spec["record"]).parent / "config.json"
    baseline = json.loads(path.read_text()).get("baseline") if path.is_file() else None
    if baseline is None:
        raise ConfigError(
            f"{TABLES}: {spec['record']}: the benchmark's settings need the record's baseline "
            f"settings in {path.relative_to(archive)}"
        )
    ours = baseline["hyper"]
    timed = measured["settings"]["hyper"]
    keys = (set(ours) | set(timed)) - COST_NEUTRAL
    return all(ours.get(k) == timed.get(k) for k in keys)


def _costs_table(archive: Path, reference: dict, rows: list[dict], bench: str) -> str:
    """The learners side by side with what a robot owner pays (``reference`` and ``rows`` as
    for ``versus_table``, ``bench``: an archived :mod:`experiments.bench.learners` JSON): seeds
    × budget, useful at the end and its difference from the reference (Newcombe), speed and
    collisions, the seeds that passed a periodic check, the env steps and training collisions
    until the first passing one and the collisions over the run (medians), the throughput with
    learning, parameters and state per seed from the benchmark, and the training time until the
    first passing check at that throughput (dashes for a row whose settings the benchmark did
    not time: :func:`_benchmarked`). [decision] That time is the env steps until the
    check over the benchmark's env steps per second, one after the other on one machine at one
    seed count, for every learner alike: a run's own clock also holds its checks and whatever
    shared the machine."""
    from experiments.avoidance.summary import markdown_table
    from experiments.report.formatting import budget, pct

    bench_rec = json.loads((archive / bench).read_text())
    measured, bench_seeds = bench_rec["learners"], int(bench_rec["seeds"])
    ref = _condition(archive, reference)
    head = [
        "learner",
        "seeds × budget",
        "**useful at the end**",
        f"difference from {reference['label']} (95 % Newcombe)",
        "speed m/s, collisions / 100 m (medians)",
        "seeds that passed a check",
        "env steps until the first passing check (median)",
        "training collisions: until it; whole run (medians)",
        "env steps / s with learning, all seeds (benchmark)",
        "training time until the first passing check at that rate",
        "parameters; training state per seed",
    ]
    body = []
    for spec in [reference, *rows]:
        row = _condition(archive, spec)
        u = row["useful_at_end"]
        diff = "—" if spec is reference else _useful_difference(u, ref["useful_at_end"])
        # a row whose settings the benchmark did not time (e.g. another number of envs) gets
        # no throughput, time or size
        m = measured.get(row["learner"])
        m = m if _benchmarked(archive, spec, m) else None
        steps = row.get("env_steps_to_first_check")
        first, total = row.get("collisions_to_first_check"), row["collisions_total"]
        per_seed = m and m["env_steps_per_second_median"] / bench_seeds  # one seed's rate
        f = row["first_check_passed"]
        body.append(
            [
                spec["label"],
                budget(row),
                f"**{pct(u)}**",
                diff,
                f"{row['speed'][1]:.2f}, {row['collisions_per_100m'][1]:.1f}",
                f"{f['k']} of {f['n']}",
                "—" if steps is None else f"{steps[1]:,.0f}",
                f"{'—' if first is None else f'{first[1]:,.0f}'}; {total[1]:,.0f}",
                "—" if not m else f"{m['env_steps_per_second_median']:,.0f}",
                "—" if not m or steps is None else f"{steps[1] / per_seed:,.0f} s",
                "—"
                if not m
                else f"{m['parameters_per_seed']:,}; {m['state_bytes_per_seed'] / 1e3:,.0f} kB",
            ]
        )
    return markdown_table(head, body)


def _capacity_table(archive: Path, reference: dict, rows: list[dict], bench: str) -> str:
    """Runs that differ from the reference in ``controller.n_max`` alone (``reference`` and
    ``rows`` as for ``versus_table``; ``bench``: an archived ``python -m experiments.bench.train
    --n-max ...`` JSON): each capacity's useful fraction at the end with its difference from the
    reference's (Newcombe), speed and collisions, the units at the end, and what the capacity
    costs per step in the benchmark (ns per agent-step and its ratio to the reference's
    capacity, the agent's state per seed). [decision] The step's cost comes from the benchmark,
    the capacities timed in alternating rounds in one process, not from the runs' own clocks,
    which ran at different times beside other work."""
    from experiments.avoidance.summary import markdown_table
    from experiments.report.formatting import budget, pct

    scans = json.loads((archive / bench).read_text())["capacity"]
    scan = {r["n_max"]: r for r in scans[0]["rows"]}  # the benchmark's first seed count

    def one(spec):
        row, c = _with_config(archive, spec)
        return row, c["run"]["root_seed"], c["controller"]["n_max"]

    ref, _, ref_n = one(reference)
    if ref_n not in scan:
        raise ConfigError(f"{TABLES}: {bench} has no row for the reference's n_max = {ref_n}")
    head = [
        "`controller.n_max`",
        "root seed",
        "seeds × budget",
        "**useful at the end**",
        f"difference from {reference['label']} (95 % Newcombe)",
        "speed m/s, collisions / 100 m (medians)",
        "units at the end (median)",
        f"step cost, ns per agent-step (× n_max {ref_n}'s)",
        "agent state per seed",
    ]
    body = []
    for spec in [reference, *rows]:
        row, seed, n = one(spec)
        u = row["useful_at_end"]
        diff = "—" if spec is reference else _useful_difference(u, ref["useful_at_end"])
        b = scan.get(n)
        cost = "—"
        if b is not None:
            ratio = b["ns_per_agent_step"] / scan[ref_n]["ns_per_agent_step"]
            cost = f"{b['ns_per_agent_step']:,.0f} (×{ratio:.2f})"
        body.append(
            [
                f"{n} ({spec['label']})",
                str(seed),
                budget(row),
                f"**{pct(u)}**",
                diff,
                f"{row['speed'][1]:.2f}, {row['collisions_per_100m'][1]:.1f}",
                f"{row['units'][1]:.0f}",
                cost,
                "—" if b is None else f"{b['agent_bytes_per_seed'] / 1e3:,.1f} kB",
            ]
        )
    return markdown_table(head, body)


def _headline(archive: Path, rows: list[dict]) -> str:
    """The README's headline table: one row per archived condition (``{"record", "label",
    "link"}``: the row's setting, and the reference-style link of its full record), its seeds,
    learned and useful at the end (Wilson intervals; the useful fraction in bold where the spec
    says ``"bold": true``), speed and collisions per 100 m (medians over seeds); a spec with
    ``"wanderer": true`` gives the hand-coded wanderer's row from that record's episodes."""
    from experiments.avoidance.summary import markdown_table
    from experiments.report.formatting import pct

    head = [
        "setting, 10,000 trials per seed",
        "seeds",
        "learned at end",
        "useful at end",
        "speed, collisions / 100 m",
        "full record",
    ]
    body = []
    for spec in rows:
        row = _condition(archive, spec)
        link = f"[results][{spec['link']}]"
        if spec.get("wanderer"):
            w = row["wanderer"]
            sc = f"{w['speed'][1]:.2f} m/s, {w['collisions_per_100m'][1]:.1f}"
            body.append([spec["label"], "—", "—", "—", sc, link])
            continue
        useful = pct(row["useful_at_end"])
        # a standing robot's speed keeps a third digit; collisions of 10 or more lose the tenth
        sp, c = row["speed"][1], row["collisions_per_100m"][1]
        sc = f"{sp:.{2 if sp >= 0.1 else 3}f} m/s, {c:.{1 if c < 10 else 0}f}"
        bold = f"**{useful}**" if spec.get("bold") else useful
        body.append([spec["label"], str(row["seeds"]), pct(row["learned_at_end"]), bold, sc, link])
    return markdown_table(head, body).replace("|---|---|---|", "|---|---:|---|", 1)


def _prior_networks(archive: Path, rows: list[dict]) -> str:
    """Runs of several pre-trained networks (``controller.pretrain_networks``), one row each
    (``{"record": NAME/report.json, "label": TEXT}``): how many networks the seeds started
    from and the seeds per network, and at the check at trial 0 and at the end the networks
    with at least one useful seed and the spread of the per-network fraction of seeds useful
    (min / median / max): whether "before learning" depends on which network a seed got."""
    import numpy as np

    from experiments.avoidance.summary import markdown_table

    def spread(per, key):
        if any(key not in n for n in per):
            return "—"
        f = np.array([n[key] for n in per])
        lo, mid, hi = (100 * v for v in (f.min(), np.median(f), f.max()))
        return f"{int((f > 0).sum())} of {len(f)}; {lo:.0f} / {mid:.0f} / {hi:.0f} %"

    head = [
        "setting",
        "networks (seeds each: min–max)",
        "useful at the check at trial 0: networks with a useful seed; "
        "share per network (min / median / max)",
        "useful at the end: networks with a useful seed; share per network (min / median / max)",
    ]
    body = []
    for spec in rows:
        row = _condition(archive, spec)
        per = row.get("by_prior_network")
        if not per:
            raise ConfigError(
                f"{TABLES}: {spec['record']} is not a run of several pre-trained networks "
                "(no by_prior_network: controller.pretrain_networks = 1, or archived before it)"
            )
        seeds = [n["seeds"] for n in per]
        body.append(
            [
                spec["label"],
                f"{len(per)} ({min(seeds)}–{max(seeds)})",
                spread(per, "useful_at_start"),
                spread(per, "useful_at_end"),
            ]
        )
    return markdown_table(head, body)


RENDERERS: dict[str, Callable[..., str]] = {
    "versus_table": _versus_table,
    "capacity_table": _capacity_table,
    "costs_table": _costs_table,
    "condition_card": _condition_card,
    "rooms_summary": _rooms_summary,
    "rooms_versus": _rooms_versus,
    "heldout": _heldout,
    "heldout_versus": _heldout_versus,
    "versus": _versus,
    "prior_networks": _prior_networks,
    "headline": _headline,
    "ledger": _ledger_table,
}


def load_tables(archive: Path) -> dict[str, dict]:
    """``results/tables.json``: KEY -> ``{"render": NAME, **arguments}``, checked."""
    tables = json.loads((Path(archive) / TABLES).read_text())
    for key, spec in tables.items():
        if spec.get("render") not in RENDERERS:
            raise ConfigError(
                f"{TABLES}: {key}.render = {spec.get('render')!r}: expected one of "
                f"{', '.join(RENDERERS)}"
            )
    return tables


def render(archive: Path, spec: dict) -> str:
    args = {k: v for k, v in spec.items() if k != "render"}
    return RENDERERS[spec["render"]](Path(archive), **args).rstrip("\n")


def blocks(text: str, where: str = "") -> list[tuple[str, int, int]]:
    """The generated blocks of a Markdown text: ``(key, first line, end line)`` (0-based line
    numbers of the block's content, end exclusive). A start without its end, or an end without
    a start, is an error naming the line."""
    out, lines, open_at = [], text.split("\n"), None
    for i, line in enumerate(lines):
        m = START.match(line)
        if m:
            if open_at is not None:
                raise ConfigError(f"{where}:{i + 1}: a generated block starts inside another")
            open_at, key = i, m.group("key")
        elif line == END:
            if open_at is None:
                raise ConfigError(f"{where}:{i + 1}: {END} without its start")
            out.append((key, open_at + 1, i))
            open_at = None
    if open_at is not None:
        raise ConfigError(f"{where}:{open_at + 1}: a generated block is not closed ({END})")
    return out


def regenerate(text: str, archive: Path, tables: dict, where: str = "") -> tuple[str, list[str]]:
    """``text`` with every generated block rendered again, and the keys of the blocks that
    changed."""
    lines = text.split("\n")
    changed = []
    for key, lo, hi in reversed(blocks(text, where)):
        if key not in tables:
            raise ConfigError(f"{where}:{lo}: generated block {key!r} is not in {TABLES}")
        new = render(archive, tables[key]).split("\n")
        if lines[lo:hi] != new:
            changed.append(key)
            lines[lo:hi] = new
    return "\n".join(lines), changed[::-1]


def doc_files(root: Path) -> list[Path]:
    return sorted({p for g in DOC_GLOBS for p in Path(root).glob(g)})


def check(root: Path, write: bool = False) -> list[str]:
    """Every generated block of the docs under ``root`` against the archive
    ``root/results``: the blocks that differ (``file: key``), rewritten with ``write``. Every
    table of the archive must be used by some block."""
    archive = Path(root) / "results"
    tables = load_tables(archive)
    differ, used = [], set()
    for path in doc_files(root):
        text = path.read_text()
        rel = str(path.relative_to(root))
        used |= {k for k, _, _ in blocks(text, rel)}
        new, changed = regenerate(text, archive, tables, rel)
        differ += [f"{rel}: {k}" for k in changed]
        if write and changed:
            atomic_write_text(path, new)
    unused = sorted(set(tables) - used)
    if unused:
        raise ConfigError(f"{TABLES}: no doc shows {', '.join(unused)}")
    return differ


def _difficulty(root: Path, out: Path | None, specs: list[str]) -> Path:
    """``--difficulty``: the rooms summaries of ``specs`` (``RECORD=LABEL``, records relative
    to the archive: a rooms ``--json`` summary, or a report whose ``heldout`` rows are one
    run's levels) drawn by :func:`experiments.report.drawing.write_difficulty`."""
    from experiments.report.drawing import write_difficulty

    if out is None or not specs:
        raise ConfigError("--difficulty FILE needs RECORD=LABEL arguments, and they need it")
    curves = []
    for spec in specs:
        record, sep, label = spec.partition("=")
        if not sep or not label:
            raise ConfigError(f"{spec!r}: give RECORD=LABEL, e.g. NAME/heldout.json='a label'")
        rec = json.loads((Path(root) / "results" / record).read_text())
        if "summary" not in rec and not rec.get("heldout"):
            raise ConfigError(f"{record}: neither a rooms summary nor a report with held-out rows")
        curves.append((label, rec["summary"] if "summary" in rec else rec["heldout"]))
    return write_difficulty(curves, out)


def main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser(
        prog="python -m experiments.report.archive",
        description="Check (default) or rewrite (--write; make tables) the docs' tables "
        "generated from the archive results/.",
    )
    ap.add_argument("--root", type=Path, default=Path("."), help="the repository root")
    ap.add_argument("--write", action="store_true", help="rewrite the blocks that differ")
    ap.add_argument(
        "--difficulty",
        type=Path,
        metavar="FILE",
        help="instead: draw the difficulty curves of the archived rooms summaries given as "
        "RECORD=LABEL (e.g. prior2-scratch/heldout.json='from scratch') into FILE",
    )
    ap.add_argument("curves", nargs="*", metavar="RECORD=LABEL", help="with --difficulty")
    args = ap.parse_args(argv)
    try:
        if args.difficulty is not None or args.curves:
            print(f"difficulty curves: {_difficulty(args.root, args.difficulty, args.curves)}")
            return 0
        differ = check(args.root, write=args.write)
    except (ConfigError, OSError, KeyError, json.JSONDecodeError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    for d in differ:
        print(("rewritten: " if args.write else "differs from the archive: ") + d)
    return 1 if differ and not args.write else 0


if __name__ == "__main__":
    sys.exit(main())
