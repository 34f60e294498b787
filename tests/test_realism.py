"""The robot as built: the ``KrangBalanceRealistic-v0`` id and the sweeps beyond the report
(scenario sections ``latency``, ``motor`` and ``sensors``, the comparison's ``realism`` suite)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import krang_env  # noqa: F401  (registers the ids)
from krang_env import scenarios
from krang_env.comparison.suite import REALISM_GROUPS, suite
from krang_env.evaluation import evaluate
from krang_env.policies import LQRPolicy
from krang_env.registration import REALISTIC_DRIVE, REALISTIC_IMU, VARIANTS
from krang_env.tune import tuned_policy

REALISTIC = "KrangBalanceRealistic-v0"


def test_the_realistic_id_combines_the_drive_and_the_imu():
    assert VARIANTS[REALISTIC][0] == {**REALISTIC_DRIVE, **REALISTIC_IMU}
    env = gym.make(REALISTIC).unwrapped
    config = env.task_config
    assert config.sensor_encoder_cpr == REALISTIC_DRIVE["sensor_encoder_cpr"]
    assert config.sensor_tilt_tau == REALISTIC_IMU["sensor_tilt_tau"]
    assert config.current_time_constant == REALISTIC_DRIVE["current_time_constant"]


def test_lqr_keeps_the_realistic_robot_up_and_every_episode_draws_its_own_drive():
    """The id is a robot the reference can balance: LQR (Q = I) keeps 16 of 16 up for the
    registered 10 s, while the measurements differ from the truth and each env's latency and
    bus voltage are drawn from their ranges."""
    n = 16
    env = gym.make_vec(REALISTIC, num_envs=n, vectorization_mode="vector_entry_point")
    policy = LQRPolicy()
    obs, info = env.reset(seed=2)
    batch = env.unwrapped.batch
    delays = np.array([batch.action_delay(i) for i in range(n)])
    volts = np.array([batch.supply_voltage(i) for i in range(n)])
    low, high = REALISTIC_DRIVE["action_delay_range"]
    assert np.all((low <= delays) & (delays <= high)) and len(set(delays)) == n
    low, high = REALISTIC_DRIVE["supply_voltage_range"]
    assert np.all((low <= volts) & (volts <= high)) and len(set(volts)) == n
    fell = np.zeros(n, dtype=bool)
    errors = []
    for _ in range(gym.spec(REALISTIC).max_episode_steps):
        actions, _ = policy.predict(obs, deterministic=True)
        obs, _, terminated, truncated, info = env.step(actions)
        fell |= terminated
        errors.append(np.abs(obs - info["state"]).max(axis=0))
        if truncated.any():
            break
    assert truncated.all() and not fell.any()
    # Every measured component is off the truth at some step (encoder counts, IMU, filter).
    assert np.all(np.max(errors, axis=0) > 0.0)
    env.close()


def test_every_realism_scenario_is_in_the_suite_and_its_section():
    in_suite = [s.name for group in suite("realism").values() for s in group]
    assert sorted(in_suite) == sorted(n for section in scenarios.REALISM_SECTIONS for n in scenarios.names(section))
    assert set(REALISM_GROUPS) == set(scenarios.REALISM_SECTIONS)
    for name in in_suite:
        assert scenarios.get(name).policy_overrides == {"position_control": False}


@pytest.mark.slow
@pytest.mark.parametrize(
    ("first", "last"),
    [
        ("latency_2ms", "latency_300ms"),
        ("supply_24V", "supply_5V"),
        ("imu_realistic", "imu_gyro_noise_60deg_s"),
        ("sensor_period_100ms", "sensor_period_500ms"),
    ],
)
def test_each_sweep_starts_where_the_references_hold_and_ends_where_they_break(first, last):
    """A sweep is wide enough: LQR (Q = I) and LQR (tuned) keep every episode of its first
    scenario up and lose episodes in its last."""
    for policy in (LQRPolicy(), tuned_policy()):
        results = evaluate(policy, [first, last], episodes=4, seed=0).results
        kept = {r.name: sum(e.success for e in r.episodes) for r in results}
        assert kept[first] == 4 and kept[last] < 4, (policy, kept)
