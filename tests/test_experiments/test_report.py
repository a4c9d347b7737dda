"""The settling report (experiments.report) against hand computations on small made-up
datasets."""

from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from dcsjax.stats import seeds_needed, wilson_interval
from experiments import report as RP
from experiments.avoidance.evaluation import CONDITIONS
from experiments.report import formatting as RM
from experiments.report import tables

PASS_FROM = np.array([9, 2, 4, 6])  # the check from which each made-up seed passes
CHECK_VARS = ["check_trials", "check_meets", "check_speed", "check_collisions_per_100m"]


def _dataset(learned, c100, trapped_run=(0, 0, 0, 0), trials=10):
    n = len(learned)
    names = list(CONDITIONS)
    speed = np.full((n, len(names)), 0.2, np.float32)
    coll = np.zeros((n, len(names)), np.float32)
    coll[:, names.index("test_mean")] = c100
    coll[:, names.index("wanderer_test")] = 30.0
    meets = np.zeros((n, len(names)), bool)
    meets[:, names.index("test_sample")] = [True] + [False] * (n - 1)
    # training records: every trial 100 steps, 2 m, speed 0.1 m/s; seed s collides in its
    # last trial only when s is odd
    collided = np.zeros((n, trials), np.float32)
    collided[1::2, -1] = 1.0
    return xr.Dataset(
        {
            "learned_at_end": (("seed",), np.asarray(learned, bool)),
            "final_speed": (("seed", "condition"), speed),
            "final_collisions_per_100m": (("seed", "condition"), coll),
            "final_meets": (("seed", "condition"), meets),
            "diverged": (("seed",), np.array([False] * (n - 1) + [True])),
            "max_trapped_run": (("seed",), np.asarray(trapped_run)),
            "final_units": (("seed",), np.arange(n) + 10),
            "distance": (("seed", "trial"), np.full((n, trials), 2.0, np.float32)),
            "collided": (("seed", "trial"), collided),
            "steps": (("seed", "trial"), np.full((n, trials), 100.0, np.float32)),
            "speed": (("seed", "trial"), np.full((n, trials), 0.1, np.float32)),
            # nine periodic checks after trials 100, 200, ..., 900; seed 0 never passes, seeds
            # 1, 2, 3 pass from the checks after trials 300, 500 and 700 on (7, 5 and 3 checks)
            "check_trials": (("seed", "check"), np.tile(100 * np.arange(1, 10), (n, 1))),
            "check_meets": (("seed", "check"), np.arange(9)[None] >= PASS_FROM[:n, None]),
            "check_speed": (("seed", "check"), np.full((n, 9), 0.3)),
            "check_collisions_per_100m": (("seed", "check"), np.full((n, 9), 1.0)),
        },
        coords={"seed": np.arange(n), "trial": np.arange(trials), "condition": names},
    )


def test_a_conditions_row_against_a_hand_computation():
    ds = _dataset([True, True, False, False], [1.0, 2.0, 3.0, 9.0], trapped_run=(0, 25, 3, 20))
    r = tables.row({"run": "x", "sonar": "realistic", "progress": 0.0}, ds)
    assert r["learned_at_end"]["fraction"] == 0.5
    assert r["learned_at_end"]["wilson95"] == list(wilson_interval(2, 4))
    assert r["learned_sampled"]["k"] == 1
    assert r["collisions_per_100m"] == [1.75, 2.5, 4.5]  # numpy's linear quartiles
    assert r["wanderer"]["collisions_per_100m"][1] == 30.0
    assert r["diverged"]["k"] == 1 and r["trapped"]["k"] == 2  # runs of >= 20
    assert r["units"][1] == 11.5
    # last 10 % of 10 trials = the last trial: 2 m, speed 0.1, odd seeds collided once
    assert r["train_last10"]["speed"] == pytest.approx([0.1, 0.1, 0.1])
    assert r["train_last10"]["collisions_per_100m"] == [0.0, 25.0, 50.0]
    assert r["lasting"]["k"] == 3 and r["trials_to_lasting_check"] == [400.0, 500.0, 600.0]
    assert r["lasting_checks"] == 3
    # the last 5 checks or more: seeds 1 and 2; the last 8 or more: none
    r5 = tables.row({"run": "x", "sonar": "realistic", "progress": 0.0}, ds, lasting_checks=5)
    assert r5["lasting"]["k"] == 2 and r5["trials_to_lasting_check"] == [350.0, 400.0, 450.0]
    r8 = tables.row({"run": "x", "sonar": "realistic", "progress": 0.0}, ds, lasting_checks=8)
    assert r8["lasting"]["k"] == 0 and r8["trials_to_lasting_check"] is None
    assert "the last 5 checks or more all pass" in RM.condition_card(r5, "x")


def test_realistic_vs_ideal_effect_and_pairing():
    a = ({"run": "r", "sonar": "realistic", "progress": 5.0}, _dataset([1, 1, 1, 0], [1, 2, 3, 4]))
    b = ({"run": "i", "sonar": "ideal", "progress": 5.0}, _dataset([1, 0, 0, 0], [5, 6, 7, 8]))
    c = ({"run": "i", "sonar": "ideal", "progress": 2.0}, _dataset([1, 0, 0, 0], [5, 6, 7, 8]))
    (pair,) = tables.pairs([a, b, c])  # progress 2 has no realistic partner
    assert pair[0][0]["run"] == "r" and pair[1][0]["run"] == "i"
    e = RP.effect(a, b)
    d, lo, hi = e["learned_difference"]
    assert d == pytest.approx(0.5) and lo <= d <= hi
    # every seed drives 0.2 m/s; useful (<= 5 per 100 m): realistic 4 of 4, idealized 1 of 4
    assert e["useful_difference"][0] == pytest.approx(0.75)
    assert e["speed_median_difference"][0] == pytest.approx(0.0)
    assert e["collisions_median_difference"][0] == pytest.approx(2.5 - 6.5)
    # a stricter goal moves the useful difference: <= 2 per 100 m, realistic 2 of 4, ideal 0
    assert RP.effect(a, b, goal_collisions=2.0)["useful_difference"][0] == pytest.approx(0.5)
    assert e["p_fewer_collisions"][0] == 1.0  # every realistic seed collides less
    assert e["seeds_needed_for_learned"] == seeds_needed(test="proportions", p1=0.75, p2=0.25)
    assert e["seeds_needed_for_useful"] == seeds_needed(test="proportions", p1=1.0, p2=0.25)
    text = RP.markdown([tables.row(*a), tables.row(*b)], [e])
    assert "r: realistic, progress 5" in text and "+50 points" in text and "+75 points" in text
    assert "| r vs i: realistic vs ideal, progress 5 |" in text
    # the report names its primary metric first
    assert text.startswith("*Primary metric*: useful at the end")
    one = RP.pct({"fraction": 1 / 256, "wilson95": list(wilson_interval(1, 256))})
    assert one == "0.4 % [0.1, 2.2]"


