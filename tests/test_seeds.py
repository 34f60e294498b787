"""The seed ranges of each purpose (krang_env.seeds) and the checks that keep them apart."""

from __future__ import annotations

import itertools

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
