"""The LQR, LQG and fixed-gain reference policies (krang_env.control.policies)."""

from __future__ import annotations

import functools
import math

import gymnasium as gym
import numpy as np
import pytest

import krang_env  # noqa: F401  (registers the envs)
from krang_env import KrangParams, discretize, dlqr, linearize, lqr
from krang_env.control.policies import GainPolicy, LQGPolicy, LQRPolicy

REPORT_K = np.array([-225.8715, -70.5301, -1.0000, -7.8310])

#: A fixed-gain policy with the report's gains, constructible like the LQR classes.
ReportGains = functools.partial(GainPolicy, REPORT_K)


# -- gains ------------------------------------------------------------------------------------


def test_default_gains_are_the_dlqr_of_the_discretised_model():
    K = dlqr(*discretize(*linearize(KrangParams()), 0.002), np.eye(4), np.eye(1))[0]
    policy = LQRPolicy()
    np.testing.assert_array_equal(policy.K, K)
    np.testing.assert_array_equal(policy.gains, K[0])
    assert policy.K.shape == (1, 4) and policy.gains.shape == (4,)


def test_continuous_design_reproduces_the_report_gain():
    policy = LQRPolicy(discrete=False)
    np.testing.assert_array_equal(np.round(policy.gains, 4), REPORT_K)
    np.testing.assert_array_equal(policy.K, lqr(*linearize(), np.eye(4), np.eye(1))[0])


@pytest.mark.parametrize("discrete", [True, False])
def test_position_control_off_zeroes_only_the_x_gain(discrete):
    full = LQRPolicy(discrete=discrete)
    no_x = LQRPolicy(discrete=discrete, position_control=False)
    assert no_x.gains[2] == 0.0 and full.gains[2] != 0.0
    np.testing.assert_array_equal(no_x.gains[[0, 1, 3]], full.gains[[0, 1, 3]])


def test_gains_follow_model_params_else_params():
    nominal = LQRPolicy().gains
    light = KrangParams(body_mass=0.2 * 135.18)
    wrong = LQRPolicy(model_params=light)
    assert not np.allclose(wrong.gains, nominal)
    assert wrong.model == light and wrong.params is None
    # model_params takes precedence over params; params alone sets the model.
    np.testing.assert_array_equal(LQRPolicy(params=light).gains, wrong.gains)
    np.testing.assert_array_equal(LQRPolicy(params=light, model_params=KrangParams()).gains, nominal)
    expected = dlqr(*discretize(*linearize(light), 0.002), np.eye(4), np.eye(1))[0][0]
    np.testing.assert_array_equal(wrong.gains, expected)


def test_weights_and_period_change_the_gains():
    assert not np.allclose(LQRPolicy(R=10.0).gains, LQRPolicy().gains)
    assert not np.allclose(LQRPolicy(Q=np.diag([10.0, 1, 1, 1])).gains, LQRPolicy().gains)
    assert not np.allclose(LQRPolicy(control_period=0.05).gains, LQRPolicy().gains)


def test_with_overrides_builds_a_new_policy():
    base = LQRPolicy()
    changed = base.with_overrides(position_control=False, max_current=None)
    assert isinstance(changed, LQRPolicy) and changed is not base
    assert changed.gains[2] == 0.0 and changed.max_current is None
    assert base.gains[2] != 0.0 and base.max_current == 50.0
    lqg = LQGPolicy(measurement_noise=np.eye(2) * 4).with_overrides(position_control=False)
    assert isinstance(lqg, LQGPolicy) and lqg.measurement_noise[0, 0] == 4.0
    with pytest.raises(TypeError, match="bogus"):
        base.with_overrides(bogus=1)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"Q": np.eye(3)}, "Q"),
        ({"R": np.eye(2)}, "R"),
        ({"control_period": 0.0}, "control_period"),
        ({"max_current": -1.0}, "max_current"),
        ({"params": {"body_mass": 1.0}}, "params"),
        ({"model_params": 3}, "model_params"),
    ],
)
def test_invalid_arguments_are_named(kwargs, match):
    with pytest.raises((ValueError, TypeError), match=match):
        LQRPolicy(**kwargs)