def test_the_command_line_refuses_what_is_not_a_results_directory(tmp_path, capsys):
    from experiments.report.__main__ import main

    assert main([str(tmp_path)]) == 2
    assert "holds no results" in capsys.readouterr().err


def test_useful_policies_and_the_collision_cost_against_a_hand_computation():
    ds = _dataset([True, True, False, False], [1.0, 6.0, 3.0, 5.0])
    ds["final_speed"].loc[{"seed": 2, "condition": "test_mean"}] = 0.19
    # seed s collides in trials 0..s; first passing checks after trials 2 and 0 (seeds 1, 3)
    coll = np.zeros((4, 10), np.float32)
    for s in range(4):
        coll[s, : s + 1] = 1.0
    ds["collided"] = (("seed", "trial"), coll)
    ds["trials_to_first_check"] = (("seed",), np.array([-1, 2, -1, 0]))
    # useful: >= 0.2 m/s and <= 5 collisions / 100 m: seeds 0 and 3 (seed 1 collides 6, seed 2
    # drives 0.19 m/s)
    assert RP.useful(ds).tolist() == [True, False, False, True]
    assert RP.useful(ds, goal_speed=0.1, goal_collisions=6.0).tolist() == [True] * 4
    total, upto, passed = RP.collision_cost(ds)
    assert total.tolist() == [1, 2, 3, 4]
    # until the first check: seed 1 paid trials 0 and 1 (2), seed 3 nothing yet (0); seeds 0 and
    # 2 never passed: their whole run
    assert upto.tolist() == [1, 2, 3, 0] and passed.tolist() == [False, True, False, True]
    r = tables.row({"run": "x", "sonar": "realistic", "progress": 20.0, "init": "rules"}, ds)
    assert r["useful_at_end"]["k"] == 2 and r["first_check_passed"]["k"] == 2
    assert r["collisions_to_first_check"] == [0.5, 1.0, 1.5]
    # lasting checks (seeds 1, 2, 3) and useful (0, 3): only seed 3
    assert r["useful_and_lasting"]["k"] == 1
    assert RM.name(r) == "x: realistic, progress 20, rules"
    assert "stopped_early" not in r  # no seed stopped: no early stopping to report
    # early stopping: seeds 1 and 3 stopped at their first passing checks (trials 2 and 0)
    ds["stopped_early"] = (("seed",), np.array([False, True, False, True]))
    r = tables.row({"run": "x", "sonar": "realistic", "progress": 20.0}, ds)
    assert r["stopped_early"]["k"] == 2 and r["trials_to_stop"] == [0.5, 1.0, 1.5]
    assert "by_prior_network" not in r
    # several pre-trained networks: seeds 0, 3 from network 0 and 1, 2 from network 4; useful at
    # the end: seeds 0 and 3; at the check at trial 0 (moved to trial 0 here, where seeds 2 and 3
    # drive 0.3 m/s at 1 per 100 m and seeds 0, 1 stand): seeds 2 and 3
    ds["prior_network"] = (("seed",), np.array([0, 4, 4, 0]))
    at = ds["check_trials"].values.copy()
    at[:, 0] = 0
    ds["check_trials"] = (("seed", "check"), at)
    ds["check_speed"].values[:2, 0] = 0.0
    r = tables.row({"run": "x", "sonar": "realistic", "progress": 20.0}, ds)
    assert r["by_prior_network"] == [
        {"network": 0, "seeds": 2, "useful_at_end": 1.0, "useful_at_start": 0.5},
        {"network": 4, "seeds": 2, "useful_at_end": 0.0, "useful_at_start": 0.5},
    ]


def test_a_condition_against_a_reference():
    ref = (
        {"run": "scratch", "sonar": "realistic", "progress": 20.0},
        _dataset([0, 0, 1, 0], [9, 9, 1, 9]),
    )
    prior = _dataset([1, 1, 1, 0], [1, 1, 1, 9])
    prior["collided"] = prior["collided"] * 0.0  # a prior that never collides while learning
    v = RP.versus(({"run": "rules", "sonar": "realistic", "progress": 20.0}, prior), ref)
    assert v["learned_difference"][0] == pytest.approx(0.5)
    assert v["useful_difference"][0] == pytest.approx(0.5)
    # scratch: odd seeds collided once -> median 0.5; the prior 0
    assert v["collisions_total_median_difference"][0] == pytest.approx(-0.5)
    # P(prior < scratch) + P(tie) / 2: scratch has 1 for half its seeds, 0 (a tie) for the rest
    assert v["p_fewer_collisions_total"][0] == pytest.approx(0.5 + 0.5 * 0.5)
    text = RP.markdown([tables.row(*ref)], [], [v])
    assert "rules: realistic, progress 20 vs scratch: realistic, progress 20" in text
    assert "+50 points" in text


def test_the_report_compares_only_runs_of_the_references_size(tmp_path, monkeypatch):
    label = {"sonar": "realistic", "progress": 20.0}
    runs = {
        "scratch": _dataset([0, 0, 1, 0], [9, 9, 1, 9]),
        "rules": _dataset([1, 1, 1, 0], [1, 1, 1, 9]),
        "longer": _dataset([1, 1, 1, 0], [1, 1, 1, 9], trials=20),  # other trials
    }
    monkeypatch.setattr(
        tables, "conditions", lambda p: [({"run": Path(p).name, **label}, runs[Path(p).name])]
    )
    _, record = RP.report(
        [tmp_path / "rules", tmp_path / "longer"], versus_path=tmp_path / "scratch"
    )
    assert [v["a"]["run"] for v in record["versus"]] == ["rules"]
    assert [r["run"] for r in record["conditions"]] == ["scratch", "rules", "longer"]


