"""The settling report in Markdown: the conditions' table with the cost of learning, the
periodic checks, the comparisons with a reference and realistic vs idealized sonar
(:func:`markdown`, of :func:`experiments.report.tables.record`'s rows), and the interim
report of runs that have not finished (:func:`interim_markdown`, of
:func:`experiments.report.unfinished.interim`'s rows). The tables themselves:
:func:`experiments.avoidance.summary.markdown_table`."""

from __future__ import annotations

import numpy as np

from experiments.avoidance.summary import markdown_table
from experiments.report.tables import GOAL_COLLISIONS, GOAL_SPEED


def pct(f: dict) -> str:
    """``12 % [8, 17]``; one decimal below 10 % (1 of 256 seeds is 0.4 %, not 0 %)."""
    lo, hi = f["wilson95"]
    nd = 1 if 0 < f["fraction"] < 0.1 or 0 < hi < 0.1 else 0
    return f"{100 * f['fraction']:.{nd}f} % [{100 * lo:.{nd}f}, {100 * hi:.{nd}f}]"


def points_text(d) -> str:
    """A difference of fractions ``[value, low, high]`` in percentage points."""
    return f"{100 * d[0]:+.0f} points [{100 * d[1]:+.0f}, {100 * d[2]:+.0f}]"


def p_text(row) -> str:
    """A Mann-Whitney p-value with its Holm adjustment over the table (when there is one)."""
    p = f"{row['mann_whitney_p']:.2g}"
    return p + (f" ({row['mann_whitney_p_holm']:.2g})" if "mann_whitney_p_holm" in row else "")


def _interval(e, fmt="{:.2f}") -> str:
    """``value [low, high]`` of ``[value, low, high]``."""
    return (fmt + " [" + fmt + ", " + fmt + "]").format(*e)


def _training_cells(t: dict | None) -> list[str]:
    """The cost table's throughput, parameters and state per seed (dashes where the run has
    no record of them)."""
    if t is None:
        return ["—"] * 3
    return [
        f"{t['env_steps_per_second']:,.0f}",
        f"{t['parameters_per_seed']:,}",
        f"{t['state_bytes_per_seed'] / 1e3:,.0f} kB",
    ]


def _med(q, fmt="{:.2f}") -> str:
    return "—" if q is None else (fmt + " [" + fmt + ", " + fmt + "]").format(q[1], q[0], q[2])


def name(label: dict) -> str:
    """``run: sonar, progress p[, init][, other grid values]`` (``label``: a condition's label
    or its row)."""
    label = label.get("label", label)
    learner = f"{label['learner'].upper()}, " if "learner" in label else ""
    out = f"{label['run']}: {learner}{label['sonar']}, progress {label['progress']:g}"
    if label.get("init", "eq16") != "eq16":
        out += f", {label['init']}"
    rest = [
        f"{k} {v:g}" if isinstance(v, float) else f"{k} {v}"
        for k, v in label.items()
        if k not in ("run", "sonar", "progress", "init", "learner")
    ]
    return ", ".join([out, *rest])


def pick_checks(n: int, at_most: int) -> list[int]:
    """Up to ``at_most`` of ``n`` checks' indices, evenly spaced from the first to the last."""
    if at_most <= 0 or n == 0:
        return []
    if at_most == 1:
        return [n - 1]
    return sorted({int(i) for i in np.round(np.linspace(0, n - 1, min(n, at_most)))})


def _quartiles(q, fmt="{:,.0f}") -> str:
    return "—" if q is None else " / ".join(fmt.format(x) for x in q)


# the thresholds of the profiles the report's table shows (the record holds all of them)
PROFILE_COLUMNS = {
    "speed": (0.1, 0.2, 0.3, 0.4),
    "collisions_per_100m": (1.0, 2.0, 5.0, 10.0, 20.0),
}


def profiles_markdown(rows: list[dict]) -> str:
    """The rows' threshold profiles (:func:`experiments.report.tables.profiles`) at a few
    thresholds each, as one table; "" when no row has them."""
    rows = [r for r in rows if "profiles" in r]
    if not rows:
        return ""
    head = ["condition"]
    head += [f"≥ {t:g} m/s" for t in PROFILE_COLUMNS["speed"]]
    head += [f"≤ {t:g} / 100 m" for t in PROFILE_COLUMNS["collisions_per_100m"]]
    body = []
    for r in rows:
        cells = [name(r)]
        for key, ts in PROFILE_COLUMNS.items():
            p = r["profiles"][key]
            at = dict(zip(p["threshold"], p["fraction"]))
            cells += [f"{100 * at[t]:.0f} %" if t in at else "—" for t in ts]
        body.append(cells)
    return markdown_table(head, body)


