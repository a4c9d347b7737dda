"""The early-stopping variant (criterion.early_stop, the paper's "end of training") and the
periodic check it relies on (evaluation.check_episodes, every evaluation.check_every chunks)."""

import json

import jax
import numpy as np
import pytest

from dcsjax.validation import ConfigError
from experiments import avoidance as A
from experiments.avoidance import cli
from experiments.avoidance import config as C
from experiments.avoidance.build import build_params
from experiments.avoidance.config import static_of
from experiments.avoidance.outdir import claim
from experiments.avoidance.program import get_program
from experiments.avoidance.streams import run_keys
from experiments.avoidance.summary import _check_arrays

# the tiny run of conftest.py with short final evaluations and checks
SMALL = ["evaluation.episodes=2", "evaluation.check_episodes=2"]


def test_a_frozen_seed_stops_learning_and_spares_the_others(tiny_config):
    """A seed whose ``frozen`` flag is set learns nothing (its network and optimiser state stay
    as they were) while it keeps driving; the other seeds are bit-identical to a batch in which
    nobody is frozen."""
    cfg = tiny_config(*SMALL, seeds=3, trials=50)
    prog = get_program(static_of(cfg))
    params = build_params(cfg)
    keys = run_keys(0, 3)
    c0 = prog.chunk(prog.init(keys, params), keys, params, "sim_train", 200, True, True)
    assert not np.asarray(c0["frozen"]).any()
    one = {**c0, "frozen": c0["frozen"].at[0].set(True)}
    a = prog.chunk(one, keys, params, "sim_train", 400, True, True)
    b = prog.chunk(c0, keys, params, "sim_train", 400, True, True)
    learned = (lambda s: s.net, lambda s: s.opt_state)
    for part in learned:
        for x0, xa, xb in zip(*(jax.tree.leaves(part(c["agent"])) for c in (c0, a, b))):
            np.testing.assert_array_equal(np.asarray(xa)[0], np.asarray(x0)[0])  # frozen
            np.testing.assert_array_equal(np.asarray(xa)[1:], np.asarray(xb)[1:])  # spared
    moved = [
        not np.array_equal(np.asarray(x0)[0], np.asarray(xb)[0])
        for x0, xb in zip(jax.tree.leaves(c0["agent"].net), jax.tree.leaves(b["agent"].net))
    ]
    assert any(moved)  # unfrozen, the same seed did learn
    assert int(a["trial"][0]) > int(c0["trial"][0])  # frozen, it drove on
    assert bool(a["frozen"][0]) and not np.asarray(a["frozen"])[1:].any()


def test_early_stop_freezes_each_seed_at_its_first_passing_check():
    """With thresholds every controller meets, every seed stops at the first check: its units
    never change after that check's trial count, and the dataset says when it stopped."""
    ds = A.train(
        seeds=2,
        trials=12,
        chunk_steps=200,
        eval_steps=30,
        log=False,
        **{
            "controller__n_max": 12,
            "evaluation__episodes": 2,
            "evaluation__check_episodes": 2,
            "evaluation__check_every": 2,
            "criterion__early_stop": 1.0,
            "criterion__speed": 0.0,
            "criterion__collisions_per_100m": 1e6,
        },
    )
    assert ds.stopped_early.values.all()
    first = ds.trials_to_first_check.values
    np.testing.assert_array_equal(first, ds.check_trials.values[:, 0])
    np.testing.assert_array_equal(ds.check_trials.values[:, 0], ds.eval_trials.values[:, 1])
    for s in range(2):
        units = ds.units.values[s]
        assert np.all(units[first[s] :] == units[first[s]])  # no growth once stopped
    checks = json.loads(ds.attrs["summary"])["checks"]
    # every check meets this criterion: a seed's pass lasts when it had 3 checks or more
    kept = (ds.check_trials.values >= 0).sum(1)
    assert checks["fraction_stopped_early"] == 1.0 and checks["lasting_checks"] == 3
    assert checks["fraction_lasting"] == pytest.approx((kept >= 3).mean())
    # freezing a seed changes a value of the carry, not its placement: each chunk function
    # compiled once (a committed `frozen` flag was another cache entry, a second compile)
    prog = get_program(static_of(json.loads(ds.attrs["config"])))
    assert prog.compiled_chunks and all(f._cache_size() == 1 for f in prog.compiled_chunks)