def test_the_periodic_checks_against_a_hand_computation():
    ds = _dataset([True, True, False, False], [1.0, 2.0, 3.0, 9.0]).drop_vars(CHECK_VARS)
    # three checks; seed 3 finished its trials before the last one (-1: not counted there)
    at = np.array([[100, 200, 300], [100, 200, 300], [120, 220, 300], [130, 230, -1]])
    ds["check_trials"] = (("seed", "check"), at)
    speed = np.array([[0.1, 0.2, 0.3], [0.05, 0.25, 0.2], [0.2, 0.19, 0.4], [0.3, 0.3, 0.0]])
    c100 = np.array([[2.0, 4.0, 1.0], [1.0, 6.0, 5.0], [9.0, 1.0, 0.0], [3.0, 3.0, 0.0]])
    ds["check_speed"] = (("seed", "check"), speed.astype(np.float32))
    ds["check_collisions_per_100m"] = (("seed", "check"), c100.astype(np.float32))
    meets = (speed >= 0.1) & (c100 <= 5.0)
    ds["check_meets"] = (("seed", "check"), meets)
    cs = tables.row({"run": "x", "sonar": "realistic", "progress": 5.0}, ds)["checks"]
    assert [c["trials_median"] for c in cs] == [110.0, 210.0, 300.0]
    assert [c["meets"]["n"] for c in cs] == [4, 4, 3]
    # check 0: seeds 0 and 3 meet the criterion (seed 1 is slow, seed 2 collides); useful
    # (>= 0.2 m/s): seed 3 only
    assert cs[0]["meets"]["k"] == 2 and cs[0]["useful"]["k"] == 1
    # check 1: seed 1 collides 6 per 100 m, seed 2 drives 0.19 m/s; useful: seeds 0 and 3
    assert cs[1]["meets"]["k"] == 3 and cs[1]["useful"]["k"] == 2
    # check 2 over seeds 0-2: all meet, all useful (0.3, 0.2, 0.4 m/s)
    assert cs[2]["meets"]["k"] == 3 and cs[2]["useful"]["k"] == 3
    assert cs[2]["speed"] == pytest.approx([0.25, 0.3, 0.35])
    assert cs[2]["meets"]["wilson95"] == list(wilson_interval(3, 3))
    text = RP.checks_markdown(
        [tables.row({"run": "x", "sonar": "realistic", "progress": 5.0}, ds)], 2
    )
    assert "| 2 (300) | 3 | 100 %" in text and "| 1 (210)" not in text  # checks 0 and 2


def test_the_checks_printed_are_evenly_spaced_and_end_at_the_last():
    assert RM.pick_checks(19, 10) == [0, 2, 4, 6, 8, 10, 12, 14, 16, 18]
    assert RM.pick_checks(5, 10) == [0, 1, 2, 3, 4]
    assert RM.pick_checks(101, 3) == [0, 50, 100]
    assert RM.pick_checks(7, 1) == [6] and RM.pick_checks(7, 0) == []


def test_the_command_line_refuses_a_negative_number_of_checks(tmp_path, capsys):
    from experiments.report.__main__ import main

    assert main([str(tmp_path), "--checks", "-1"]) == 2
    err = capsys.readouterr().err
    assert "--checks = -1" in err and "[0, 100000]" in err


def _interim_dir(tmp_path, programs):
    """A sweep directory that has not finished: progress {0, 10} x 2 seeds, its runs in
    ``programs`` (checkpoint name -> evals) as the sweep writes them."""
    import json

    from dcsjax.results import save_arrays
    from experiments.avoidance.config import resolve_config

    # a whole configuration, as the sweep writes it (the report builds the grid's points from it)
    base = resolve_config(sets=["run.trials=100", "run.seeds=2", "reward.progress=0.0"])
    axes = [{"name": "progress", "key": "reward.progress", "values": [0.0, 10.0]}]
    d = tmp_path / "sw"
    d.mkdir()
    rec = {"config": base, "sweep": {"axes": axes, "n_points": 2, "points": [0, 1]}}
    (d / "config.json").write_text(json.dumps(rec))
    for name, (chunk, evals) in programs.items():
        save_arrays(d / name, {"leaf_0000": np.zeros(1)}, {"chunk": chunk, "evals": evals})
    return d


def _ev(trials, speed=None, c100=None):
    e = {"trials": trials, "meets": [False] * len(trials)}
    if speed is not None:
        meets = [s >= 0.1 and c <= 5.0 for s, c in zip(speed, c100)]
        e["check"] = {"speed": speed, "collisions_per_100m": c100, "meets": meets}
    return e


def test_an_unfinished_sweep_is_reported_from_its_checkpoints(tmp_path, capsys):
    # two programs: runs 0-2 (progress 0 seeds 0, 1; progress 10 seed 0) and run 3 (progress
    # 10 seed 1); a plain evaluation, then checks; run 2 has finished its 100 trials before the
    # second check of its program, so that check does not count for it
    d = _interim_dir(
        tmp_path,
        {
            "checkpoint-0": (
                7,
                [
                    _ev([10, 12, 20]),
                    _ev([30, 40, 60], [0.05, 0.3, 0.25], [1.0, 2.0, 9.0]),
                    _ev([50, 70, 100], [0.2, 0.3, 0.4], [6.0, 1.0, 1.0]),
                    _ev([80, 90, 100], [0.3, 0.3, 0.0], [1.0, 1.0, 0.0]),
                ],
            ),
            "checkpoint-1": (2, [_ev([5]), _ev([20], [0.5], [0.5])]),
        },
    )
    rows = RP.interim(d)
    assert [(r["progress"], r["seeds"]) for r in rows] == [(0.0, 2), (10.0, 2)]
    assert rows[0]["trials_done"] == [80.0, 85.0, 90.0] and rows[0]["chunk"] == 7
    c0, c1 = rows[0]["checks"], rows[1]["checks"]
    # progress 0: check 0 -- seed 0 too slow (0.05), seed 1 useful; check 1 -- seed 0 collides
    # 6 per 100 m, seed 1 useful; check 2 -- both useful
    assert [c["meets"]["k"] for c in c0] == [1, 1, 2]
    assert [c["useful"]["k"] for c in c0] == [1, 1, 2]
    assert c0[0]["trials_median"] == 35.0
    # progress 10: run 2 (check 0 collides 9 per 100 m; check 1 at trial 100 useful; its third
    # check is after its last counted evaluation) and run 3 (one check, useful)
    assert [c["meets"]["n"] for c in c1] == [2, 1]
    assert [c["useful"]["k"] for c in c1] == [1, 1]
    assert c1[0]["trials_median"] == 40.0 and c1[0]["speed"][1] == pytest.approx(0.375)

    from experiments.report.__main__ import main

    assert main([str(d), "--interim", "--checks", "2"]) == 0
    out = capsys.readouterr().out
    assert "sw: realistic, progress 10 | 2 | 20/60/100 of 100 | 7 |" in out
    # two of progress 0's three checks: the first and the last
    assert "| sw: realistic, progress 0 | 2 (85) |" in out
    assert "| sw: realistic, progress 0 | 1 (" not in out
    assert main([str(d), "--interim", "--versus", str(d)]) == 2
    assert "--versus" in capsys.readouterr().err
    assert main([str(d)]) == 2  # no results yet: the report proper refuses it, naming --interim
    assert "--interim" in capsys.readouterr().err


def test_an_unfinished_plain_run_is_one_condition(tmp_path):
    import json

    from dcsjax.results import save_arrays

    d = tmp_path / "run"
    d.mkdir()
    base = {
        "run": {"trials": 50, "seeds": 3},
        "sim": {"sonar": "ideal"},
        "reward": {"progress": 20.0},
        "controller": {"init": "rules"},
    }
    (d / "config.json").write_text(json.dumps({"config": base}))
    evals = [_ev([10, 20, 50], [0.25, 0.1, 0.3], [1.0, 1.0, 8.0])]
    save_arrays(d / "checkpoint", {"leaf_0000": np.zeros(1)}, {"chunk": 4, "evals": evals})
    (r,) = RP.interim(d)
    assert RM.name(r) == "run: ideal, progress 20, rules" and r["seeds"] == 3
    assert r["checks"][0]["meets"]["k"] == 2 and r["checks"][0]["useful"]["k"] == 1