def budget(row: dict) -> str:
    """``128 × 10000`` (seeds × trials) for a DCS run, ``32 × 2,160,000 env steps`` (the median
    per seed) for a baseline."""
    if row.get("trials") is not None:
        return f"{row['seeds']} × {row['trials']}"
    return f"{row['seeds']} × {row['env_steps'][1]:,.0f} env steps"


def _pct_or_dash(f) -> str:
    return "—" if f is None else pct(f)


def _last_k(row: dict) -> str:
    """What the row's lasting pass is. Records written before ``lasting_checks`` existed have
    none: their lasting pass was a final streak of any length, the last check alone included."""
    k = row.get("lasting_checks", 1)
    if k > 1:
        return f"the last {k} checks or more all pass"
    return "any final streak of passing checks"


def condition_card(row: dict, title: str, column: str = "value") -> str:
    """One condition of :func:`experiments.report.tables.record` as a two-column Markdown
    table (the headline tables of ``docs/results.md`` are these cards of the stored records):
    useful and learned at the end, the lasting pass, the final evaluation's speed and
    collisions beside the wanderer's, diverged and trapped seeds, units, the last 10 % of
    training and the training collisions. ``title``, ``column``: the two headers."""
    w, t = row["wanderer"], row.get("train_last10")
    first = row.get("collisions_to_first_check")
    lines = [
        ("**useful at the end** (≥ 0.2 m/s, ≤ 5 / 100 m)", f"**{pct(row['useful_at_end'])}**"),
        (
            f"useful at the end *and* a lasting pass at the periodic checks ({_last_k(row)})",
            pct(row["useful_and_lasting"]) if "useful_and_lasting" in row else "—",
        ),
        (
            "learned at the end (the criterion, ≥ 0.1 m/s); with sampled actions",
            f"{pct(row['learned_at_end'])}; {pct(row['learned_sampled'])}",
        ),
        (
            "lasting pass; trials to it (quartiles)",
            f"{pct(row['lasting'])}; {_quartiles(row.get('trials_to_lasting_check'))}"
            if "lasting" in row
            else "—",
        ),
        ("speed, test world, mean action (median [IQR])", f"{_med(row['speed'])} m/s"),
        (
            "collisions per 100 m, test world, mean action",
            _med(row["collisions_per_100m"], "{:.1f}"),
        ),
        (
            "the wanderer on the same episodes (median speed, collisions per 100 m)",
            f"{w['speed'][1]:.2f} m/s, {w['collisions_per_100m'][1]:.1f}",
        ),
        (
            "diverged; trapped",
            f"{_pct_or_dash(row.get('diverged'))}; {_pct_or_dash(row.get('trapped'))}",
        ),
        ("units at the end (median [IQR])", _med(row.get("units"), "{:.0f}")),
        (
            "training, last 10 % of trials: speed, collisions per 100 m (medians)",
            "—" if t is None else f"{t['speed'][1]:.2f} m/s, {t['collisions_per_100m'][1]:.1f}",
        ),
        (
            "training collisions over the whole run (median [IQR]); until the first passing "
            "check (seeds that passed one)",
            f"{_med(row['collisions_total'], '{:,.0f}')}; {_med(first, '{:,.0f}')}",
        ),
    ]
    return markdown_table([title, column], [[a, b] for a, b in lines])


def checks_markdown(rows: list[dict], at_most: int = 10) -> str:
    """The periodic checks of each condition that made them, up to ``at_most`` per condition
    (:func:`pick_checks`); empty when none did."""
    body = []
    for r in rows:
        cs = r.get("checks") or []
        for i in pick_checks(len(cs), at_most):
            c = cs[i]
            body.append(
                [
                    name(r),
                    f"{c['check']} ({c['trials_median']:,.0f})",
                    f"{c['meets']['n']}",
                    pct(c["meets"]),
                    pct(c["useful"]),
                    _med(c["speed"]),
                    _med(c["collisions_per_100m"], "{:.1f}"),
                ]
            )
    if not body:
        return ""
    head = [
        "condition",
        "check (median trial)",
        "seeds",
        "criterion met",
        "useful",
        "speed m/s, median [IQR]",
        "collisions / 100 m, median [IQR]",
    ]
    return markdown_table(head, body)


def interim_markdown(rows: list[dict], at_most: int = 10) -> str:
    """The trials done and up to ``at_most`` periodic checks per condition of
    :func:`experiments.report.unfinished.interim`'s rows."""
    body = [
        [
            name(r),
            f"{r['seeds']}",
            "/".join(f"{x:,.0f}" for x in r["trials_done"]) + f" of {r['trials']:,}",
            f"{r['chunk']}",
        ]
        for r in rows
    ]
    text = "*Interim* (not finished: no final evaluation yet; from the checkpoints):\n\n"
    text += markdown_table(
        ["condition", "seeds", "trials done (min/median/max)", "last chunk"], body
    )
    table = checks_markdown(rows, at_most)
    text += "\n\n" + (
        "*Periodic checks so far* (mean action, test world, the seeds still training):\n\n" + table
        if table
        else "No periodic checks (evaluation.check_episodes = 0)."
    )
    return text