def test_first_and_lasting_checks_against_a_hand_computation():
    """Three seeds, four checks (one per evaluation; seed 2 finishes its trials at the third
    evaluation, so its fourth does not count)."""
    meets = [[0, 1, 0, 1], [1, 1, 1, 1], [0, 0, 1, 0]]
    trials = [[10, 20, 30, 40], [10, 20, 30, 40], [10, 20, 50, 60]]
    evals = [
        {
            "trials": [t[i] for t in trials],
            "check": {
                "meets": [bool(m[i]) for m in meets],
                "speed": [0.2] * 3,
                "collisions_per_100m": [1.0] * 3,
            },
        }
        for i in range(4)
    ]
    at = np.array(trials)
    keep = np.array([[1, 1, 1, 1], [1, 1, 1, 1], [1, 1, 1, 0]], bool)
    arrays, dims, summary = {}, {}, {}
    carry = {"frozen": np.array([False, True, False])}
    _check_arrays(carry, evals, at, keep, arrays, dims, summary)
    np.testing.assert_array_equal(arrays["trials_to_first_check"], [20, 10, 50])
    # a lasting pass needs the last 3 counted checks to pass: only seed 1's do (seed 0 passes
    # at its last check only; seed 2 at its last counted one only)
    np.testing.assert_array_equal(arrays["trials_to_lasting_check"], [-1, 10, -1])
    np.testing.assert_array_equal(arrays["check_trials"][2], [10, 20, 50, -1])
    assert not arrays["check_meets"][2, 3]
    assert summary["checks"]["fraction_stopped_early"] == pytest.approx(1 / 3)
    assert summary["checks"]["trials_to_first_check_quartiles"] == [15.0, 20.0, 35.0]


def test_early_stop_without_checks_is_one_clear_error(tmp_path, capsys):
    with pytest.raises(ConfigError, match=r"criterion.early_stop = 1.*evaluation.check_episodes"):
        A.resolve_config(sets=["criterion.early_stop=1"])
    out = tmp_path / "run"
    code = cli.main(["--set", "criterion.early_stop=1", "--out", str(out), "--no-plots"])
    err = capsys.readouterr().err
    assert code == 2 and "evaluation.check_episodes" in err and not out.exists()
    with pytest.raises(ConfigError, match="criterion.early_stop"):
        A.resolve_config(sets=["criterion.early_stop=2", "evaluation.check_episodes=4"])


def test_a_configuration_saved_before_a_key_existed_still_resumes(tmp_path):
    """Keys added to the schema default to the behaviour before them, so an older run's
    config.json (without them) compares equal to today's resolved configuration."""
    cfg = A.resolve_config(seeds=2)
    old = json.loads(json.dumps(cfg))
    del old["criterion"]["early_stop"]
    del old["evaluation"]["check_episodes"], old["evaluation"]["check_every"]
    assert C.with_defaults(old) == cfg
    out = tmp_path / "old"
    out.mkdir()
    (out / "config.json").write_text(json.dumps({"config": old}))
    (out / "checkpoint.json").write_text("{}")
    with claim(out, resume=True, overwrite=False, expect={"config": cfg}) as held:
        assert held == out
    changed = json.loads(json.dumps(cfg))
    changed["criterion"]["speed"] = 0.3
    with pytest.raises(ConfigError, match="criterion.speed"):
        with claim(out, resume=True, overwrite=False, expect={"config": changed}):
            pass


# ---- the check at trial 0 (evaluation.check_at_start) -----------------------------------------

START = [*SMALL, "evaluation.check_every=1"]


