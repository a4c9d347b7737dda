"""dcsjax.plots on synthetic Datasets of known structure: the drawn numbers (line data, interval
segments, image arrays, ECDF ends) equal independently computed statistics."""

from __future__ import annotations

import json
import re
import warnings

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
    da = plots.metric_over_seeds(ds, "trials_to_criterion")
    assert da.dims == ("beta_mu", "beta_sigma", "seed")
    np.testing.assert_array_equal(da.values, _ttc_inf(ds))
    assert da.attrs["budget"] == N_TRIAL
    met = plots.metric_over_seeds(ds, "met_criterion")
    assert met.dtype == bool and met.values.sum() == (ds.trials_to_criterion.values >= 0).sum()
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
    assert ax.get_xscale() == "linear"
    (line,) = _series(ax)
    k = ds.learned.values.sum(axis=(0, 2))  # pooled over beta_mu and seeds
    np.testing.assert_allclose(line.get_ydata(), k / (BETA_MU.size * N_SEED))
    assert "pooled over beta_mu" in ax.get_title()
    # where= fixes an axis instead (float values matched to 1e-6)
    ax = plots.sensitivity(ds, "beta_sigma", "learned", where={"beta_mu": 1e-3 * (1 + 1e-9)})
    np.testing.assert_allclose(_series(ax)[0].get_ydata(), ds.learned.values[1].mean(-1))
    assert plots.sensitivity(ds, "beta_mu", log=False).get_xscale() == "linear"


def test_sensitivity_censored_median_and_budget_marker(ds):
    ax = plots.sensitivity(ds, "beta_mu", "trials_to_criterion")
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
    (seg,) = _ci_segments(ax)
    for s, m in zip(seg[:-1], want[:-1]):
        assert s[0][1] <= m <= s[1][1]
    assert seg[-1][0][1] == seg[-1][1][1] == N_TRIAL  # an all-censored interval sits at the top
    # reproducible with the same seed
    again = _ci_segments(plots.sensitivity(ds, "beta_mu", "trials_to_criterion"))
    np.testing.assert_array_equal(np.asarray(seg), np.asarray(again[0]))


def test_sensitivity_fraction_diverged_on_twin_axis(ds):
    ax = plots.sensitivity(ds, "beta_mu", "learned", by="beta_sigma")
    twins = [a for a in ax.figure.axes if a is not ax]
    assert len(twins) == 1
    div = _series(twins[0], "diverged")
    want = ds.diverged.values.mean(-1)  # (mu, sigma)
    for j, line in enumerate(div):
        np.testing.assert_allclose(line.get_ydata(), want[:, j])
    quiet = plots.sensitivity(make_sweep(diverged=False), "beta_mu")
    assert len(quiet.figure.axes) == 1
    assert "no seed diverged" in [t.get_text() for t in quiet.texts]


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
    ax = plots.sensitivity(ds, "sonar", by="beta")
    assert ax.get_xscale() == "linear"
    assert [t.get_text() for t in ax.get_xticklabels()] == ["realistic", "ideal"]
    for j, line in enumerate(_series(ax)):
        np.testing.assert_allclose(line.get_xdata(), [0, 1])
        np.testing.assert_allclose(line.get_ydata(), learned[:, j].mean(-1))
    with pytest.raises(ConfigError, match="categorical"):
        plots.sensitivity(ds, "sonar", log=True)
    ax = plots.heatmap(ds, "sonar", "beta", where={"sonar": ["ideal", "realistic"]})
    np.testing.assert_allclose(ax.images[0].get_array(), learned[::-1].mean(-1).T)


# ---- heatmap ---------------------------------------------------------------------------------


def test_heatmap_cells_orientation_and_ticks():
    ds = make_sweep(reverse_mu=True)  # stored descending: the plot must still sort ascending
    ax = plots.heatmap(ds, "beta_mu", "beta_sigma", "learned")
    img = np.ma.filled(ax.images[0].get_array(), np.nan)
    want = ds.sortby("beta_mu").learned.values.mean(-1).T  # rows = beta_sigma, cols = beta_mu
    assert img.shape == (BETA_SIGMA.size, BETA_MU.size)
    np.testing.assert_allclose(img, want)
    assert [t.get_text() for t in ax.get_xticklabels()] == ["0.0001", "0.001", "0.01", "0.1"]
    assert [t.get_text() for t in ax.get_yticklabels()] == ["0.1", "0.2", "0.3"]
    texts = [t.get_text() for t in ax.texts]
    assert len(texts) == img.size and all(f"n={N_SEED}" in t for t in texts)
    assert f"{want[0, 0]:.2f}\nn={N_SEED}" == ax.texts[0].get_text()  # cell (y0, x0)
    assert sum("5 div." in t for t in texts) == 1
    assert len(ax.figure.axes) == 2  # the colorbar