def _pair_name(a: dict, b: dict) -> str:
    """``run: realistic vs ideal, progress p[, …]`` (``run_a vs run_b: …`` for two runs)."""
    runs = a["run"] if a["run"] == b["run"] else f"{a['run']} vs {b['run']}"
    return name({**a, "run": runs, "sonar": f"{a['sonar']} vs {b['sonar']}"})


def heldout_markdown(rows: list[dict]) -> str:
    """The held-out rooms of :func:`experiments.report.tables.heldout` as a Markdown table."""
    if not rows:
        return ""
    body = [
        [
            name(r),
            f"{r['min_gap']:g} m",
            f"{r['seeds']} × {r['rooms']}",
            pct(r["seeds_useful_in_share"]),
            _quartiles([100 * x for x in r["rooms_useful_per_seed"]], "{:.0f}"),
            f"{100 * r['pairs_useful']:.0f} %",
            "{:.1f} / {:.1f}".format(*r["collisions_per_100m"]),
            "{:.2f} / {:.2f}".format(*r["speed"]),
            "{:.0f} / {:.0f}".format(*r["mean_coverage"]),
        ]
        for r in rows
    ]
    share = rows[0]["share"]
    return markdown_table(
        [
            "condition",
            "least gap",
            "seeds × rooms",
            f"seeds useful in ≥ {100 * share:.0f} % of rooms",
            "rooms useful per seed, % (q25 / median / q75)",
            "seed-room pairs useful",
            "collisions / 100 m: learned / wanderer (medians)",
            "speed m/s: learned / wanderer",
            "coverage (cells): learned / wanderer",
        ],
        body,
    )


def heldout_versus_markdown(rows: list[dict]) -> str:
    """:func:`experiments.report.tables.heldout_versus` rows as a Markdown table."""
    if not rows:
        return ""
    share = rows[0]["share"]
    body = [
        [
            f"{name(v['a'])} vs {name(v['reference'])}",
            f"{v['min_gap']:g} m",
            str(v["rooms"]),
            points_text(v["seeds_useful_in_share_difference"]),
            points_text(v["rooms_useful_per_seed_median_difference"]),
            p_text(v),
        ]
        for v in rows
    ]
    return markdown_table(
        [
            "held-out rooms: run vs reference",
            "least gap",
            "rooms (both)",
            f"seeds useful in ≥ {100 * share:.0f} % of rooms: difference (95 % Newcombe)",
            "rooms useful per seed: median difference",
            "Mann-Whitney p (Holm)",
        ],
        body,
    )


def versus_markdown(rows: list[dict]) -> str:
    """The runs against their reference (``report --versus``,
    :func:`experiments.report.tables.versus`): the differences of the learned and useful
    fractions (Newcombe), the median difference of the training collisions over the run with
    its bootstrap interval, P(fewer), and the Mann-Whitney p of those collisions with Holm's
    correction over the rows."""
    lines = []
    for v in rows:
        lines.append(
            [
                f"{name(v['a'])} vs {name(v['reference'])}",
                points_text(v["learned_difference"]),
                points_text(v["useful_difference"]),
                _interval(v["collisions_total_median_difference"], "{:+.0f}"),
                _interval(v["p_fewer_collisions_total"]),
                p_text(v),
            ]
        )
    return markdown_table(
        [
            "condition vs reference",
            "learned at end: difference (95 % Newcombe)",
            "useful at end: difference",
            "training collisions: median difference",
            "P(fewer training collisions)",
            "Mann-Whitney p (Holm)",
        ],
        lines,
    )