def test_a_sweep_whose_second_program_has_not_started_reports_the_first(tmp_path):
    d = _interim_dir(tmp_path, {"checkpoint-0": (1, [_ev([30, 40], [0.3, 0.3], [1.0, 1.0])])})
    (r,) = RP.interim(d)
    assert r["progress"] == 0.0 and r["checks"][0]["useful"]["k"] == 2


def test_the_run_comparison_against_a_hand_computation(tmp_path, monkeypatch, capsys):
    import json

    from scipy import stats as st

    from experiments.report import compare as C

    def run(name, ttc, trapped, trials=20):
        n = len(ttc)
        d = tmp_path / name
        d.mkdir()
        (d / "summary.json").write_text(json.dumps({"wall_seconds": 120.0}))
        ev = np.full((n, 3), 0.25)
        ev[0, 2] = np.nan  # seed 0's evaluations ended a check early: its last is the second
        ds = xr.Dataset(
            {
                "learned": (("seed",), np.asarray(ttc) >= 0),
                "trials_to_criterion": (("seed",), np.asarray(ttc)),
                "diverged": (("seed",), np.zeros(n, bool)),
                "collided": (("seed", "trial"), np.zeros((n, trials), np.float32)),
                "speed": (("seed", "trial"), np.full((n, trials), 0.1, np.float32)),
                "final_units": (("seed",), np.arange(n) + 10),
                "max_trapped_run": (("seed",), np.asarray(trapped)),
                "eval_speed": (("seed", "eval"), ev),
                "eval_collisions_per_100m": (("seed", "eval"), 4.0 * ev),
            },
            attrs={"config": json.dumps({"sim": {"sonar": name}}), "git_commit": "abc"},
        )
        return d, ds

    (da, a), (db, b) = (
        run("realistic", [3, 5, -1, 8], [0, 20, 19, 40]),
        run("ideal", [9, -1, -1, 12], [0, 0, 0, 0]),
    )
    monkeypatch.setattr(C, "load", lambda p: {da: a, db: b}[p])
    ra, rb = C.stats_of(da), C.stats_of(db)
    assert ra["trapped"] == 2 and rb["trapped"] == 0  # runs of >= TRAPPED_RUN = 20 trials
    assert ra["ttc_censored"].tolist() == [3, 5, 20, 8]  # never met: the trial budget
    assert ra["ever"][1] == wilson_interval(3, 4) and ra["speed"] == 0.25
    line = C.compare(ra, rb)
    # dcsjax.stats's Mann-Whitney gives SciPy's U and p (ties: asymptotic, with the tie and
    # continuity corrections)
    u = st.mannwhitneyu(ra["ttc_censored"], rb["ttc_censored"], alternative="two-sided")
    assert f"Mann-Whitney U = {u.statistic:.0f}, p = {u.pvalue:.3g}" in line
    assert line.startswith("realistic vs ideal: ever-met fraction 75 % vs 50 %")
    assert C.main([str(da), str(db)]) == 0
    out = capsys.readouterr().out
    assert "| realistic | realistic | 4 × 20 | 75 % [" in out and line in out
    assert out.rstrip().endswith("commits: realistic abc, ideal abc")


def test_fraction_differences_use_newcombe_and_p_values_get_holm():
    from dcsjax.stats import newcombe_interval

    a = ({"run": "r", "sonar": "realistic", "progress": 5.0}, _dataset([1, 1, 1, 0], [1, 2, 3, 4]))
    b = ({"run": "i", "sonar": "ideal", "progress": 5.0}, _dataset([1, 0, 0, 0], [5, 6, 7, 8]))
    e = RP.effect(a, b)
    assert e["learned_difference"] == pytest.approx(list(newcombe_interval(3, 4, 1, 4)))
    # Holm over a family, by hand: p = 0.01, 0.04, 0.03 -> 0.03, max(0.06, 0.04), 0.06
    rows = tables.with_holm([{"mann_whitney_p": p} for p in (0.01, 0.04, 0.03)])
    assert [r["mann_whitney_p_holm"] for r in rows] == pytest.approx([0.03, 0.06, 0.06])
    assert tables.with_holm([]) == []


# ---- the archive: records, the ledger, generated blocks ---------------------------------------


def _finished_run(path, root_seed=2):
    """A run directory's own files, as a finished run writes them."""
    import json

    path.mkdir(parents=True)
    cfg = {
        "config": {"run": {"root_seed": root_seed, "seeds": 4, "trials": 10}},
        "provenance": {"git_commit": "abc1234def", "machine": "x86_64", "command": "python -m …"},
    }
    (path / "config.json").write_text(json.dumps(cfg))
    (path / "summary.json").write_text(json.dumps({"wall_seconds": 12.5}))
    return path


def test_archiving_a_run_writes_its_record_and_the_ledger_warns_on_a_tuning_seed(tmp_path):
    import json

    from experiments.report import archive as AR

    arch = tmp_path / "results"
    tune = _finished_run(tmp_path / "runs" / "tune", root_seed=1)
    assert AR.archive_run(tune, "tune", {"x": 1}, use="tuning", what="t", archive=arch) == []
    assert json.loads((arch / "tune" / "report.json").read_text()) == {"x": 1}
    assert (arch / "tune" / "config.json").read_bytes() == (tune / "config.json").read_bytes()
    conf = _finished_run(tmp_path / "runs" / "conf", root_seed=1)
    (w,) = AR.archive_run(conf, "conf", {}, use="confirmation", what="c", archive=arch)
    assert "root seed 1" in w and "tune" in w and "not a fresh root seed" in w
    fresh = _finished_run(tmp_path / "runs" / "fresh", root_seed=3)
    assert AR.archive_run(fresh, "fresh", {}, use="confirmation", what="f", archive=arch) == []
    # archiving a name again replaces its entry
    AR.archive_run(fresh, "fresh", {}, use="confirmation", what="f2", archive=arch)
    ledger = AR.load_ledger(arch)
    assert [e["name"] for e in ledger] == ["tune", "conf", "fresh"]
    assert ledger[2]["what"] == "f2" and ledger[2]["wall_seconds"] == 12.5
    assert ledger[0]["commit"] == "abc1234def" and ledger[0]["seeds"] == 4
    table = AR.render(arch, {"render": "ledger"})
    assert "| [tune](tune/) | t | 1 | tuning | 4 × 10 | abc1234 | 12 s |" in table
    with pytest.raises(AR.ConfigError, match="--use = 'tuned': expected one of tuning"):
        AR.archive_run(fresh, "x", {}, use="tuned", what="", archive=arch)
    with pytest.raises(AR.ConfigError, match="has no config.json"):
        AR.archive_run(tmp_path, "x", {}, use="tuning", what="", archive=arch)
    assert not (arch / "x").exists()


