"""The tuned linear reference: the search improves on Q = I, the seed sets stay apart, the
shipped gains load and beat Q = I where they were tuned to, and largest_noise against brute
force."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

from krang_env.control.policies import GainPolicy, LQRPolicy
from krang_env.control.tune import (
    HELD_OUT_SEED,
    TUNING_GROUPS,
    TUNING_SEED,
    Objective,
    check_disjoint,
    load_tuned,
    tune,
    tuned_policy,
)
from krang_env.envs import KrangBalanceVectorEnv
from krang_env.studies.comparison.robustness import largest_noise, survives

pytest.importorskip("scipy")


@pytest.fixture(scope="module")
def small_objective() -> Objective:
    return Objective(TUNING_SEED, episodes=4)


@pytest.mark.parametrize("space", ["lqr", "gains"])
def test_a_small_search_beats_q_identity_on_its_tuning_seeds(small_objective, space):
    before = float(small_objective(LQRPolicy().gains[None, :])[0])
    result = tune(space, objective=small_objective, maxiter=3, popsize=3, optimizer_seed=1)
    assert result.objective < before
    # The reported objective is the objective of the reported gains, not a stale value.
    assert float(small_objective(result.gains[None, :])[0]) == pytest.approx(result.objective)
    assert result.generations <= 3 and result.evaluations > 0 and len(result.history) == result.generations


def test_tuning_and_held_out_seeds_are_disjoint_in_the_code_path():
    tuning, held_out = Objective(TUNING_SEED, episodes=3), Objective(HELD_OUT_SEED, episodes=3)
    flat = lambda seeds: {s for group in seeds for s in group}  # noqa: E731
    assert len(tuning.seeds) == len(TUNING_GROUPS)
    assert not flat(tuning.seeds) & flat(held_out.seeds)
    # The Q = I reference costs differ because the episodes differ.
    assert not np.allclose(tuning.reference_costs, held_out.reference_costs)
    with pytest.raises(ValueError, match="tuning_seed"):
        check_disjoint(HELD_OUT_SEED + 5, HELD_OUT_SEED, 3)
    with pytest.raises(ValueError, match="tuning_seed"):
        tune("lqr", seed=HELD_OUT_SEED + 100, episodes=2, maxiter=1)


def test_the_shipped_record_keeps_its_seed_sets_apart_and_reproduces_its_held_out_figures():
    record = load_tuned()
    tuning = {s for group in record["tuning_seeds"] for s in group}
    held_out = {s for group in record["held_out_seeds"] for s in group}
    assert tuning and held_out and not tuning & held_out
    assert min(held_out) == HELD_OUT_SEED
    episodes = len(record["held_out_seeds"][0])
    entry = record["designs"][record["reference"]]
    # Re-running the held-out objective on the stored gains gives the stored numbers.
    report = Objective(HELD_OUT_SEED, episodes).report(np.array(entry["K"]))
    assert report["success_rate"] == pytest.approx(entry["held_out"]["success_rate"])
    assert report["objective"] == pytest.approx(entry["held_out"]["objective"], rel=1e-9)


def test_the_shipped_policy_survives_a_kick_q_identity_does_not():
    policy = tuned_policy().with_overrides(position_control=False)
    reference = LQRPolicy(position_control=False)
    kicks = [(14_000.0, 0.0, 0.1), (-14_000.0, 0.0, 0.1)]
    assert survives(policy, impulses=kicks).all()
    assert not survives(reference, impulses=kicks).any()
    assert np.array_equal(policy.gains[[0, 1, 3]], tuned_policy().gains[[0, 1, 3]]) and policy.gains[2] == 0.0


def test_every_design_of_the_record_loads_as_its_own_policy():
    record = load_tuned()
    for name, entry in record["designs"].items():
        policy = tuned_policy(name)
        np.testing.assert_allclose(policy.gains, entry["K"], rtol=1e-6)
        assert isinstance(policy, LQRPolicy if entry["weights"] else GainPolicy)
    with pytest.raises(ValueError, match="design"):
        tuned_policy("pid")


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"space": "pid"}, "space"),
        ({"maxiter": 0}, "maxiter"),
        ({"popsize": 1}, "popsize"),
        ({"popsize": 2**40}, "popsize"),
        ({"maxiter": 2**62}, "maxiter"),
        ({"tol": 0.0}, "tol"),
        ({"tol": float("nan")}, "tol"),
        ({"episodes": 0}, "episodes"),
        ({"episodes": 10_000}, "episodes"),
        ({"optimizer_seed": -1}, "optimizer_seed"),
        ({"maxiter": 2.5}, "maxiter"),
    ],
)
def test_bad_tuner_arguments_name_themselves(kwargs, name):
    with pytest.raises(ValueError, match=name):
        tune(**kwargs)


def test_objective_rejects_gains_of_the_wrong_shape(small_objective):
    with pytest.raises(ValueError, match="gains"):
        small_objective.evaluate(np.zeros((2, 3)))
    # Non-finite candidates count as fallen everywhere: the worst objective, (n + 1) / n.
    n = small_objective.episodes * len(TUNING_GROUPS)
    assert small_objective(np.full((1, 4), np.nan))[0] == pytest.approx((n + 1) / n)


def _brute_force_survives(policy, std: float, episodes: int, duration: float) -> bool:
    """Every one of ``episodes`` runs from rest with noise ``std`` on phi, a plain loop."""
    steps = int(round(duration / 0.002))
    env = KrangBalanceVectorEnv(
        episodes,
        max_episode_steps=steps,
        kick_probability=0.0,
        noise_std=(std, 0.0, 0.0, 0.0),
        autoreset_mode=AutoresetMode.DISABLED,
    )
    obs, _ = env.reset(seed=0, options={"initial_state": np.zeros((episodes, 4)), "impulse": None})
    fell = np.zeros(episodes, dtype=bool)
    for _ in range(steps):
        obs, _, terminated, truncated, _ = env.step(policy.predict(obs)[0])
        fell |= terminated
        if (terminated | truncated).all():
            break
    env.close()
    return not fell.any()


@pytest.mark.parametrize("gains", [[-225.07, -70.28, 0.0, -7.78], [-60.0, -12.0, 0.0, -2.0]])
def test_largest_noise_matches_brute_force_on_its_grid(gains):
    # One round (resolution above the grid spacing): the answer is the grid value below the
    # first level at which some episode fell.
    policy = GainPolicy(gains)
    grid = np.linspace(0.0, 1.2, 7)[1:]
    found = largest_noise(policy, high=1.2, resolution=0.25, points=6, episodes=3, duration=3.0)
    ok = [_brute_force_survives(policy, std, 3, 3.0) for std in grid]
    expected = 1.2 if all(ok) else (0.0 if not ok[0] else float(grid[ok.index(False) - 1]))
    assert found == pytest.approx(expected)
    assert not all(ok)  # the grid brackets a failure, so the comparison means something


@pytest.mark.parametrize(
    ("kwargs", "name"), [({"high": -1.0}, "high"), ({"resolution": 2.0}, "resolution"), ({"episodes": 0}, "episodes")]
)
def test_largest_noise_rejects_bad_arguments(kwargs, name):
    with pytest.raises(ValueError, match=name):
        largest_noise(LQRPolicy(), **kwargs)