def markdown(
    rows: list[dict],
    effects: list[dict],
    versus_rows: list[dict] = (),
    checks: int = 0,
    heldout_rows: list[dict] = (),
    heldout_versus_rows: list[dict] = (),
) -> str:
    head = [
        "condition",
        "seeds × budget",
        "learned at end (mean action)",
        "sampled actions",
        "useful at end",
        "lasting check"
        + "".join({f" ({_last_k(r)})": 0 for r in rows if "lasting" in r})
        + "; trials to it (q25/median/q75)",
        "speed m/s, median [IQR]",
        "collisions / 100 m, median [IQR]",
        "wanderer: speed, collisions / 100 m",
        "diverged",
        "trapped",
        "units",
        "training, last 10 %: speed, collisions / 100 m",
    ]
    body = []
    for r in rows:
        if "lasting" in r:
            q = r["trials_to_lasting_check"]
            tq = "—" if q is None else "/".join(f"{x:.0f}" for x in q)
            lasting = f"{pct(r['lasting'])}; {tq}"
        else:
            lasting = "—"
        w = r["wanderer"]
        t = r.get("train_last10")
        body.append(
            [
                name(r),
                budget(r),
                pct(r["learned_at_end"]),
                pct(r["learned_sampled"]),
                pct(r["useful_at_end"]),
                lasting,
                _med(r["speed"]),
                _med(r["collisions_per_100m"], "{:.1f}"),
                f"{w['speed'][1]:.2f}, {w['collisions_per_100m'][1]:.1f}",
                _pct_or_dash(r.get("diverged")),
                _pct_or_dash(r.get("trapped")),
                "—" if r.get("units") is None else f"{r['units'][1]:.0f}",
                "—" if t is None else f"{t['speed'][1]:.2f}, {t['collisions_per_100m'][1]:.1f}",
            ]
        )
    text = (
        "*Primary metric*: useful at the end (below), and on held-out rooms the seeds useful in "
        "≥ 90 % of a least gap's rooms; differences of these fractions carry Newcombe "
        "intervals. Every p-value is secondary and Holm-adjusted over its own table.\n\n"
    ) + markdown_table(head, body)
    g = rows[0]["goal"] if rows else {"speed": GOAL_SPEED, "collisions_per_100m": GOAL_COLLISIONS}
    text += (
        f"\n\n*Useful*: mean action, test world, >= {g['speed']:g} m/s and <= "
        f"{g['collisions_per_100m']:g} collisions per 100 m on the final evaluation."
    )
    cost = []
    for r in rows:
        f = r["first_check_passed"]
        cost.append(
            [
                name(r),
                _med(r["collisions_total"], "{:.0f}"),
                _med(r["collisions_to_first_check"], "{:.0f}"),
                _med(r.get("env_steps_to_first_check"), "{:,.0f}"),
                _med(r.get("seconds_to_first_check"), "{:,.0f}"),
                f"{f['k']} of {f['n']}",
                pct(r["useful_and_lasting"]) if "useful_and_lasting" in r else "—",
                *_training_cells(r.get("training")),
            ]
        )
    text += "\n\n" + markdown_table(
        [
            "condition",
            "training collisions, whole run: median [IQR]",
            "until the first passing check (seeds that passed one)",
            "env steps until the first passing check",
            "seconds of training until it",
            "seeds that passed a check",
            "useful at end and lasting",
            "env steps / s with learning (all seeds, this run's machine)",
            "parameters per seed",
            "training state per seed",
        ],
        cost,
    )
    table = profiles_markdown(rows)
    if table:
        text += (
            "\n\n*Threshold profiles*: the fraction of seeds useful at the end when the speed "
            "threshold moves (collisions at the goal's) and when the collision threshold moves "
            "(speed at the goal's):\n\n" + table
        )
    table = checks_markdown(rows, checks)
    if table:
        text += "\n\n*Periodic checks* (mean action, test world, the seeds still training):\n\n"
        text += table
    if versus_rows:
        text += "\n\n" + versus_markdown(versus_rows)
    if effects:
        lines = []
        for e in effects:
            lines.append(
                [
                    _pair_name(e["a"], e["b"]),
                    points_text(e["learned_difference"]),
                    points_text(e["useful_difference"]),
                    _interval(e["speed_median_difference"], "{:+.3f}"),
                    _interval(e["collisions_median_difference"], "{:+.2f}"),
                    _interval(e["p_fewer_collisions"]),
                    p_text(e),
                    "; ".join(
                        "—" if e[k] is None else str(e[k])
                        for k in ("seeds_needed_for_learned", "seeds_needed_for_useful")
                    ),
                ]
            )
        text += "\n\n" + markdown_table(
            [
                "realistic vs idealized",
                "learned at end: difference (95 % Newcombe)",
                "useful at end: difference",
                "speed m/s: median difference",
                "collisions / 100 m: median difference",
                "P(fewer collisions / 100 m)",
                "Mann-Whitney p (Holm)",
                "seeds per condition for 80 % power: learned; useful",
            ],
            lines,
        )
    if heldout_rows:
        text += (
            "\n\n*Held-out rooms* (mean action; useful in a room: the criterion and coverage "
            ">= the ratio stored with the evaluation x the wanderer's on the same episodes):\n\n"
        )
        text += heldout_markdown(heldout_rows)
    if heldout_versus_rows:
        text += "\n\n" + heldout_versus_markdown(heldout_versus_rows)
    return text
