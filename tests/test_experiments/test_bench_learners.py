"""The learners' throughput benchmark counts env steps as both learners' budgets count them."""

import json

import numpy as np
import pytest

from experiments.bench import learners as L


def test_dcs_env_steps_are_the_iterations_less_one_orientation_pass_per_trial(tiny_config):
    """A DCS chunk of S loop iterations over N runs drives N*S steps less one orientation
    pass for every trial that ended (give or take the pass of a trial that ends at the chunk's
    last iteration, at most one per run)."""
    cfg = tiny_config(trials=200, chunk_steps=300)
    side = L.DCSSide(cfg, 300)
    n = cfg["run"]["seeds"]
    for _ in range(3):
        before = np.asarray(side.carry["trial"]).sum()
        steps = side.run()
        ended = np.asarray(side.carry["trial"]).sum() - before
        assert ended > 0
        assert abs(steps - (n * 300 - ended)) <= n
    sizes = side.sizes(n)
    n_max, dim = cfg["controller"]["n_max"], side.setup.program.ctl.obs_dim
    assert sizes["parameters_per_seed"] == n_max * (dim + n_max + 2 * 2 + 1)


def test_the_benchmark_reports_every_round_and_refuses_bad_learners(capsys, tmp_path):
    out = tmp_path / "b.json"
    args = ["--seeds", "2", "--rounds", "2", "--learners", "dcs,ppo", "--dcs-steps", "200"]
    assert L.main([*args, "--ppo-env-steps", "4096", "--out", str(out)]) == 0
    rec = json.loads(out.read_text())
    capsys.readouterr()
    ppo, dcs = rec["learners"]["ppo"], rec["learners"]["dcs"]
    # PPO runs whole iterations: 64 envs x 64 steps per seed
    assert [r["env_steps"] for r in ppo["rounds"]] == [2 * 4096, 2 * 4096]
    rates = [r["env_steps"] / r["seconds"] for r in ppo["rounds"]]
    assert ppo["env_steps_per_second_median"] == pytest.approx(float(np.median(rates)))
    want = ppo["env_steps_per_second_median"] / dcs["env_steps_per_second_median"]
    assert ppo["relative_to_dcs"] == pytest.approx(want)
    assert ppo["state_bytes_per_seed"] > 4 * ppo["parameters_per_seed"]
    assert L.main(["--learners", "dcs,a2c"]) == 2
    assert "--learners = 'dcs,a2c'" in capsys.readouterr().err
