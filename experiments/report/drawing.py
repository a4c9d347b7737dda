"""The report's figures: the threshold profiles of its conditions
(``python -m experiments.report … --profiles FILE``, drawn with :func:`dcsjax.plots.profile`),
their learning curves against env steps (``--curves FILE``, :func:`dcsjax.plots.band`), and
the difficulty curves of archived rooms summaries (``python -m experiments.report.archive
--difficulty FILE RECORD=LABEL …``, :func:`write_difficulty`)."""

from __future__ import annotations

from pathlib import Path

from experiments.report.formatting import name


def write_profiles(rows: list[dict], path: Path) -> Path:
    """Two panels: the fraction of seeds useful at the end over the speed threshold and over the
    collision threshold (:func:`experiments.report.tables.profiles`), one line and Wilson band
    per condition, the goal's thresholds marked. Returns ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dcsjax import plots

    rows = [r for r in rows if "profiles" in r]
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2), layout="constrained", sharey=True)
    for r in rows:
        plots.profile(
            r["profiles"]["speed"], label=name(r), xlabel="speed threshold (m/s)", ax=axes[0]
        )
        plots.profile(
            r["profiles"]["collisions_per_100m"],
            label=name(r),
            xlabel="collision threshold (per 100 m)",
            ax=axes[1],
        )
    if rows:
        g = rows[0]["goal"]
        axes[0].axvline(g["speed"], color="0.5", ls="--", lw=1)
        axes[1].axvline(g["collisions_per_100m"], color="0.5", ls="--", lw=1)
        axes[0].set_title(f"useful at the end, ≤ {g['collisions_per_100m']:g} collisions / 100 m")
        axes[1].set_title(f"useful at the end, ≥ {g['speed']:g} m/s")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_curves(rows: list[dict], path: Path) -> Path:
    """Two panels against env steps per seed, one line and band per condition (DCS and
    baselines alike, :func:`experiments.report.tables.curves`): the fraction of seeds whose last
    periodic check met the criterion (95 % Wilson band), and the training collisions so far
    (median, IQR band). Returns ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dcsjax import plots

    rows = [r for r in rows if r.get("curves")]
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2), layout="constrained", sharex=True)
    panels = (
        ("passing", "fraction of seeds passing the periodic check"),
        ("collisions", "training collisions so far (median, IQR band)"),
    )
    for r in rows:
        for ax, (key, ylabel) in zip(axes, panels):
            plots.band(
                r["curves"][key], label=name(r), xlabel="env steps per seed", ylabel=ylabel, ax=ax
            )
    axes[0].set_ylim(-0.02, 1.02)
    axes[0].set_title("the periodic check (mean action, test world; 95 % Wilson band)")
    axes[1].set_title("what learning costs in collisions")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def difficulty_curve(summary: list[dict], share: float = 0.9) -> dict:
    """A rooms summary's levels (``experiments.avoidance.rooms`` ``--json``'s ``summary``, or
    a report's ``heldout`` rows at that ``share``) as a curve against the least gap: the
    fraction of seeds useful in at least ``share`` of a level's rooms and its 95 % Wilson
    interval, in :func:`dcsjax.plots.band`'s keys, the levels in the order of their gaps."""
    import numpy as np

    from dcsjax.stats import wilson_interval
    from experiments.report.tables import useful_in_share

    rows = sorted(summary, key=lambda r: r["min_gap"])
    ks, ns = zip(*(useful_in_share(r, share) for r in rows))
    bands = [wilson_interval(k, n) for k, n in zip(ks, ns)]
    return {
        "grid": np.array([r["min_gap"] for r in rows], np.float64),
        "mid": np.array([k / n for k, n in zip(ks, ns)]),
        "low": np.array([b[0] for b in bands]),
        "high": np.array([b[1] for b in bands]),
    }


def write_difficulty(curves: list[tuple[str, list[dict]]], path: Path, share: float = 0.9) -> Path:
    """The difficulty curves of rooms summaries, one line and Wilson band per ``(label,
    summary)``: the fraction of seeds useful in at least ``share`` of the rooms against the
    least gap, with the robot's turning circle (1.06 m) and the goal (90 % of the seeds)
    marked. Returns ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dcsjax import plots

    fig, ax = plt.subplots(figsize=(6.4, 4.2), layout="constrained")
    for label, summary in curves:
        plots.band(
            difficulty_curve(summary, share),
            label=label,
            xlabel="least gap between obstacles (m)",
            ylabel=f"seeds useful in ≥ {100 * share:.0f} % of the rooms",
            ax=ax,
        )
        ax.lines[-1].set_marker("o")
    ax.axvline(1.06, color="0.5", ls=":", lw=1, label="the robot turns on the spot: 1.06 m")
    ax.axhline(0.9, color="0.5", ls="--", lw=1, label="the goal: 90 % of the seeds")
    ax.legend(fontsize=8)
    ax.set_ylim(-0.02, 1.02)
    ax.set_title("held-out rooms: the difficulty curve (95 % Wilson band)", fontsize=10)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