def test_the_report_command_archives_one_run_and_refuses_what_it_cannot(
    tmp_path, monkeypatch, capsys
):
    from experiments.report import __main__ as cli

    run = _finished_run(tmp_path / "run", root_seed=1)
    monkeypatch.setattr(cli, "report", lambda *a, **k: ("the report", {"conditions": []}))
    arch = tmp_path / "results"
    argv = [str(run), "--archive", "r1", "--archive-dir", str(arch)]
    assert cli.main([*argv, "--use", "tuning", "--what", "a run"]) == 0
    assert (arch / "r1" / "report.json").exists()
    capsys.readouterr()
    assert cli.main([*argv, "--use", "tuning"]) == 2  # no --what
    assert "needs --use and --what" in capsys.readouterr().err
    assert cli.main([str(run), str(run), "--archive", "r2", "--use", "tuning", "--what", "x"]) == 2
    assert "stores one finished run" in capsys.readouterr().err
    argv2 = [str(run), "--archive", "r3", "--archive-dir", str(arch), "--use", "confirmation"]
    assert cli.main([*argv2, "--what", "again"]) == 0
    assert "lists for tuning (r1)" in capsys.readouterr().err


def test_generated_blocks_are_found_and_bad_markers_are_refused(tmp_path):
    from experiments.report import archive as AR

    text = "a\n<!-- generated: k/1 -->\nold\nrows\n<!-- /generated -->\nb"
    assert AR.blocks(text) == [("k/1", 2, 4)]
    tables = {"k/1": {"render": "ledger"}}
    (tmp_path / "ledger.json").write_text('{"entries": []}')
    new, changed = AR.regenerate(text, tmp_path, tables)
    assert changed == ["k/1"] and new.startswith("a\n<!-- generated: k/1 -->\n| record |")
    assert new.endswith("<!-- /generated -->\nb")
    assert AR.regenerate(new, tmp_path, tables) == (new, [])
    for bad, msg in (
        ("<!-- generated: a -->\nx", "is not closed"),
        ("x\n<!-- /generated -->", "without its start"),
        ("<!-- generated: a -->\n<!-- generated: b -->", "starts inside another"),
    ):
        with pytest.raises(AR.ConfigError, match=msg):
            AR.blocks(bad, "f.md")
    with pytest.raises(AR.ConfigError, match="'nope' is not in tables.json"):
        AR.regenerate("<!-- generated: nope -->\n<!-- /generated -->", tmp_path, tables)
    (tmp_path / "tables.json").write_text('{"t": {"render": "plot"}}')
    with pytest.raises(AR.ConfigError, match="t.render = 'plot': expected one of .*condition_card"):
        AR.load_tables(tmp_path)


