"""The robot as built: the ``KrangBalanceRealistic-v0`` id and the sweeps beyond the report
(scenario sections ``latency``, ``motor`` and ``sensors``, the comparison's ``realism`` suite)."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import krang_env  # noqa: F401  (registers the ids)
from krang_env._core import MAX_BACKLASH
from krang_env.control.policies import LQRPolicy
from krang_env.control.tune import tuned_policy
from krang_env.envs.registration import REALISTIC_DRIVE, REALISTIC_IMU, VARIANTS
from krang_env.evaluation import evaluate, scenarios
from krang_env.studies.comparison import Controller, compare
from krang_env.studies.comparison.robustness import (
    NOMINAL_SUPPLY_VOLTAGE,
    REALISM_DURATION,
    SEARCH_CURRENT_TIME_CONSTANT,
    _survives_tasks,
    coarsest_encoder,
    largest_latency,
    lowest_supply_voltage,
    widest_backlash,
)
from krang_env.studies.comparison.suite import REALISM_GROUPS, suite

REALISTIC = "KrangBalanceRealistic-v0"


def test_the_realistic_id_combines_the_drive_and_the_imu():
    assert VARIANTS[REALISTIC][0] == {**REALISTIC_DRIVE, **REALISTIC_IMU}
    env = gym.make(REALISTIC).unwrapped
    config = env.task_config
    assert config.sensor_encoder_cpr == REALISTIC_DRIVE["sensor_encoder_cpr"]
    assert config.sensor_tilt_tau == REALISTIC_IMU["sensor_tilt_tau"]
    assert config.current_time_constant == REALISTIC_DRIVE["current_time_constant"]
    assert config.backlash_range == tuple(REALISTIC_DRIVE["backlash_range"])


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


# -- What a controller survives of a robot as built --------------------------------------------


def _no_x(policy):
    return policy.with_overrides(**scenarios.get("latency_2ms").policy_overrides)


def test_largest_latency_is_the_survival_boundary():
    """On a coarse grid (fast), the latency found is survived by the kick of both signs with
    every grid delay below it, and a delay one grid step above it topples the loop."""
    policy = _no_x(LQRPolicy())
    found = largest_latency(policy, high=200.0, resolution=10.0, points=5)
    assert 60.0 < found < 200.0
    below = [{"action_delay": d} for d in np.linspace(1.0, found, 4)]
    assert _survives_tasks(policy, below, REALISM_DURATION).all()
    assert not _survives_tasks(policy, [{"action_delay": found + 10.0}], REALISM_DURATION).any()


def test_lowest_supply_voltage_is_the_survival_boundary():
    policy = _no_x(LQRPolicy())
    found = lowest_supply_voltage(policy, resolution=0.5, points=6)
    assert 1.0 < found < NOMINAL_SUPPLY_VOLTAGE
    motor = {"current_time_constant": SEARCH_CURRENT_TIME_CONSTANT}
    held = [{**motor, "supply_voltage": v} for v in np.linspace(found, NOMINAL_SUPPLY_VOLTAGE, 4)]
    assert _survives_tasks(policy, held, REALISM_DURATION).all()
    assert not _survives_tasks(policy, [{**motor, "supply_voltage": found - 0.5}], REALISM_DURATION).any()


def test_widest_backlash_is_the_largest_accepted_for_lqr_and_none_for_a_falling_policy():
    """LQR without its x gain keeps the kick up with every accepted gear play (its currents
    cross the gap only at reversals); a policy that pushes full current falls at once."""
    assert widest_backlash(_no_x(LQRPolicy()), resolution=0.02, points=3) == MAX_BACKLASH

    class Pushes:
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            return np.full((len(obs), 1), 50.0, np.float32), state

    assert widest_backlash(Pushes(), resolution=0.02, points=3) == 0.0


def test_coarsest_encoder_is_the_last_rung_of_an_unbroken_run():
    """LQR without its x gain balances on any encoder (xdot's quantisation costs it only
    brief full-current pulses); a policy that falls with the finest gets NaN."""
    assert coarsest_encoder(_no_x(LQRPolicy()), ladder=(1024, 16, 1)) == 1.0

    class Pushes:
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            return np.full((len(obs), 1), 50.0, np.float32), state

    assert math.isnan(coarsest_encoder(Pushes(), ladder=(1024, 16)))


def test_the_realism_table_lists_every_search_and_a_dash_where_left_out():
    lqr = Controller("LQR (Q = I)", "LQR (Q = I)", LQRPolicy())
    result = compare([lqr], suite={"latency": ["latency_2ms"]}, episodes=1, robustness=False)
    result.realism[lqr.label] = {"latency": 50.0, "voltage": 5.5, "encoder": math.nan, "backlash": 0.01}
    (row,) = result.realism_rows()
    assert row["largest_latency_s"] == pytest.approx(0.1) and row["lowest_supply_V"] == 5.5
    assert row["widest_backlash_deg"] == pytest.approx(math.degrees(0.01))
    assert "| LQR (Q = I) | LQR (Q = I) | 100 | 5.50 | – | 0.57 |" in result.to_markdown()