def test_heatmap_censored_cells():
    ds = make_sweep()
    ax = plots.heatmap(ds, "beta_sigma", "beta_mu", "trials_to_criterion", annotate=True)
    img = ax.images[0].get_array()
    want = np.median(_ttc_inf(ds), axis=-1)  # rows = beta_mu, cols = beta_sigma
    fin = np.isfinite(want)
    np.testing.assert_allclose(np.ma.filled(img, np.nan)[fin], want[fin])
    assert np.all(np.ma.getmaskarray(img)[~fin]) and (~fin).any()
    assert sum(t.get_text().startswith("not reached") for t in ax.texts) == (~fin).sum()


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
    ax = plots.distribution(ds, "trials_to_criterion", by="beta_mu")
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
    assert plots.distribution(ds, by="beta_mu", log=True).get_xscale() == "log"


def test_strip_and_violin_show_never_met():
    single = make_single()
    for kind in ("strip", "violin"):
        ax = plots.distribution(single, "trials_to_criterion", kind=kind)
        assert "3 of 20 never" in [t.get_text() for t in ax.texts]
        (never,) = [c for c in ax.collections if c.get_gid() == "never"]
        np.testing.assert_allclose(never.get_offsets(), [[0, 200]])
    ax = plots.distribution(single, "trials_to_criterion", kind="strip")
    (pts,) = [c for c in ax.collections if c.get_gid() == "runs"]
    v = single.trials_to_criterion.values
    np.testing.assert_allclose(np.sort(pts.get_offsets()[:, 1]), np.sort(v[v >= 0]))
    (med,) = [c for c in ax.collections if c.get_gid() == "median"]
    censored_median = np.median(np.where(v < 0, np.inf, v))  # never met counts as +inf
    assert med.get_segments()[0][0][1] == censored_median != np.median(v[v >= 0])
    with pytest.raises(ConfigError, match="is a rate"):
        plots.distribution(single, "learned")
    with pytest.raises(ConfigError, match="did you mean 'ecdf'"):
        plots.distribution(single, kind="ecfd")


# ---- validation ------------------------------------------------------------------------------


def test_unknown_names_say_did_you_mean(ds):
    msg = "unknown grid axis 'beta'; grid axes are beta_mu, beta_sigma (did you mean 'beta_mu'?)"
    with pytest.raises(ConfigError, match=re.escape(msg)):
        plots.heatmap(ds, "beta_mu", "beta")
    with pytest.raises(ConfigError, match="unknown variable 'colided'.*did you mean 'collided'"):
        plots.learning_curves(ds, "colided")
    with pytest.raises(ConfigError, match="unknown metric 'lerned'.*did you mean 'learned'"):
        plots.sensitivity(ds, "beta_mu", "lerned")
    with pytest.raises(ConfigError, match="unknown grid axis 'beta_sgima'.*'beta_sigma'"):
        plots.sensitivity(ds, "beta_mu", where={"beta_sgima": 0.1})
    with pytest.raises(ConfigError, match="no grid axes"):
        plots.sensitivity(make_single(), "beta_mu")
    with pytest.raises(ConfigError, match="both 'beta_mu'"):
        plots.heatmap(ds, "beta_mu", "beta_mu")


def test_returns_given_axes_and_composes(ds):
    fig, axs = plt.subplots(2, 2)
    assert plots.sensitivity(ds, "beta_mu", ax=axs[0, 0]) is axs[0, 0]
    assert plots.heatmap(ds, "beta_mu", "beta_sigma", ax=axs[0, 1]) is axs[0, 1]
    assert plots.learning_curves(ds, "collided", by="beta_mu", ax=axs[1, 0]) is axs[1, 0]
    assert plots.distribution(ds, by="beta_mu", ax=axs[1, 1]) is axs[1, 1]
    fig.canvas.draw()  # renders without error under Agg
