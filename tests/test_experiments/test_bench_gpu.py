"""The prepared accelerator scaling script (experiments.bench.gpu): the scan's stopping rules
with a fake measurement, and one real size on the CPU."""

import json

import pytest

from experiments.bench import gpu as G


def _fake(limit: int, seconds=lambda n: n / 1000.0):
    """A measurement that runs out of memory above ``limit`` seeds; throughput saturates."""
    calls = []

    def run_one(n, with_numpy, left):
        calls.append((n, with_numpy))
        if n > limit:
            return G.Outcome(n, "out_of_memory", seconds=1.0, message="RESOURCE_EXHAUSTED: x")
        row = {"agent_steps_per_s": 1e6 * min(n, 4096) / 4096, "state_bytes_per_seed": 5e4}
        numpy = {"steps_per_s": 500.0} if with_numpy else None
        return G.Outcome(n, "ok", row, numpy, {"devices": ["gpu:0"]}, seconds(n))

    return run_one, calls


def test_sizes_double_up_to_the_limit():
    assert G.sizes(1024, 9000) == [1024, 2048, 4096, 8192]
    assert G.sizes(3, 3) == [3]
    with pytest.raises(ValueError, match="--start"):
        G.sizes(0, 8)


def test_the_scan_stops_at_the_memory_limit_and_reports_the_best_size():
    run_one, calls = _fake(limit=16384)
    outcomes, ended = G.scan(run_one, G.sizes(1024, 2**20), budget=1e9)
    assert [c[0] for c in calls] == [1024, 2048, 4096, 8192, 16384, 32768]
    assert [c[1] for c in calls] == [True] + [False] * 5  # the NumPy reference once
    assert ended.startswith("memory limit: 32768 seeds")
    rec = G.gpu_report(outcomes, ended, ["--start", "1024"])
    assert rec["best"] == {"seeds": 4096, "agent_steps_per_s": 1e6}  # first of the plateau
    assert rec["ratio_best_to_numpy"] == pytest.approx(1e6 / 500.0)
    assert rec["target_met"] is False
    assert [r["status"] for r in rec["sizes"]][-1] == "out_of_memory"
    assert "| 32768 | out_of_memory | — |" in G.markdown(rec)


def test_the_scan_does_not_start_a_size_the_budget_cannot_hold():
    run_one, calls = _fake(limit=2**30, seconds=lambda n: n / 100.0)  # 1024 seeds: 10.24 s
    outcomes, ended = G.scan(run_one, G.sizes(1024, 2**20), budget=50.0)
    # 1024 (10 s) and 2048 (20 s) run; 4096 would need ~41 s with < 20 s left
    assert [o.seeds for o in outcomes] == [1024, 2048]
    assert ended.startswith("budget:") and "4096 seeds" in ended


def test_one_real_size_on_the_cpu(tmp_path):
    out = tmp_path / "gpu.json"
    argv = ["--start", "4", "--max-seeds", "4", "--steps", "100", "--repeats", "1"]
    code = G.main([*argv, "--numpy-steps", "50", "--out", str(out)])
    assert code == 0
    rec = json.loads(out.read_text())
    (row,) = rec["sizes"]
    assert row["status"] == "ok" and row["steps"] == 100
    assert rec["best"]["agent_steps_per_s"] == row["agent_steps_per_s"]
    assert rec["ratio_best_to_numpy"] == pytest.approx(
        row["agent_steps_per_s"] / rec["numpy_one_seed"]["steps_per_s"]
    )
    assert rec["ended"] == "all sizes up to 4 seeds measured"
    assert rec["machine"]["backend"] == "cpu"
    assert out.with_suffix(".png").stat().st_size > 1000
    assert G.main(["--start", "8", "--max-seeds", "4", "--out", str(out)]) == 2