def test_gain_policy_keeps_its_gains_and_overrides_what_it_has():
    policy = GainPolicy(REPORT_K)
    np.testing.assert_array_equal(policy.gains, REPORT_K)
    assert policy.K.shape == (1, 4) and not policy.gains.flags.writeable
    no_x = policy.with_overrides(position_control=False)
    np.testing.assert_array_equal(no_x.gains, [REPORT_K[0], REPORT_K[1], 0.0, REPORT_K[3]])
    assert policy.gains[2] == REPORT_K[2]  # the original is unchanged
    assert policy.with_overrides(max_current=None).max_current is None
    with pytest.raises(TypeError, match="model_params"):
        policy.with_overrides(model_params=KrangParams())


@pytest.mark.parametrize(
    ("gains", "error"), [([1.0, 2.0, 3.0], ValueError), ([0.0, np.inf, 0.0, 0.0], ValueError), (["a"] * 4, TypeError)]
)
def test_gain_policy_rejects_bad_gains(gains, error):
    with pytest.raises(error, match="gains"):
        GainPolicy(gains)


# -- predict ----------------------------------------------------------------------------------


@pytest.mark.parametrize("cls", [LQRPolicy, LQGPolicy, ReportGains])
def test_predict_single_and_batched(cls):
    policy = cls()
    obs = np.array([0.01, -0.02, 0.3, 0.1], dtype=np.float32)
    action, state = policy.predict(obs)
    assert action.shape == (1,) and action.dtype == np.float32 and state is None
    np.testing.assert_allclose(action[0], -policy.gains @ obs.astype(np.float64), rtol=1e-6)
    batch = np.stack([obs, -obs, np.zeros(4, np.float32)])
    actions, _ = cls().predict(batch, episode_start=np.ones(3, bool))
    assert actions.shape == (3, 1) and actions.dtype == np.float32
    np.testing.assert_allclose(actions[:, 0], -(batch.astype(np.float64) @ policy.gains), rtol=1e-6)
    assert actions[2, 0] == 0.0 and not np.signbit(actions[2, 0])


@pytest.mark.parametrize("cls", [LQRPolicy, LQGPolicy, ReportGains])
def test_predict_clips_at_the_current_limit(cls):
    obs = np.array([[0.4, 0, 0, 0], [-0.4, 0, 0, 0], [0.001, 0, 0, 0]])
    actions, _ = cls().predict(obs)
    # A forward lean (phi > 0) calls for a positive current (wheel toward +x).
    np.testing.assert_array_equal(actions[:2, 0], [50.0, -50.0])
    assert 0.0 < actions[2, 0] < 50.0
    unclipped, _ = cls(max_current=None).predict(obs)
    assert unclipped[0, 0] > 50.0 and unclipped[1, 0] < -50.0
    assert cls(max_current=20.0).predict(obs)[0][0, 0] == 20.0


@pytest.mark.parametrize("cls", [LQRPolicy, LQGPolicy, ReportGains])
@pytest.mark.parametrize(
    "bad", [np.zeros(3), np.zeros((2, 5)), np.zeros((2, 2, 4)), np.zeros((0, 4)), [0, 0, np.nan, 0]]
)
def test_predict_rejects_bad_observations(cls, bad):
    with pytest.raises(ValueError, match="observation"):
        cls().predict(bad)


@pytest.mark.parametrize("cls", [LQRPolicy, LQGPolicy, ReportGains])
@pytest.mark.parametrize("bad", ["abc", ["0", "0", "0", "0"], np.zeros(4, complex), np.ma.masked_array(np.zeros(4))])
def test_predict_rejects_observations_that_are_no_real_numbers(cls, bad):
    with pytest.raises(TypeError, match="observation"):
        cls().predict(bad)


def test_lqg_rejects_an_episode_start_of_the_wrong_length():
    policy = LQGPolicy()
    policy.predict(np.zeros((3, 4)))
    with pytest.raises(ValueError, match="episode_start"):
        policy.predict(np.zeros((3, 4)), episode_start=[True, False])


# -- the Kalman filter inside LQG -------------------------------------------------------------


def _feed(policy, measurements, first_start=True):
    estimates = []
    for k, z in enumerate(measurements):
        policy.predict(np.array([z[0], z[1], 0.0, 0.0]), episode_start=first_start and k == 0)
        estimates.append(policy.estimates[0].copy())
    return np.array(estimates)


def test_lqg_starts_from_the_first_measurement_and_tracks_exact_ones():
    t = np.arange(200) * 0.002
    truth = np.stack([0.05 * np.sin(3 * t), 0.15 * np.cos(3 * t)], axis=1)
    est = _feed(LQGPolicy(measurement_noise=np.eye(2) * 1e-12), truth)
    np.testing.assert_array_equal(est[0], truth[0])
    np.testing.assert_allclose(est, truth, atol=1e-8)