def test_threshold_profiles_against_a_hand_computation(tmp_path, monkeypatch, capsys):
    """Every seed drives 0.2 m/s; collisions 1, 2, 3, 9 per 100 m. Over the speed threshold
    (collisions <= 5): 3 of 4 up to 0.2 m/s, none above. Over the collision threshold (speed
    >= 0.2): 1, 2, 3, 3, 4 of 4 at 1, 2, 3, 5, 10 per 100 m."""
    ds = _dataset([True, True, False, False], [1.0, 2.0, 3.0, 9.0])
    r = tables.row({"run": "x", "sonar": "realistic", "progress": 0.0}, ds)
    sp, co = r["profiles"]["speed"], r["profiles"]["collisions_per_100m"]
    assert sp["threshold"][0] == 0.1 and sp["threshold"][-1] == 0.4
    assert [f for t, f in zip(sp["threshold"], sp["fraction"]) if t <= 0.2] == [0.75] * 5
    assert [f for t, f in zip(sp["threshold"], sp["fraction"]) if t > 0.2] == [0.0] * 8
    at = dict(zip(co["threshold"], co["fraction"]))
    assert [at[t] for t in (1.0, 2.0, 3.0, 5.0, 10.0)] == [0.25, 0.5, 0.75, 0.75, 1.0]
    lo, hi = wilson_interval(3, 4)
    assert (co["low"][2], co["high"][2]) == pytest.approx((lo, hi))
    table = RM.profiles_markdown([r])
    cells = "| 75 % | 75 % | 0 % | 0 % | 25 % | 50 % | 75 % | 100 % | 100 % |"
    assert f"| x: realistic, progress 0 {cells}" in table
    # the command line draws them
    from experiments.report import __main__ as cli

    monkeypatch.setattr(cli, "report", lambda *a, **k: ("the report", {"conditions": [r]}))
    png = tmp_path / "p" / "profiles.png"
    assert cli.main([str(tmp_path), "--profiles", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000


def test_the_costs_table_puts_learners_side_by_side_at_the_benchmarks_rate(tmp_path):
    """costs_table: each learner's archived row beside the reference's, the difference of the
    useful fractions with Newcombe's interval, and the time to the first passing check as its
    env steps over one seed's share of the benchmark's rate."""
    import json

    from dcsjax.stats import newcombe_interval
    from experiments.report import archive as AR

    def record(name, learner, k, steps, first, also=()):
        row = {
            "run": name,
            "learner": learner,
            "seeds": 32,
            "trials": 10000 if learner == "dcs" else None,
            "env_steps": [1.9e6, 2.0e6, 2.1e6],
            "useful_at_end": {"k": k, "n": 32, "fraction": k / 32, "wilson95": [0.5, 0.9]},
            "speed": [0.3, 0.4, 0.5],
            "collisions_per_100m": [1.0, 2.0, 3.0],
            "first_check_passed": {"k": 30, "n": 32},
            "env_steps_to_first_check": steps,
            "collisions_to_first_check": first,
            "collisions_total": [900.0, 1000.0, 1100.0],
        }
        (tmp_path / name).mkdir()
        rows = [*also, row]
        (tmp_path / name / "report.json").write_text(json.dumps({"conditions": rows}))
        return row

    dcs = record("dcs", "dcs", 31, [1e5, 2e5, 3e5], [300.0, 400.0, 500.0])
    timed = {"num_envs": 64, "num_steps": 64, "learning_rate": 1e-3, "ent_coef": 0.0}
    # a report made with --versus holds its reference too: the record's own run is its row
    record("ppo", "ppo", 20, [3e5, 4e5, 5e5], None, also=[dcs])
    bench = {
        "seeds": 32,
        "learners": {
            "dcs": {
                "env_steps_per_second_median": 320_000.0,
                "parameters_per_seed": 1900,
                "state_bytes_per_seed": 50_000.0,
            },
            "ppo": {
                "env_steps_per_second_median": 64_000.0,
                "parameters_per_seed": 9669,
                "state_bytes_per_seed": 124_136.0,
                "settings": {"hyper": timed},
            },
        },
    }
    (tmp_path / "bench.json").write_text(json.dumps(bench))
    baseline = {"algo": "ppo", "hyper": timed}
    (tmp_path / "ppo" / "config.json").write_text(json.dumps({"baseline": baseline}))
    spec = {
        "render": "costs_table",
        "reference": {"record": "dcs/report.json", "label": "DCS"},
        "rows": [{"record": "ppo/report.json", "label": "PPO"}],
        "bench": "bench.json",
    }
    dcs_line, ppo_line = AR.render(tmp_path, spec).splitlines()[2:]
    d = newcombe_interval(20, 32, 31, 32)
    diff = f"{100 * d[0]:+.0f} points [{100 * d[1]:+.0f}, {100 * d[2]:+.0f}]"
    # one seed's share: 320,000 / 32 = 10,000 env steps/s, 200,000 steps -> 20 s; PPO 2,000/s
    assert dcs_line.startswith("| DCS | 32 × 10000 | **97 % [")
    assert "| 200,000 | 400; 1,000 | 320,000 | 20 s | 1,900; 50 kB |" in dcs_line
    assert f"| {diff} |" in ppo_line and "| 30 of 32 |" in ppo_line
    assert "| 400,000 | —; 1,000 | 64,000 | 200 s | 9,669; 124 kB |" in ppo_line
    # a row of settings the benchmark did not time (another number of envs): no throughput,
    # time or size; a learning rate or entropy of its own costs the same work per step
    for hyper, priced in (({"num_envs": 512}, False), ({"learning_rate": 3e-4}, True)):
        baseline = {"algo": "ppo", "hyper": {**timed, **hyper}}
        (tmp_path / "ppo" / "config.json").write_text(json.dumps({"baseline": baseline}))
        other = AR.render(tmp_path, spec).splitlines()[3]
        assert f"| {diff} |" in other
        assert other.endswith(
            "| 400,000 | —; 1,000 | 64,000 | 200 s | 9,669; 124 kB |"
            if priced
            else "| 400,000 | —; 1,000 | — | — | — |"
        )
    (tmp_path / "ppo" / "config.json").unlink()
    with pytest.raises(AR.ConfigError, match=r"ppo/report.json: the benchmark's settings need"):
        AR.render(tmp_path, spec)
    spec["rows"][0]["record"] = "dcs/report.json"
    spec["rows"][0]["run"] = "nope"
    with pytest.raises(AR.ConfigError, match=r"holds the conditions \['dcs'\]: name one"):
        AR.render(tmp_path, spec)


def test_the_prior_networks_table_spreads_the_useful_shares_over_networks(tmp_path):
    """prior_networks: per run the networks and seeds per network, and at trial 0 and at the
    end the networks with a useful seed and the per-network share's min / median / max; a run
    of one network is refused, naming the record."""
    from experiments.report import archive as AR

    per = [
        {"network": 0, "seeds": 3, "useful_at_end": 0.0, "useful_at_start": 0.0},
        {"network": 1, "seeds": 5, "useful_at_end": 0.2, "useful_at_start": 0.0},
        {"network": 2, "seeds": 4, "useful_at_end": 0.5, "useful_at_start": 0.25},
    ]
    _archived_run(tmp_path, "pre", {}, by_prior_network=per)
    _archived_run(tmp_path, "one", {})
    spec = {"render": "prior_networks", "rows": [{"record": "pre/report.json", "label": "pre"}]}
    line = AR.render(tmp_path, spec).splitlines()[2]
    assert line == "| pre | 3 (3–5) | 1 of 3; 0 / 0 / 25 % | 2 of 3; 0 / 20 / 50 % |"
    spec["rows"].append({"record": "one/report.json", "label": "one"})
    with pytest.raises(AR.ConfigError, match=r"one/report.json is not a run of several"):
        AR.render(tmp_path, spec)


def test_an_archived_sweeps_grid_point_is_picked_by_its_grid_values(tmp_path):
    """A sweep's record holds one condition per grid point: ``"where"`` picks one by its label's
    grid values; none, or several, is an error naming the record."""
    import json

    from experiments.report import archive as AR

    def point(beta, k):
        label = {"run": "tune", "sonar": "realistic", "progress": 20, "beta_mu": beta}
        return {"run": "tune", "label": label, "useful_at_end": {"k": k, "n": 32}}

    (tmp_path / "tune").mkdir()
    rows = [point(1e-5, 3), point(1e-4, 30)]
    (tmp_path / "tune" / "report.json").write_text(json.dumps({"conditions": rows}))
    spec = {"record": "tune/report.json", "where": {"beta_mu": 1e-4}}
    assert AR._condition(tmp_path, spec)["useful_at_end"]["k"] == 30
    with pytest.raises(AR.ConfigError, match=r"tune/report.json has no condition where"):
        AR._condition(tmp_path, {**spec, "where": {"beta_mu": 3e-4}})
    with pytest.raises(AR.ConfigError, match=r"holds the conditions \['tune', 'tune'\]"):
        AR._condition(tmp_path, {"record": "tune/report.json"})


def test_the_headline_table_rows_come_from_their_records(tmp_path):
    """headline: seeds, learned and useful (bold where asked) with Wilson intervals, speed and
    collisions medians (a standing robot's speed to three digits, 10 or more collisions to
    none), the wanderer's row from a record's episodes, each with its link."""
    from experiments.report import archive as AR

    def frac(k):
        return {"k": k, "n": 128, "fraction": k / 128, "wilson95": list(wilson_interval(k, 128))}

    wanderer = {"speed": [0, 0.341, 0], "collisions_per_100m": [0, 20.04, 0]}
    best = {"learned_at_end": frac(124), "useful_at_end": frac(123), "wanderer": wanderer}
    _archived_run(tmp_path, "best", {}, **best)
    paper = {"learned_at_end": frac(1), "useful_at_end": frac(0)}
    _archived_run(
        tmp_path, "paper", {}, speed=[0, 0.0071, 0.1], collisions_per_100m=[9, 26.4, 51], **paper
    )
    spec = {
        "render": "headline",
        "rows": [
            {"record": "paper/report.json", "label": "paper mode", "link": "r-p"},
            {"record": "best/report.json", "label": "best", "link": "r-best", "bold": True},
            {"record": "best/report.json", "label": "wanderer", "link": "r-best", "wanderer": True},
        ],
    }
    lines = AR.render(tmp_path, spec).splitlines()
    assert lines[1] == "|---|---:|---|---|---|---|"
    assert lines[2] == (
        f"| paper mode | 128 | {RM.pct(frac(1))} | {RM.pct(frac(0))} | 0.007 m/s, 26 | "
        "[results][r-p] |"
    )
    assert RM.pct(frac(1)) == "0.8 % [0.1, 4.3]"
    assert lines[3] == (
        f"| best | 128 | {RM.pct(frac(124))} | **{RM.pct(frac(123))}** | 0.40 m/s, 2.5 | "
        "[results][r-best] |"
    )
    assert lines[4] == "| wanderer | — | — | — | 0.34 m/s, 20.0 | [results][r-best] |"


def _archived_run(archive, name: str, config: dict, **fields) -> None:
    """An archived run ``archive/name``: a report.json of one condition (128 seeds × 10,000
    trials, speed and collision quartiles, and ``fields``) and a config.json of ``config``."""
    import json

    row = {
        "run": name,
        "seeds": 128,
        "trials": 10000,
        "speed": [0.3, 0.4, 0.5],
        "collisions_per_100m": [1.0, 2.5, 3.0],
        **fields,
    }
    (archive / name).mkdir()
    (archive / name / "report.json").write_text(json.dumps({"conditions": [row]}))
    (archive / name / "config.json").write_text(json.dumps({"config": config}))


def test_the_capacity_table_prices_each_capacity_by_the_benchmark(tmp_path):
    """capacity_table: each capacity's row beside the reference's, the difference of the useful
    fractions with Newcombe's interval, and the benchmark's ns per agent-step as a ratio to the
    reference capacity's (1,500 / 3,000 ns: ×0.50); a capacity the benchmark lacks gets no
    cost, and a reference capacity it lacks is refused."""
    import json

    from dcsjax.stats import newcombe_interval
    from experiments.report import archive as AR

    def record(name, n_max, k, units):
        _archived_run(
            tmp_path,
            name,
            {"run": {"root_seed": 3}, "controller": {"n_max": n_max}},
            useful_at_end={"k": k, "n": 128, "fraction": k / 128, "wilson95": [0.1, 0.9]},
            units=[units, units, units],
        )

    record("ref", 100, 124, 100.0)
    record("small", 25, 31, 25.0)
    record("big", 400, 126, 180.0)
    rows = [
        {"n_max": 25, "ns_per_agent_step": 1500.0, "agent_bytes_per_seed": 4000.0},
        {"n_max": 100, "ns_per_agent_step": 3000.0, "agent_bytes_per_seed": 46_000.0},
    ]
    (tmp_path / "scan.json").write_text(json.dumps({"capacity": [{"rows": rows}]}))
    spec = {
        "render": "capacity_table",
        "reference": {"record": "ref/report.json", "label": "the best setting"},
        "rows": [
            {"record": "small/report.json", "label": "fewer"},
            {"record": "big/report.json", "label": "more"},
        ],
        "bench": "scan.json",
    }
    ref, small, big = AR.render(tmp_path, spec).splitlines()[2:]
    d = newcombe_interval(31, 128, 124, 128)
    diff = f"{100 * d[0]:+.0f} points [{100 * d[1]:+.0f}, {100 * d[2]:+.0f}]"
    assert ref.startswith("| 100 (the best setting) | 3 | 128 × 10000 | **97 % [")
    assert ref.endswith("| — | 0.40, 2.5 | 100 | 3,000 (×1.00) | 46.0 kB |")
    assert f"| {diff} | 0.40, 2.5 | 25 | 1,500 (×0.50) | 4.0 kB |" in small
    assert big.endswith("| 180 | — | — |")
    spec["bench"] = "small.json"
    (tmp_path / "small.json").write_text(json.dumps({"capacity": [{"rows": rows[:1]}]}))
    with pytest.raises(AR.ConfigError, match="no row for the reference's n_max = 100"):
        AR.render(tmp_path, spec)


def test_the_rooms_versus_table_compares_seed_shares_with_holm(tmp_path):
    """rooms_versus: rooms summaries against a reference's: seeds useful in >= 90 % of the
    rooms with Wilson's interval and Newcombe's for the difference, the per-seed shares'
    quartiles and Mann-Whitney p, Holm-corrected over the rows that have shares (a summary
    written before the shares were stored gets dashes, and is not in the family)."""
    import json

    from dcsjax.stats import mann_whitney, newcombe_interval
    from experiments.report import archive as AR

    rng = np.random.default_rng(0)

    def summary(name, shares, with_shares=True):
        shares = np.asarray(shares, float)
        row = {
            "min_gap": 1.1,
            "rooms": 50,
            "seeds": shares.size,
            "pairs_useful": float(shares.mean()),
            "seeds_useful_in_90pct_of_rooms": float((shares >= 0.9).mean()),
            "collisions_per_100m": 3.5,
            "wanderer_collisions_per_100m": 5.5,
            "speed": 0.34,
            "wanderer_speed": 0.39,
        }
        if with_shares:
            row["rooms_useful_per_seed"] = shares.tolist()
        (tmp_path / name).mkdir()
        (tmp_path / name / "validation.json").write_text(json.dumps({"summary": [row]}))
        return shares

    ref = summary("ref", rng.integers(25, 47, 32) / 50)
    a = summary("a", rng.integers(35, 50, 32) / 50)
    summary("b", rng.integers(25, 47, 32) / 50, with_shares=False)
    c = summary("c", rng.integers(30, 48, 32) / 50)
    spec = {
        "render": "rooms_versus",
        "reference": {"record": "ref/validation.json", "label": "uniform"},
        "rows": [{"record": f"{n}/validation.json", "label": n.upper()} for n in ("a", "b", "c")],
    }
    r0, ra, rb, rc = AR.render(tmp_path, spec).splitlines()[2:]
    k_ref, k_a = int((ref >= 0.9).sum()), int((a >= 0.9).sum())
    d = newcombe_interval(k_a, 32, k_ref, 32)
    assert f"| {100 * d[0]:+.0f} points [{100 * d[1]:+.0f}, {100 * d[2]:+.0f}] |" in ra
    q = " / ".join(f"{100 * v:.0f}" for v in np.quantile(a, [0.25, 0.5, 0.75]))
    assert f"| {q} |" in ra
    pa, pc = mann_whitney(a, ref).pvalue, mann_whitney(c, ref).pvalue
    lo, hi = sorted([pa, pc])
    holm = {lo: 2 * lo, hi: max(2 * lo, hi)}  # Holm over the two rows with shares
    assert f"| {pa:.2g} ({min(1.0, holm[pa]):.2g}) |" in ra
    assert f"| {pc:.2g} ({min(1.0, holm[pc]):.2g}) |" in rc
    dashes = [line.split(" | ").count("—") for line in (r0, rb)]
    assert dashes == [3, 3]  # the reference: no differences (it has quartiles); B: no shares
    assert r0.startswith("| uniform | 1.1 m | 32 × 50 |")
    # a record of several least gaps: the row names its level, and without one it is refused
    levels = json.loads((tmp_path / "a" / "validation.json").read_text())["summary"]
    levels = [{**levels[0], "min_gap": 2.0, "seeds_useful_in_90pct_of_rooms": 1.0}, levels[0]]
    (tmp_path / "a" / "levels.json").write_text(json.dumps({"summary": levels}))
    spec["rows"] = [{"record": "a/validation.json", "label": "A"}]
    alone = AR.render(tmp_path, spec).splitlines()[3]
    spec["rows"] = [{"record": "a/levels.json", "label": "A", "gap": 1.1}]
    assert AR.render(tmp_path, spec).splitlines()[3] == alone
    spec["rows"] = [{"record": "a/levels.json", "label": "A"}]
    with pytest.raises(AR.ConfigError, match=r"2 least gaps \[2.0, 1.1\]: give the row's \"gap\""):
        AR.render(tmp_path, spec)
    spec["rows"] = [{"record": "a/levels.json", "label": "A", "gap": 1.3}]
    with pytest.raises(AR.ConfigError, match="no least gap 1.3"):
        AR.render(tmp_path, spec)


def test_the_versus_table_shows_the_check_at_trial_0_and_the_versus_renderer(tmp_path):
    """versus_table with ``start``: a column of the seeds useful at the check at trial 0
    (``evaluation.check_at_start``), a dash for a run whose first check came later; the
    ``versus`` renderer gives a ``report --versus`` record's table, Holm's p included, and
    refuses a record without versus rows."""
    import json

    from experiments.report import archive as AR

    def record(name, k_end, check0):
        _archived_run(
            tmp_path,
            name,
            {"run": {"root_seed": 2}},
            useful_at_end={"k": k_end, "n": 128, "fraction": k_end / 128, "wilson95": [0, 1]},
            collisions_total=[900.0, 1000.0, 1100.0],
            collisions_to_first_check=[0.0, 0.0, 10.0],
            checks=[check0],
        )

    def useful(k, trials):
        f = {"k": k, "n": 128, "fraction": k / 128, "wilson95": [k / 128 - 0.01, k / 128]}
        return {"check": 0, "trials_median": trials, "useful": f}

    record("scratch", 124, useful(0, 0.0))
    record("rules", 110, useful(128, 0.0))
    record("old", 120, useful(40, 670.0))
    spec = {
        "render": "versus_table",
        "reference": {"record": "scratch/report.json", "label": "scratch"},
        "rows": [{"record": f"{n}/report.json", "label": n} for n in ("rules", "old")],
        "start": True,
    }
    head, _, ref, rules, old = AR.render(tmp_path, spec).splitlines()
    assert head.split(" | ")[3] == "useful at the check at trial 0"
    assert ref.split(" | ")[3] == RM.pct(useful(0, 0.0)["useful"]) == "0 % [-1, 0]"
    assert rules.split(" | ")[3] == "100 % [99, 100]" and old.split(" | ")[3] == "—"
    del spec["start"]
    assert "trial 0" not in AR.render(tmp_path, spec)
    # "stopped": the seeds that stopped learning early and the median trial of the stop; a dash
    # for a run without early stopping
    stop = json.loads((tmp_path / "rules" / "report.json").read_text())
    stop["conditions"][0] |= {
        "stopped_early": {"k": 64, "n": 128, "fraction": 0.5, "wilson95": [0.41, 0.59]},
        "trials_to_stop": [0.0, 1234.0, 5000.0],
    }
    (tmp_path / "rules" / "report.json").write_text(json.dumps(stop))
    _, _, ref, rules, _ = AR.render(tmp_path, {**spec, "stopped": True}).splitlines()
    assert rules.endswith("| 50 % [41, 59]; 1,234 |") and ref.endswith("| — |")
    # the versus renderer
    label = {"run": "rules", "sonar": "realistic", "progress": 20, "init": "rules"}
    vs = {
        "a": label,
        "reference": {**label, "run": "scratch", "init": "eq16"},
        "learned_difference": [-0.1, -0.2, 0.0],
        "useful_difference": [-0.11, -0.2, -0.02],
        "collisions_total_median_difference": [-74.0, -174.0, 12.0],
        "p_fewer_collisions_total": [0.57, 0.5, 0.64],
        "mann_whitney_p": 0.038,
        "mann_whitney_p_holm": 0.076,
    }
    (tmp_path / "vs.json").write_text(json.dumps({"versus": [vs]}))
    line = AR.render(tmp_path, {"render": "versus", "record": "vs.json"}).splitlines()[2]
    assert "| -11 points [-20, -2] | -74 [-174, +12] | 0.57 [0.50, 0.64] | 0.038 (0.076) |" in line
    (tmp_path / "none.json").write_text(json.dumps({"versus": []}))
    with pytest.raises(AR.ConfigError, match="none.json holds no versus rows"):
        AR.render(tmp_path, {"render": "versus", "record": "none.json"})


def test_the_difficulty_curve_is_the_seeds_useful_per_level_with_wilson_bands(tmp_path, capsys):
    """difficulty_curve: a rooms summary's levels sorted by their least gap, the fraction of
    seeds useful in >= 90 % of the rooms with its Wilson interval; the archive command draws
    the curves of RECORD=LABEL arguments and refuses a malformed one with exit code 2."""
    import json

    from dcsjax.stats import wilson_interval
    from experiments.report import archive as AR
    from experiments.report.drawing import difficulty_curve

    def level(gap, k):
        return {"min_gap": gap, "seeds": 128, "seeds_useful_in_90pct_of_rooms": k / 128}

    summary = [level(2.0, 122), level(1.1, 7), level(1.5, 101)]
    c = difficulty_curve(summary)
    np.testing.assert_array_equal(c["grid"], [1.1, 1.5, 2.0])
    np.testing.assert_allclose(c["mid"], [7 / 128, 101 / 128, 122 / 128])
    np.testing.assert_allclose(c["low"][1], wilson_interval(101, 128)[0])
    np.testing.assert_allclose(c["high"][2], wilson_interval(122, 128)[1])
    # a report's held-out rows give the same curve
    rows = [
        {"min_gap": r["min_gap"], "seeds_useful_in_share": {"k": k, "n": 128}}
        for r, k in zip(summary, (122, 7, 101))
    ]
    for k in ("grid", "mid", "low", "high"):
        np.testing.assert_allclose(difficulty_curve(rows)[k], c[k])
    (tmp_path / "results" / "a").mkdir(parents=True)
    (tmp_path / "results" / "a" / "h.json").write_text(json.dumps({"summary": summary}))
    out = tmp_path / "curve.png"
    argv = ["--root", str(tmp_path), "--difficulty", str(out)]
    assert AR.main([*argv, "a/h.json=from scratch"]) == 0 and out.stat().st_size > 10_000
    assert AR.main([*argv, "a/h.json"]) == 2
    assert "give RECORD=LABEL" in capsys.readouterr().err
