"""The report's figures: the threshold profiles of its conditions
(``python -m experiments.report … --profiles FILE``, drawn with :func:`dcsjax.plots.profile`)
and their learning curves against env steps (``--curves FILE``, :func:`dcsjax.plots.band`)."""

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
