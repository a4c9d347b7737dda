"""dcsjax.plots on synthetic Datasets of known structure: the drawn numbers (line data, interval
segments, image arrays, ECDF ends) equal independently computed statistics."""

from __future__ import annotations

import functools
import json
import re
import warnings
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import xarray as xr  # noqa: E402

from dcsjax import plots  # noqa: E402
from dcsjax.plots.metrics import bootstrap_interval  # noqa: E402
from dcsjax.stats import wilson_interval  # noqa: E402
from dcsjax.validation import ConfigError  # noqa: E402

# the experiment's time-to-event metric and its rate, as a caller builds them from the library
TTC = functools.partial(plots.censored, var="trials_to_criterion")
MET = functools.partial(plots.reached, var="trials_to_criterion")

BETA_MU = np.logspace(-4, -1, 4)  # spans 3 decades -> log scale
BETA_SIGMA = np.array([0.1, 0.2, 0.3])  # linear
N_SEED, N_TRIAL = 40, 300


def make_sweep(seed=0, *, diverged=True, reverse_mu=False):
    """A (beta_mu, beta_sigma, seed, trial) sweep: learning rises with beta_mu; at the largest
    beta_mu most seeds never meet the criterion; seeds reach different numbers of trials."""
    rng = np.random.default_rng(seed)
    shape = (BETA_MU.size, BETA_SIGMA.size, N_SEED)
    p = np.linspace(0.1, 0.9, BETA_MU.size)[:, None, None] * np.array([1.0, 0.8, 0.6])[:, None]
    learned = rng.random(shape) < p
    ttc = rng.integers(20, N_TRIAL, shape)
    p_never = np.array([0.0, 0.1, 0.3, 0.8])[:, None, None]
    ttc[rng.random(shape) < p_never] = -1
    div = np.zeros(shape, bool)
    if diverged:
        div[1, 2, :5] = True  # 5 of 40 in one cell
    t = np.arange(N_TRIAL)
    pc = 0.8 * np.exp(-t / 100.0)[None, None, None, :] * np.ones(shape + (1,))
    collided = (rng.random(shape + (N_TRIAL,)) < pc).astype(np.float32)
    reached = rng.integers(N_TRIAL // 2, N_TRIAL + 1, shape)  # trials reached per run
    collided[t[None, None, None, :] >= reached[..., None]] = np.nan
    ds = xr.Dataset(
        {
            "collided": (("beta_mu", "beta_sigma", "seed", "trial"), collided),
            "learned": (("beta_mu", "beta_sigma", "seed"), learned),
            "trials_to_criterion": (("beta_mu", "beta_sigma", "seed"), ttc),
            "diverged": (("beta_mu", "beta_sigma", "seed"), div),
            "final_units": (("beta_mu", "beta_sigma", "seed"), rng.integers(5, 60, shape)),
            "eval_speed": (("beta_mu", "beta_sigma", "seed", "eval"), rng.random(shape + (3,))),
        },
        coords={"beta_mu": BETA_MU, "beta_sigma": BETA_SIGMA},
        attrs={"grid_axes": json.dumps(["beta_mu", "beta_sigma"])},
    )
    if reverse_mu:
        ds = ds.isel(beta_mu=slice(None, None, -1))
    return ds


def make_single(seed=1, n_seed=20):
    rng = np.random.default_rng(seed)
    ttc = rng.integers(10, 200, n_seed)
    ttc[:3] = -1
    return xr.Dataset(
        {
            "collided": (("seed", "trial"), (rng.random((n_seed, 200)) < 0.3).astype(np.float32)),
            "learned": (("seed",), rng.random(n_seed) < 0.5),
            "trials_to_criterion": (("seed",), ttc),
            "diverged": (("seed",), np.zeros(n_seed, bool)),
        }
    )


@pytest.fixture(autouse=True)
def _close():
    yield
    plt.close("all")


@pytest.fixture(scope="module")
def ds():
    return make_sweep()


def _series(ax, gid="estimate"):
    return [ln for ln in ax.lines if ln.get_gid() == gid]


def _ci_segments(ax):
    return [c.get_segments() for c in ax.collections if c.get_gid() == "ci"]


def _ttc_inf(ds):
    v = ds.trials_to_criterion.values.astype(float)
    return np.where(v < 0, np.inf, v)


# ---- helpers ---------------------------------------------------------------------------------


def test_metric_over_seeds_dims_and_censoring(ds):
    da = plots.metric_over_seeds(ds, TTC)
    assert da.dims == ("beta_mu", "beta_sigma", "seed")
    np.testing.assert_array_equal(da.values, _ttc_inf(ds))
    assert da.attrs["censored_at"] == N_TRIAL
    met = plots.metric_over_seeds(ds, MET)
    assert met.dtype == bool and met.values.sum() == (ds.trials_to_criterion.values >= 0).sum()
    # censored_at=: values at or above it are not reached (a metric stored at its budget)
    at_budget = ds.assign(steps=ds.trials_to_criterion.where(ds.trials_to_criterion >= 0, N_TRIAL))
    da2 = plots.metric_over_seeds(at_budget, "steps", censored_at=N_TRIAL)
    np.testing.assert_array_equal(da2.values, _ttc_inf(ds))
    assert da2.attrs["censored_at"] == N_TRIAL
    with pytest.raises(ConfigError, match="is a rate"):
        plots.metric_over_seeds(ds, "learned", censored_at=1)
    with pytest.raises(ConfigError, match="unknown metric 'met_criterion'"):
        plots.metric_over_seeds(ds, "met_criterion")  # the library knows no experiment metric
    ev = plots.metric_over_seeds(ds, "eval_speed")  # final evaluation
    np.testing.assert_array_equal(ev.values, ds.eval_speed.values[..., -1])
    # a callable may drop grid axes; the result keeps grid order then seed
    f = plots.metric_over_seeds(ds, lambda d: d.final_units.mean("beta_sigma"))
    assert f.dims == ("beta_mu", "seed")
    bare = ds.copy()
    bare.attrs = {}  # no grid_axes attribute: inferred from the dims
    assert plots.grid_axes(bare) == ["beta_mu", "beta_sigma"]
    assert plots.grid_axes(ds.sel(beta_sigma=0.2)) == ["beta_mu"]
    assert plots.grid_axes(make_single()) == []


def test_final_mean_uses_each_runs_last_reached_trials():
    c = np.array([[1, 0, 1, 1, np.nan, np.nan], [0, 0, 0, 0, 1, 1], [np.nan] * 6], np.float32)
    ds = xr.Dataset({"collided": (("seed", "trial"), c)})
    r = plots.final_mean(ds, "collided", last=2).values
    np.testing.assert_allclose(r[:2], [1.0, 1.0])  # seed 0: trials 2,3; seed 1: trials 4,5
    assert np.isnan(r[2])
    np.testing.assert_allclose(plots.final_mean(ds, "collided", last=100).values[:2], [0.75, 1 / 3])


def test_bootstrap_ci_is_seeded_and_handles_censoring():
    v = np.arange(1.0, 41.0)
    assert bootstrap_interval(v, 3) == bootstrap_interval(v, 3)
    lo, hi = bootstrap_interval(v, 3)
    assert lo < np.median(v) < hi
    lo, hi = bootstrap_interval(np.r_[v[:10], np.full(30, np.inf)], 0)
    assert lo == np.inf and hi == np.inf  # median not reached in (almost) any resample
    lo, hi = bootstrap_interval(np.r_[v, np.full(5, np.inf)], 0)
    assert np.isfinite(lo) and not np.isnan(hi)


# ---- sensitivity -----------------------------------------------------------------------------


def test_sensitivity_rate_by_axis_points_and_wilson_bars(ds):
    ax = plots.sensitivity(ds, "beta_mu", "learned", by="beta_sigma")
    assert ax.get_xscale() == "log"
    lines, segs = _series(ax), _ci_segments(ax)
    assert len(lines) == BETA_SIGMA.size == len(segs)
    for j, (line, seg) in enumerate(zip(lines, segs)):
        k = ds.learned.values[:, j, :].sum(-1)
        np.testing.assert_allclose(line.get_xdata(), BETA_MU)
        np.testing.assert_allclose(line.get_ydata(), k / N_SEED)
        want = np.array([wilson_interval(kk, N_SEED) for kk in k])
        np.testing.assert_allclose([[s[0][1], s[1][1]] for s in seg], want)
        assert line.get_label() == f"beta_sigma={BETA_SIGMA[j]:g}"


def test_sensitivity_pools_other_axes_and_linear_scale(ds):
    ax = plots.sensitivity(ds, "beta_sigma", "learned")
    assert ax.get_ylabel().startswith("fraction learned")
    assert ax.get_xscale() == "linear"
    (line,) = _series(ax)
    k = ds.learned.values.sum(axis=(0, 2))  # pooled over beta_mu and seeds
    np.testing.assert_allclose(line.get_ydata(), k / (BETA_MU.size * N_SEED))
    assert "pooled over beta_mu" in ax.get_title()
    # where= fixes an axis instead (float values matched to 1e-6)
    ax = plots.sensitivity(ds, "beta_sigma", "learned", where={"beta_mu": 1e-3 * (1 + 1e-9)})
    np.testing.assert_allclose(_series(ax)[0].get_ydata(), ds.learned.values[1].mean(-1))
    assert plots.sensitivity(ds, "beta_mu", "learned", log=False).get_xscale() == "linear"


def test_sensitivity_censored_median_and_budget_marker(ds):
    ax = plots.sensitivity(ds, "beta_mu", TTC, censored_label="budget", reached="met")
    (line,) = _series(ax)
    want = np.median(_ttc_inf(ds).reshape(BETA_MU.size, -1), axis=1)
    assert np.isinf(want[-1]) and np.all(np.isfinite(want[:-1]))  # 80 % never met at the last
    y = line.get_ydata()
    np.testing.assert_allclose(y[:-1], want[:-1])
    assert np.isnan(y[-1])
    (tri,) = [c for c in ax.collections if c.get_gid() == "not_reached"]
    np.testing.assert_allclose(tri.get_offsets(), [[BETA_MU[-1], N_TRIAL]])
    texts = [t.get_text() for t in ax.texts]
    met = int((ds.trials_to_criterion.values[-1] >= 0).sum())
    assert f"{met}/{BETA_SIGMA.size * N_SEED} met" in texts
    (cap,) = [ln for ln in ax.lines if ln.get_label() == "budget"]  # the dashed line
    np.testing.assert_allclose(cap.get_ydata(), [N_TRIAL, N_TRIAL])
    assert ax.get_ylim()[1] == pytest.approx(1.1 * N_TRIAL)
    (seg,) = _ci_segments(ax)
    for s, m in zip(seg[:-1], want[:-1]):
        assert s[0][1] <= m <= s[1][1]
    assert seg[-1][0][1] == seg[-1][1][1] == N_TRIAL  # an all-censored interval sits at the top
    # reproducible with the same seed
    again = plots.sensitivity(ds, "beta_mu", TTC)
    np.testing.assert_array_equal(np.asarray(seg), np.asarray(_ci_segments(again)[0]))
    # generic defaults: "k/n reached", a line "censored at <value>"
    assert f"{met}/{BETA_SIGMA.size * N_SEED} reached" in [t.get_text() for t in again.texts]
    assert f"censored at {N_TRIAL}" in [ln.get_label() for ln in again.lines]
    # the same from a metric stored at its budget, with censored_at= on the plot
    at_budget = ds.assign(steps=ds.trials_to_criterion.where(ds.trials_to_criterion >= 0, N_TRIAL))
    third = plots.sensitivity(at_budget, "beta_mu", "steps", censored_at=N_TRIAL)
    np.testing.assert_array_equal(np.asarray(seg), np.asarray(_ci_segments(third)[0]))
    np.testing.assert_allclose(_series(third)[0].get_ydata(), y)


def test_sensitivity_fraction_failed_on_twin_axis(ds):
    ax = plots.sensitivity(ds, "beta_mu", "learned", by="beta_sigma", failure="diverged")
    twins = [a for a in ax.figure.axes if a is not ax]
    assert len(twins) == 1
    div = _series(twins[0], "failure")
    assert len(div) == BETA_SIGMA.size
    want = ds.diverged.values.mean(-1)  # (mu, sigma)
    for j, line in enumerate(div):
        np.testing.assert_allclose(line.get_ydata(), want[:, j])
    assert twins[0].get_ylabel() == "fraction diverged (dotted, ×)"
    ax = plots.sensitivity(ds, "beta_mu", "learned", failure="diverged", failure_label="crashed")
    assert ax.figure.axes[-1].get_ylabel() == "crashed (dotted, ×)"
    quiet = plots.sensitivity(make_sweep(diverged=False), "beta_mu", "learned", failure="diverged")
    assert len(quiet.figure.axes) == 1
    assert "no seed diverged" in [t.get_text() for t in quiet.texts]
    # no failure variable named: no twin axis, no text
    plain = plots.sensitivity(ds, "beta_mu", "learned")
    assert len(plain.figure.axes) == 1 and not plain.texts
    with pytest.raises(ConfigError, match="unknown failure variable 'divergd'.*'diverged'"):
        plots.sensitivity(ds, "beta_mu", "learned", failure="divergd")


def test_sensitivity_categorical_axis():
    rng = np.random.default_rng(5)
    learned = rng.random((2, 3, 30)) < 0.5
    ds = xr.Dataset(
        {
            "learned": (("sonar", "beta", "seed"), learned),
            "diverged": (("sonar", "beta", "seed"), np.zeros_like(learned)),
        },
        coords={"sonar": ["realistic", "ideal"], "beta": [0.5, 1.0, 1.5]},
        attrs={"grid_axes": json.dumps(["sonar", "beta"])},
    )
    ax = plots.sensitivity(ds, "sonar", "learned", by="beta")
    assert ax.get_xscale() == "linear"
    assert [t.get_text() for t in ax.get_xticklabels()] == ["realistic", "ideal"]
    for j, line in enumerate(_series(ax)):
        np.testing.assert_allclose(line.get_xdata(), [0, 1])
        np.testing.assert_allclose(line.get_ydata(), learned[:, j].mean(-1))
    with pytest.raises(ConfigError, match="categorical"):
        plots.sensitivity(ds, "sonar", "learned", log=True)
    ax = plots.heatmap(ds, "sonar", "beta", "learned", where={"sonar": ["ideal", "realistic"]})
    np.testing.assert_allclose(ax.images[0].get_array(), learned[::-1].mean(-1).T)


# ---- heatmap ---------------------------------------------------------------------------------


def test_heatmap_cells_orientation_and_ticks():
    ds = make_sweep(reverse_mu=True)  # stored descending: the plot must still sort ascending
    ax = plots.heatmap(ds, "beta_mu", "beta_sigma", "learned", failure="diverged")
    img = np.ma.filled(ax.images[0].get_array(), np.nan)
    want = ds.sortby("beta_mu").learned.values.mean(-1).T  # rows = beta_sigma, cols = beta_mu
    assert img.shape == (BETA_SIGMA.size, BETA_MU.size)
    np.testing.assert_allclose(img, want)
    assert [t.get_text() for t in ax.get_xticklabels()] == ["0.0001", "0.001", "0.01", "0.1"]
    assert [t.get_text() for t in ax.get_yticklabels()] == ["0.1", "0.2", "0.3"]
    texts = [t.get_text() for t in ax.texts]
    assert len(texts) == img.size and all(f"n={N_SEED}" in t for t in texts)
    assert f"{want[0, 0]:.2f}\nn={N_SEED}" == ax.texts[0].get_text()  # cell (y0, x0)
    assert sum("5 diverged" in t for t in texts) == 1
    assert len(ax.figure.axes) == 2  # the colorbar
    short = plots.heatmap(
        ds, "beta_mu", "beta_sigma", "learned", failure="diverged", failure_label="div."
    )
    assert sum("5 div." in t.get_text() for t in short.texts) == 1
    plain = plots.heatmap(ds, "beta_mu", "beta_sigma", "learned")  # no failure named
    assert all(t.get_text().count("\n") == 1 for t in plain.texts)


def test_heatmap_censored_cells():
    ds = make_sweep()
    ax = plots.heatmap(ds, "beta_sigma", "beta_mu", TTC, annotate=True, reached="met")
    img = ax.images[0].get_array()
    want = np.median(_ttc_inf(ds), axis=-1)  # rows = beta_mu, cols = beta_sigma
    fin = np.isfinite(want)
    np.testing.assert_allclose(np.ma.filled(img, np.nan)[fin], want[fin])
    assert np.all(np.ma.getmaskarray(img)[~fin]) and (~fin).any()
    cells = [t.get_text() for t in ax.texts if t.get_text().startswith("not reached")]
    assert len(cells) == (~fin).sum()
    n = N_SEED  # runs per cell
    for (i, j), c in zip(np.argwhere(~fin), cells):
        met = int((ds.trials_to_criterion.values[i, j] >= 0).sum())
        assert c == f"not reached\n{met}/{n} met"


# ---- learning curves -------------------------------------------------------------------------


def _moving_average_loop(x, w):
    """Trailing nan-mean over the last ``w`` trials, NaN where the trial was not reached."""
    out = np.full(x.shape, np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN windows
        for t in range(x.shape[-1]):
            out[..., t] = np.nanmean(x[..., max(0, t - w + 1) : t + 1], axis=-1)
    out[~np.isfinite(x)] = np.nan
    return out


def test_learning_curves_median_of_moving_average(ds):
    ax = plots.learning_curves(ds, "collided", window=50, by="beta_mu", where={"beta_sigma": 0.2})
    lines = _series(ax, "quantile")
    assert len(lines) == BETA_MU.size
    for i, line in enumerate(lines):
        ma = _moving_average_loop(ds.collided.values[i, 1].astype(float), 50)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            want = np.nanmedian(ma, axis=0)
        np.testing.assert_allclose(line.get_xdata(), np.arange(1, N_TRIAL + 1))
        np.testing.assert_allclose(line.get_ydata(), want, equal_nan=True)
        assert line.get_label() == f"beta_mu={BETA_MU[i]:g} (n={N_SEED})"
    assert len(ax.collections) == BETA_MU.size  # one band each


def test_learning_curves_pooling_and_limits(ds):
    ax = plots.learning_curves(ds, "collided", by="beta_sigma", q=(0.1, 0.5, 0.9))
    assert [ln.get_label() for ln in _series(ax, "quantile")] == [
        f"beta_sigma={v:g} (n={BETA_MU.size * N_SEED})" for v in BETA_SIGMA
    ]
    with pytest.raises(ConfigError, match="12 groups .* exceed max_lines=8"):
        plots.learning_curves(ds, "collided")  # 4 x 3 grid points
    assert len(_series(plots.learning_curves(ds, "collided", max_lines=12), "quantile")) == 12
    with pytest.raises(ConfigError, match=r"beta_sigma = 0.25 is not on the grid"):
        plots.learning_curves(ds, "collided", where={"beta_sigma": 0.25})
    single = plots.learning_curves(make_single(), "collided")
    assert [ln.get_label() for ln in _series(single, "quantile")] == ["all seeds (n=20)"]


# ---- distribution ----------------------------------------------------------------------------


def test_ecdf_stops_at_fraction_met(ds):
    ax = plots.distribution(ds, TTC, by="beta_mu", reached="met")
    lines = _series(ax, "ecdf")
    ttc = ds.trials_to_criterion.values
    n = BETA_SIGMA.size * N_SEED
    for i, line in enumerate(lines):
        v = ttc[i].ravel()
        met = np.sort(v[v >= 0])
        y = np.asarray(line.get_ydata())
        assert y[-1] == pytest.approx(met.size / n)
        np.testing.assert_allclose(y[1:-1], np.arange(1, met.size + 1) / n)
        np.testing.assert_allclose(np.asarray(line.get_xdata())[1:-1], met)
        assert line.get_xdata()[-1] == N_TRIAL
        never = n - met.size
        assert line.get_label().endswith(f"({never} of {n} never met)" if never else f"(n={n})")
    assert lines[-1].get_ydata()[-1] < 0.5
    assert ax.get_xscale() == "linear"  # 20..300 trials: under two decades
    assert ax.get_ylabel() == "fraction of runs ≤ x (met by x)"
    assert plots.distribution(ds, TTC, by="beta_mu", log=True).get_xscale() == "log"
    generic = _series(plots.distribution(ds, TTC, by="beta_mu"), "ecdf")
    assert generic[-1].get_label().endswith("never reached)")


def test_strip_and_violin_show_never_met():
    single = make_single()
    for kind in ("strip", "violin"):
        ax = plots.distribution(single, TTC, kind=kind)
        assert "3 of 20 never" in [t.get_text() for t in ax.texts]
        (never,) = [c for c in ax.collections if c.get_gid() == "never"]
        np.testing.assert_allclose(never.get_offsets(), [[0, 200]])
    ax = plots.distribution(single, TTC, kind="strip")
    (pts,) = [c for c in ax.collections if c.get_gid() == "runs"]
    v = single.trials_to_criterion.values
    np.testing.assert_allclose(np.sort(pts.get_offsets()[:, 1]), np.sort(v[v >= 0]))
    (med,) = [c for c in ax.collections if c.get_gid() == "median"]
    censored_median = np.median(np.where(v < 0, np.inf, v))  # never met counts as +inf
    assert med.get_segments()[0][0][1] == censored_median != np.median(v[v >= 0])
    with pytest.raises(ConfigError, match="is a rate"):
        plots.distribution(single, "learned")
    with pytest.raises(ConfigError, match="did you mean 'ecdf'"):
        plots.distribution(single, TTC, kind="ecfd")


# ---- validation ------------------------------------------------------------------------------


def test_unknown_names_say_did_you_mean(ds):
    msg = "unknown grid axis 'beta'; grid axes are beta_mu, beta_sigma (did you mean 'beta_mu'?)"
    with pytest.raises(ConfigError, match=re.escape(msg)):
        plots.heatmap(ds, "beta_mu", "beta", "learned")
    with pytest.raises(ConfigError, match="unknown variable 'colided'.*did you mean 'collided'"):
        plots.learning_curves(ds, "colided")
    with pytest.raises(ConfigError, match="unknown metric 'lerned'.*did you mean 'learned'"):
        plots.sensitivity(ds, "beta_mu", "lerned")
    with pytest.raises(ConfigError, match="unknown grid axis 'beta_sgima'.*'beta_sigma'"):
        plots.sensitivity(ds, "beta_mu", "learned", where={"beta_sgima": 0.1})
    with pytest.raises(ConfigError, match="no grid axes"):
        plots.sensitivity(make_single(), "beta_mu", "learned")
    with pytest.raises(ConfigError, match="both 'beta_mu'"):
        plots.heatmap(ds, "beta_mu", "beta_mu", "learned")


def test_returns_given_axes_and_composes(ds):
    fig, axs = plt.subplots(2, 2)
    assert plots.sensitivity(ds, "beta_mu", "learned", ax=axs[0, 0]) is axs[0, 0]
    assert plots.heatmap(ds, "beta_mu", "beta_sigma", MET, ax=axs[0, 1]) is axs[0, 1]
    assert plots.learning_curves(ds, "collided", by="beta_mu", ax=axs[1, 0]) is axs[1, 0]
    assert plots.distribution(ds, TTC, by="beta_mu", ax=axs[1, 1]) is axs[1, 1]
    fig.canvas.draw()  # renders without error under Agg


def test_the_library_knows_no_experiment_words():
    """The avoidance experiment's names reach the plots only through their arguments."""
    words = ("criterion", "diverged", "sonar", "collided", "beta_mu", "learned", "div.")
    src = Path(plots.__file__).parent
    found = [
        f"{p.name}:{i}: {w}"
        for p in sorted(src.glob("*.py"))
        for i, line in enumerate(p.read_text().splitlines(), 1)
        for w in words
        if w in line
    ]
    assert not found, found


def test_profile_draws_the_curve_and_its_band():
    import matplotlib.pyplot as plt

    from dcsjax import plots
    from dcsjax.stats import threshold_profile

    prof = threshold_profile([0.1, 0.2, 0.3, 0.4], np.linspace(0.0, 0.5, 6))
    ax = plots.profile(prof, label="setting A", xlabel="speed threshold (m/s)")
    (line,) = ax.get_lines()
    np.testing.assert_allclose(line.get_ydata(), prof["fraction"])
    band = ax.collections[0].get_paths()[0].vertices
    assert band[:, 1].min() == pytest.approx(prof["low"].min())
    assert band[:, 1].max() == pytest.approx(prof["high"].max())
    plt.close(ax.figure)
    with pytest.raises(ConfigError, match="fraction"):
        plots.profile({"threshold": [0.0]})


def test_band_draws_the_middle_line_and_the_band_between_the_outer_ones():
    import matplotlib.pyplot as plt

    from dcsjax import plots
    from dcsjax.stats import band_over

    x = np.array([[0.0, 1.0, 2.0], [0.0, 1.0, 2.0], [0.0, 1.0, 2.0]])
    y = np.array([[0.0, 1.0, 2.0], [0.0, 2.0, 4.0], [0.0, 3.0, 6.0]])
    curve = band_over(x, y, [0.0, 1.0, 2.0])
    ax = plots.band(curve, label="A", xlabel="env steps")
    (line,) = ax.get_lines()
    np.testing.assert_allclose(line.get_ydata(), [0.0, 2.0, 4.0])  # the median run
    edge = ax.collections[0].get_paths()[0].vertices
    assert edge[:, 1].max() == pytest.approx(5.0)  # the 75th percentile of 2, 4, 6
    assert ax.get_xlabel() == "env steps"
    plt.close(ax.figure)
    with pytest.raises(ConfigError, match="'mid'"):
        plots.band({"grid": [0.0], "low": [0.0], "high": [0.0]})
