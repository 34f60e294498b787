"""The seed ranges of each purpose (krang_env.seeds) and the checks that keep them apart."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from krang_env import seeds
from krang_env.seeds import EVALUATION, TRAINING, TUNING, VALIDATION, check_within, training_seed


def test_the_ranges_are_pairwise_disjoint():
    for a, b in itertools.combinations(seeds.RANGES.values(), 2):
        assert a.stop <= b.start or b.stop <= a.start, (a, b)


def test_a_run_that_leaves_its_range_is_refused_and_the_clash_is_named():
    check_within(EVALUATION, 0, 10_000)
    with pytest.raises(ValueError, match="overlap the tuning seeds"):
        check_within(EVALUATION, 9_990, 20, "--seed")
    with pytest.raises(ValueError, match="--seed"):
        check_within(VALIDATION, 0, 10, "--seed")
    with pytest.raises(ValueError):
        check_within(TUNING, TUNING.start, 0)


def test_training_envs_are_seeded_apart_per_training_seed():
    first = [training_seed(s, 16) for s in range(5)]
    assert all(f in TRAINING for f in first)
    spans = [set(range(f, f + 16)) for f in first]
    assert all(not (a & b) for a, b in itertools.combinations(spans, 2))
    with pytest.raises(ValueError, match="n_envs"):
        training_seed(0, 1001)
    with pytest.raises(ValueError, match="seed"):
        training_seed(-1, 16)


def test_tuning_checks_its_seeds():
    from krang_env.control.tune import tune

    with pytest.raises(ValueError, match="tuning"):
        tune("lqr", seed=5_000, episodes=1, maxiter=1, popsize=2)


def test_rllibs_runner_seeds_are_moved_into_the_training_seeds():
    """RLlib resets runner w's envs with ``config.seed + w``: an evaluation seed. The training
    env RLlib builds (no Ray needed to build it) seeds them apart, single and vector alike,
    and leaves an unseeded reset unseeded."""
    import gymnasium

    from krang_env.integrations.rllib import training_env

    for num_envs in (1, 4):
        config = {"num_envs": num_envs} if num_envs > 1 else {}
        env = training_env("KrangBalance-v0", 1.0, config)
        moved, _ = env.reset(seed=3)
        first = training_seed(3, num_envs)
        assert first in TRAINING
        if num_envs > 1:
            plain = gymnasium.make_vec("KrangBalance-v0", num_envs=num_envs, vectorization_mode="vector_entry_point")
        else:
            plain = gymnasium.make("KrangBalance-v0")
        expected, _ = plain.reset(seed=first)
        as_given, _ = plain.reset(seed=3)
        np.testing.assert_array_equal(moved, expected)
        assert not np.array_equal(moved, as_given)
        env.reset()  # unseeded: the stream goes on
        env.close()
        plain.close()