def test_the_check_at_trial_0_drives_the_untrained_controllers_and_changes_no_record(
    tmp_path, tiny_config
):
    """With ``evaluation.check_at_start = 1`` (and no early stopping) the training records and
    the periodic checks are those of the run without it, bit for bit, and the check at trial 0
    is check 0 of the dataset: the checks' protocol on the controllers before learning, its
    episodes drawn from the ``start_check`` stream, ``fold_in(fold_in(fold_in(run_key, 10), 0),
    e)``. A run stopped after a chunk and resumed keeps it (from its checkpoint)."""
    from experiments.avoidance import streams
    from experiments.avoidance.evaluation import run_check
    from experiments.report import interim

    off = tiny_config(*START, seeds=3)
    on = tiny_config(*START, "evaluation.check_at_start=1", seeds=3)
    a = A.train(off, log=False)
    b = A.train(on, tmp_path / "full", plots=False, log=False)
    assert b.check.size == a.check.size + 1
    np.testing.assert_array_equal(b.check_trials.values[:, 0], 0)
    for k in a.data_vars:
        if k.startswith("check_"):
            np.testing.assert_array_equal(a[k].values, b[k].values[:, 1:], err_msg=k)
        elif k not in ("trials_to_first_check", "trials_to_lasting_check"):
            np.testing.assert_array_equal(a[k].values, b[k].values, err_msg=k)
    # the controllers before learning, checked by hand on the start_check stream's keys
    s = A.resolve(on)
    agents = s.program.init(s.run_keys, s.params)["agent"]
    want = run_check(s.program, agents, s.params, s.run_keys, on, 0, stream="start_check")
    for k in ("speed", "collisions_per_100m", "meets"):
        np.testing.assert_array_equal(b[f"check_{k}"].values[:, 0], np.asarray(want[k]))
    ep = jax.random.fold_in(jax.random.fold_in(jax.random.fold_in(s.run_keys[1], 10), 0), 5)
    keys = streams.episode_keys(streams.stream(s.run_keys, "start_check"), 0, 8)
    np.testing.assert_array_equal(np.asarray(keys[1, 5]), np.asarray(ep))
    # resumed after one chunk: the same check at trial 0, the same run
    out = tmp_path / "r"
    with pytest.raises(A.Stop):
        A.train(on, out, plots=False, log=False, stop_after_chunks=1)
    # the interim report reads it from the checkpoint: check 0 at trial 0, then chunk 0's
    (row,) = interim(out)
    assert [c["trials_median"] for c in row["checks"]] == [
        0.0,
        float(np.median(b.eval_trials[:, 0])),
    ]
    resumed = A.train(on, out, resume=True, plots=False, log=False)
    for k in b.data_vars:
        np.testing.assert_array_equal(resumed[k].values, b[k].values, err_msg=k)


def test_early_stop_at_trial_0_freezes_a_prior_that_already_meets_the_criterion(tiny_config):
    """A criterion every controller meets, early stopping and the check at trial 0: every seed
    stops before it learns anything. Its network never changes from the one it started with,
    its first passing check is at trial 0, and the training collisions and env steps before
    that check are 0."""
    from experiments.report.tables import check_costs

    cfg = tiny_config(
        *START,
        "evaluation.check_at_start=1",
        "criterion.early_stop=1",
        "criterion.speed=0",
        "criterion.collisions_per_100m=1e6",
        seeds=3,
        trials=12,
    )
    ds, agents = A.train(cfg, log=False, return_agents=True)
    assert ds.stopped_early.values.all()
    np.testing.assert_array_equal(ds.trials_to_first_check.values, 0)
    s = A.resolve(cfg)
    start = s.program.init(s.run_keys, s.params)["agent"]
    for x0, x1 in zip(jax.tree.leaves(start.net), jax.tree.leaves(agents.net)):
        np.testing.assert_array_equal(np.asarray(x0)[:3], np.asarray(x1))
    np.testing.assert_array_equal(ds.trials_done.values, 12)  # they drove on, frozen
    steps, collisions, meets = check_costs(ds)
    assert meets[:, 0].all()
    np.testing.assert_array_equal(steps[:, 0], 0)
    np.testing.assert_array_equal(collisions[:, 0], 0)
    summary = json.loads(ds.attrs["summary"])
    assert summary["training"]["seconds_to_first_check"] == [0.0, 0.0, 0.0]


def test_the_check_at_trial_0_without_checks_is_one_clear_error(tmp_path, capsys):
    with pytest.raises(ConfigError, match=r"evaluation.check_at_start = 1.*check_episodes"):
        A.resolve_config(sets=["evaluation.check_at_start=1"])
    with pytest.raises(ConfigError, match=r"evaluation.check_at_start.*\[0, 1\]"):
        A.resolve_config(sets=["evaluation.check_at_start=2", "evaluation.check_episodes=4"])
    out = tmp_path / "run"
    code = cli.main(["--set", "evaluation.check_at_start=1", "--out", str(out), "--no-plots"])
    assert code == 2 and "evaluation.check_episodes" in capsys.readouterr().err
    assert not out.exists()
