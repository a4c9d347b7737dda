"""The random streams (:mod:`experiments.avoidance.streams`): no stream of a run draws from a
key that a training step of any run uses, and the streams are distinct from each other."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from experiments.avoidance import streams as S

N_STEPS = 4000  # training steps enumerated per run
N_RUNS = 3


def as_set(keys) -> set[tuple[int, int]]:
    a = np.asarray(keys, np.uint32).reshape(-1, 2)
    return {(int(x), int(y)) for x, y in a}


def split_all(keys, n: int):
    """``keys`` and their ``split(k, n)`` parts (a reset splits its key in two, a step in 3)."""
    flat = np.asarray(keys).reshape(-1, 2)
    return np.concatenate(
        [flat, np.asarray(jax.vmap(lambda k: jax.random.split(k, n))(flat)).reshape(-1, 2)]
    )


@pytest.fixture(scope="module")
def runs():
    return S.run_keys(1, N_RUNS)


@pytest.fixture(scope="module")
def training_keys(runs):
    """Every key the first N_STEPS training steps of every run draw from (before and after
    the 3-way split)."""
    train = S.stream(runs, "train")
    out = set()
    for r in range(N_RUNS):
        steps = np.arange(N_STEPS)
        pre = jax.vmap(lambda s, k=train[r]: jax.random.fold_in(k, s))(steps)
        out |= as_set(split_all(pre, 3))
    return out


def episode_family(ep_keys, n_steps: int = 300):
    """An episode's keys: the episode key, its reset (and the reset's split), its step base
    and the keys of its first ``n_steps`` steps (and their splits)."""
    ep = np.asarray(ep_keys).reshape(-1, 2)
    reset = jax.vmap(S.reset_key)(ep)
    base = jax.vmap(S.step_base)(ep)
    steps = jax.vmap(lambda b: jax.vmap(lambda t: jax.random.fold_in(b, t))(np.arange(n_steps)))(
        base
    )
    return as_set(ep) | as_set(split_all(reset, 2)) | as_set(base) | as_set(split_all(steps, 3))


def other_streams(runs) -> dict[str, set]:
    fam = {}
    init = S.stream(runs, "init")
    fam["init"] = as_set(split_all(init, 2))
    fam["eval"] = episode_family(
        np.stack([S.episode_keys(S.stream(runs, "eval"), c, 1) for c in range(40)])
    )
    fam["check"] = episode_family(
        np.stack([S.episode_keys(S.stream(runs, "check"), i, 8) for i in range(6)]), 60
    )
    fam["final"] = episode_family(
        np.stack([S.episode_keys(S.stream(runs, "final"), j, 32) for j in range(6)]), 60
    )
    fam["trajectory"] = episode_family(
        np.stack([S.episode_keys(S.stream(runs, "trajectory"), i, 1) for i in range(2)])
    )
    fam["reeval"] = episode_family(S.episode_keys(S.stream(runs, "reeval"), 0, 4), 60)
    fam["start_check"] = episode_family(S.episode_keys(S.stream(runs, "start_check"), 0, 8), 60)
    fam["rooms"] = episode_family(
        np.stack([S.episode_keys(S.stream(runs, "rooms"), m, 8) for m in range(8)]), 60
    )
    # training across rooms: segment j's room draw and its reset (which splits its key)
    w = S.stream(runs, "worlds")
    segs = [jax.vmap(S.segment_keys)(w, np.full(N_RUNS, j, np.int32)) for j in range(200)]
    fam["worlds"] = as_set(split_all(np.stack([d for d, _ in segs]), 2)) | as_set(
        split_all(np.stack([r for _, r in segs]), 2)
    )
    # a baseline learner's key (rejax splits it for its inits and its own key chain)
    fam["baseline"] = as_set(split_all(S.stream(runs, "baseline"), 2))
    # the pre-trained network's draw (controller.pretrain_networks > 1)
    p = S.stream(runs, "prior")
    fam["prior"] = as_set(jax.vmap(lambda k: jax.random.fold_in(k, 0))(p))
    return fam


def test_no_stream_draws_from_a_training_steps_key(runs, training_keys):
    fam = other_streams(runs)
    assert set(fam) == set(S.RUN_STREAMS) - {"train"}
    for name, keys in fam.items():
        assert not keys & training_keys, f"stream {name} reuses a training step's key"


def test_the_streams_are_distinct_from_each_other(runs):
    fam = other_streams(runs)
    names = list(fam)
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            assert not fam[a] & fam[b], f"streams {a} and {b} share a key"


def test_the_check_would_catch_the_old_salted_keys(runs, training_keys):
    """Salts folded into the run key directly (the scheme the table replaced: 977 + i for the
    final evaluation's conditions) are keys of the *run key's* steps: the detector sees them
    when training steps draw from the run key itself, as they once did."""
    k = np.asarray(runs[0])
    old_steps = as_set(
        split_all(jax.vmap(lambda s: jax.random.fold_in(k, s))(np.arange(N_STEPS)), 3)
    )
    old_final = as_set(jax.random.fold_in(k, 977))
    old_eval = as_set(jax.random.fold_in(jax.random.fold_in(k, 5), 1))  # chunk 5's evaluation
    assert old_final <= old_steps and old_eval <= old_steps
    # and today's final stream and step keys are apart
    assert not as_set(S.stream(runs[:1], "final")) & training_keys


def test_adding_seeds_leaves_the_runs_keys_unchanged():
    np.testing.assert_array_equal(S.run_keys(7, 3), S.run_keys(7, 10)[:3])
    assert not as_set(S.run_keys(7, 3)) & as_set(S.run_keys(8, 3))


def test_the_stream_table_has_distinct_indices():
    assert len(set(S.RUN_STREAMS.values())) == len(S.RUN_STREAMS)
    assert S.RUN_STREAMS["train"] == 0