def test_lqg_with_huge_measurement_noise_runs_open_loop():
    rng = np.random.default_rng(0)
    z0 = np.array([0.02, 0.5])
    measurements = [z0] + [rng.normal(0.0, 1.0, 2) for _ in range(99)]
    est = _feed(LQGPolicy(measurement_noise=np.eye(2) * 1e12), measurements)
    k = np.arange(100)
    open_loop = np.stack([z0[0] + z0[1] * 0.002 * k, np.full(100, z0[1])], axis=1)
    np.testing.assert_allclose(est, open_loop, atol=1e-6)


def test_lqg_default_filter_smooths_noise():
    rng = np.random.default_rng(1)
    noisy = np.stack([rng.normal(0, math.radians(5), 2000), np.zeros(2000)], axis=1)
    est = _feed(LQGPolicy(), noisy)
    assert np.std(est[500:, 0]) < 0.2 * np.std(noisy[500:, 0])


def test_lqg_keeps_its_bank_across_calls_and_restarts_where_told():
    policy = LQGPolicy()
    first = np.array([[0.1, 0.0, 0, 0], [0.2, 0.0, 0, 0]])
    policy.predict(first)  # first call: every filter starts from its measurement
    np.testing.assert_array_equal(policy.estimates, first[:, :2])
    second = np.array([[0.3, 0.0, 0, 0], [0.4, 0.0, 0, 0]])
    policy.predict(second, episode_start=[False, True])
    assert abs(policy.estimates[0, 0] - 0.3) > 1e-3  # filtered, not reset
    np.testing.assert_array_equal(policy.estimates[1], [0.4, 0.0])
    policy.predict(np.array([[0.3, 0.0, 0, 0], [0.6, 0.0, 0, 0]]))  # None later: no restart
    assert 0.4 < policy.estimates[1, 0] < 0.6
    three = np.full((3, 4), 0.05)
    policy.predict(three, episode_start=[False, False, False])  # new size: a fresh bank
    np.testing.assert_array_equal(policy.estimates, three[:, :2])
    policy.reset()
    assert policy.estimates is None
    policy.predict(three[0])
    np.testing.assert_array_equal(policy.estimates, three[:1, :2])


# -- closed loop ------------------------------------------------------------------------------


def _run_episode(env_id, policy, seed, lqg=False):
    env = gym.make(env_id)
    obs, _ = env.reset(seed=seed)
    steps, start = 0, True
    while True:
        action, _ = policy.predict(obs, episode_start=start)
        start = False
        obs, _, terminated, truncated, _ = env.step(action)
        steps += 1
        if terminated or truncated:
            env.close()
            return steps, terminated


@pytest.mark.parametrize("cls", [LQRPolicy, LQGPolicy])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_policies_balance_the_registered_task_for_the_full_episode(cls, seed):
    steps, terminated = _run_episode("KrangBalance-v0", cls(), seed)
    assert steps == 5000 and not terminated


@pytest.mark.parametrize("seed", [0, 1])
def test_lqg_balances_the_noisy_task(seed):
    steps, terminated = _run_episode("KrangBalanceNoisy-v0", LQGPolicy(), seed)
    assert steps == 5000 and not terminated


def test_policies_drive_the_native_vector_env_with_episode_start_masks():
    n = 4
    envs = gym.make_vec("KrangBalance-v0", num_envs=n)
    lqr_policy, lqg_policy = LQRPolicy(), LQGPolicy()
    obs, _ = envs.reset(seed=10)
    episode_start = np.ones(n, dtype=bool)
    previous_done = np.zeros(n, dtype=bool)
    restarts = 0
    for _ in range(5100):
        actions, _ = lqg_policy.predict(obs, episode_start=episode_start)
        assert actions.shape == (n, 1) and actions.dtype == np.float32
        if episode_start.any():
            # A restarted filter returns its measurement unchanged.
            np.testing.assert_array_equal(lqg_policy.estimates[episode_start], obs[episode_start, :2])
            restarts += int(episode_start.sum())
        assert lqr_policy.predict(obs)[0].shape == (n, 1)
        obs, _, terminated, truncated, _ = envs.step(actions)
        assert not terminated.any()
        # Next-step autoreset: the step after an ending one returns the new episode's first
        # observation.
        episode_start, previous_done = previous_done, terminated | truncated
    envs.close()
    assert restarts == 2 * n  # the first episodes and the ones after truncation at 5000
