"""Sensors as a robot has them (the ``sensor_*`` task keywords): wheel encoders with a finite
count per revolution, a gyro with white noise and a random-walk bias fused with an
accelerometer by a complementary filter, and a sensor rate of its own with the last sample
held between samples; off by default, seeded, the same in every front end."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from rollout_agreement import assert_rollout_follows_vector_env, feedback

import krang_env  # noqa: F401  (registers the ids)
from krang_env import TaskConfig
from krang_env.envs import KrangBalanceEnv, KrangBalanceVectorEnv

#: The report's gains (section 4.2), x gain zeroed.
K = np.array([-225.8715, -70.5301, 0.0, -7.8310])

#: Every sensor keyword at the value that turns it off: the defaults, spelt out.
OFF = {
    "sensor_period": 1,
    "sensor_encoder_cpr": None,
    "sensor_tilt_tau": None,
    "sensor_gyro_noise": 0.0,
    "sensor_gyro_bias_walk": 0.0,
    "sensor_gyro_bias_range": None,
    "sensor_accel_noise": 0.0,
}

#: The IMU with every error on.
IMU = {
    "sensor_tilt_tau": 0.3,
    "sensor_gyro_noise": 0.02,
    "sensor_gyro_bias_walk": 0.01,
    "sensor_gyro_bias_range": (-0.01, 0.01),
    "sensor_accel_noise": 0.02,
}

#: Every sensor on, with the task's own noise and bias on top, for the equivalence tests.
ON = {
    "sensor_period": 3,
    "sensor_encoder_cpr": 4096,
    **IMU,
    "noise_std": (0.01, 0.02, 0.0, 0.001),
    "phi_bias": 0.002,
}

#: At rest: no kick, no starting tilt, so that with no current the plant stays exactly at 0.
REST = {"kick_probability": 0.0, "initial_state_range": (0.0, 0.0, 0.0, 0.0)}

ZERO = np.zeros(1, np.float32)


def run(env, steps, seed, rng_seed=0):
    """Observations, rewards and true states of ``steps`` random steps from a reset with
    ``seed``, resetting where an episode ends."""
    rng = np.random.default_rng(rng_seed)
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(rng.uniform(-30, 30, 1).astype(np.float32))
        out.append(np.concatenate([obs, [reward], info["state"]]))
        if terminated or truncated:
            obs, _ = env.reset()
            out.append(obs)
    return out


def test_defaults_are_off_and_read_back():
    defaults = TaskConfig.defaults()
    for name, value in OFF.items():
        assert defaults[name] == value, name
    config = TaskConfig(**ON)
    assert TaskConfig(**config.to_dict()) == config != TaskConfig()


@pytest.mark.parametrize("task", [{}, {"noise_std": (0.01, 0.0, 0.0, 0.0), "phi_bias": 0.01}])
def test_explicitly_off_is_bit_for_bit_the_default(task):
    """The registered task is unchanged: every sensor keyword spelt out at its off value gives
    the same observations, rewards and states as leaving it out, noise stream included."""
    a = run(gym.make("KrangBalance-v0", max_episode_steps=200, **task), 600, seed=3)
    b = run(gym.make("KrangBalance-v0", max_episode_steps=200, **task, **OFF), 600, seed=3)
    assert len(a) == len(b) > 601
    for x, y in zip(a, b):
        assert np.array_equal(x, y)


def test_the_sensor_period_holds_the_last_sample():
    """With ``sensor_period = 3`` the observation changes only on steps that end a multiple of
    3 periods, and there it is the true state of that period (no noise here)."""
    env = KrangBalanceEnv(sensor_period=3, initial_state_range=(0.05, 0.1, 0.0, 0.0))
    obs, _ = env.reset(seed=4)
    assert np.array_equal(obs, env.state.astype(np.float32))
    held = obs
    for k in range(1, 60):
        obs, _, terminated, _, info = env.step(np.full(1, 5.0, np.float32))
        assert not terminated
        if k % 3 == 0:
            assert np.array_equal(obs, info["state"].astype(np.float32)), k
            assert not np.array_equal(obs, held), k
            held = obs
        else:
            assert np.array_equal(obs, held), k


def test_the_hold_counts_periods_not_steps():
    """Under ``action_repeat = 3`` and ``sensor_period = 2`` a step ending at period p sees the
    sample of period 2·floor(p / 2), with the noise drawn once per step as without sensors:
    the same true states as the period-by-period env held at the same current."""
    noise = (0.01, 0.0, 0.0, 0.0)
    repeated = KrangBalanceEnv(action_repeat=3, sensor_period=2, noise_std=noise, kick_probability=0.0)
    periods = KrangBalanceEnv(kick_probability=0.0)
    start = {"initial_state": [0.02, 0.0, 0.0, 0.0]}
    repeated.reset(seed=1, options=start)
    periods.reset(seed=1, options=start)
    states = [periods.state]
    for _ in range(60):
        states.append(periods.step(np.full(1, 2.0, np.float32))[4]["state"])
    for k in range(1, 20):
        obs, *_ = repeated.step(np.full(1, 2.0, np.float32))
        sample = states[2 * (3 * k // 2)]
        # phi carries the noise; the other components are the held sample's.
        assert np.array_equal(obs[1:], sample[1:].astype(np.float32)), k
        assert abs(obs[0] - sample[0]) < 0.06, k


def test_single_vector_and_sb3_envs_agree_bit_for_bit_with_sensors_on():
    n, seed, steps = 4, 11, 250
    task = {**ON, "initial_state_range": (0.3, 0.5, 0.0, 0.0), "kick_start": (0.0, 0.2)}
    venv = KrangBalanceVectorEnv(n, max_episode_steps=70, **task)
    envs = [gym.wrappers.TimeLimit(KrangBalanceEnv(**task), 70) for _ in range(n)]
    obs, _ = venv.reset(seed=seed)
    for i, env in enumerate(envs):
        assert np.array_equal(obs[i], env.reset(seed=seed + i)[0])
    actions = np.random.default_rng(2).uniform(-50.0, 50.0, (steps, n, 1)).astype(np.float32)
    done = np.zeros(n, dtype=bool)
    ends = 0
    vec_obs = [obs]
    for a in actions:
        obs, rewards, terminated, truncated, infos = venv.step(a)
        vec_obs.append(obs)
        for i, env in enumerate(envs):
            o = env.reset()[0] if done[i] else env.step(a[i])[0]
            assert np.array_equal(obs[i], o)
        done = terminated | truncated
        ends += done.sum()
    assert ends > n, "later episodes are compared too"
    sb3 = pytest.importorskip("krang_env.integrations.sb3")
    vec = sb3.KrangVecEnv(n, max_episode_steps=70, **task)
    vec.seed(seed)
    first = vec.reset()
    assert np.array_equal(first, vec_obs[0])
    for k, a in enumerate(actions[:60]):
        assert np.array_equal(vec.step(a)[0], vec_obs[k + 1]), k


def test_rollout_agrees_with_the_batch_bit_for_bit_with_sensors_on():
    assert_rollout_follows_vector_env({**ON, "kick_probability": 0.0}, n=9)


def test_a_snapshot_continues_the_sensors_bit_identically():
    env = KrangBalanceEnv(**ON)
    env.reset(seed=5)
    for _ in range(20):
        env.step(ZERO)
    state = env.get_state()
    other = KrangBalanceEnv(**ON)
    other.reset(seed=6)
    other.set_state(state)
    for _ in range(50):
        a, *_ = env.step(np.full(1, 3.0, np.float32))
        b, *_ = other.step(np.full(1, 3.0, np.float32))
        assert np.array_equal(a, b)


def test_the_encoder_x_is_within_one_count_below_the_true_x():
    """Counts are floored (a counter of passed edges): the measured x is short of the true one
    by 0 to one count's travel ``r * 2 pi / cpr``, over a kicked, swaying episode; the other
    components are exact. Tolerance: float32 rounding of the observation."""
    cpr = 1000
    env = KrangBalanceEnv(sensor_encoder_cpr=cpr, kick_start=(0.05, 0.1), kick_magnitude=(500.0, 500.0))
    travel = env.task_config.params.wheel_radius * 2.0 * np.pi / cpr
    obs, _ = env.reset(seed=2)
    shortfalls = []
    for _ in range(1500):
        state = env.state
        shortfalls.append(state[2] - float(obs[2]))
        assert obs[0] == np.float32(state[0]) and obs[1] == np.float32(state[1])
        obs, _, terminated, _, _ = env.step(np.array([feedback(K, obs)], np.float32))
        assert not terminated
    shortfalls = np.array(shortfalls)
    tolerance = 1e-6  # float32 of |x| < 10 m
    assert shortfalls.min() >= -tolerance and shortfalls.max() < travel + tolerance
    assert shortfalls.max() > 0.9 * travel, "the episode moves through many counts"


def test_the_encoder_speed_is_the_count_difference_over_the_sample_period():
    """xdot = r (dcount 2 pi / cpr / T + phidot), T = sensor_period * control_period: from the
    counts recovered from consecutive observations (x / r - phi is a whole number of counts)
    and the exact phidot. The first observation of an episode has no earlier count."""
    cpr, period = 512, 4
    env = KrangBalanceEnv(sensor_encoder_cpr=cpr, sensor_period=period, kick_start=(0.0, 0.05))
    r, step = env.task_config.params.wheel_radius, 2.0 * np.pi / cpr
    interval = period * env.task_config.control_period
    obs, _ = env.reset(seed=8)
    assert obs[3] == np.float32(r * obs[1])

    def count(o, phi):
        return round((float(o[2]) / r - phi) / step)

    previous, compared = count(obs, env.state[0]), 0
    for k in range(1, 400):
        obs, _, terminated, _, info = env.step(np.array([feedback(K, obs)], np.float32))
        assert not terminated
        if k % period == 0:
            c = count(obs, info["state"][0])
            expected = r * ((c - previous) * step / interval + info["state"][1])
            assert abs(float(obs[3]) - expected) <= 1e-6 * max(1.0, abs(expected)), k
            previous, compared = c, compared + 1
    assert compared == 99


def test_the_gyro_bias_walks_with_variance_growing_as_sigma_squared_t():
    """At rest the gyro reads its bias alone (no white noise here). Over 4000 envs the bias's
    variance at t = 0.25, 0.5 and 1 s is sigma^2 t within 10 % (the sample variance's relative
    standard error is sqrt(2 / n) = 2.2 %: 4.5 of them), the increments over disjoint
    intervals add (the variance of b(1 s) - b(0.5 s) is sigma^2 0.5 s), and the mean is 0
    within 5 standard errors."""
    n, sigma = 4000, 0.05
    task = {**REST, "sensor_tilt_tau": 1.0, "sensor_gyro_bias_walk": sigma}
    venv = KrangBalanceVectorEnv(n, autoreset_mode="Disabled", **task)
    obs, _ = venv.reset(seed=123)
    assert np.all(obs[:, 1] == 0.0), "no bias at reset without a range"
    dt = venv.task_config.control_period
    biases = {}
    for k in range(1, 501):
        obs, *_, info = venv.step(np.zeros((n, 1), np.float32))
        if k in (125, 250, 500):
            assert np.all(info["state"] == 0.0), "the plant stayed at rest"
            biases[k] = obs[:, 1].astype(np.float64)
    for k, b in biases.items():
        expected = sigma**2 * k * dt
        assert abs(b.var() / expected - 1.0) < 0.10, (k, b.var(), expected)
        assert abs(b.mean()) < 5.0 * np.sqrt(expected / n), k
    increment = biases[500] - biases[250]
    assert abs(increment.var() / (sigma**2 * 250 * dt) - 1.0) < 0.10
    assert abs(np.corrcoef(increment, biases[250])[0, 1]) < 5.0 / np.sqrt(n), "independent increments"


@pytest.mark.parametrize("tau", [0.05, 0.2])
def test_a_constant_gyro_bias_leaves_a_steady_tilt_error_of_b_tau(tau):
    """phi_est = a (phi_est + b T) at rest settles at b a T / (1 - a) = b tau, after
    b tau (1 - a^k): checked at k = 10 and once settled (40 tau)."""
    b = 0.02
    env = KrangBalanceEnv(**REST, sensor_tilt_tau=tau, sensor_gyro_bias_range=(b, b))
    obs, _ = env.reset(seed=0)
    dt = env.task_config.control_period
    alpha = tau / (tau + dt)
    steps = int(40 * tau / dt)
    for k in range(1, steps + 1):
        obs, *_ = env.step(ZERO)
        if k == 10:
            assert obs[0] == pytest.approx(b * tau * (1 - alpha**10), rel=1e-6)
    assert np.array_equal(env.state, np.zeros(4))
    assert obs[0] == pytest.approx(b * tau, rel=1e-6) and obs[1] == np.float32(b)


def test_a_noiseless_imu_changes_no_draw_of_the_task():
    """Without sensor noise or bias the IMU at rest reads the true state, so the observations
    are those of the task without it bit for bit: its own draws leave the plant's, the kick's
    and the Gaussian noise's untouched."""
    task = {"noise_std": (0.01, 0.02, 0.0, 0.0), "phi_bias": 0.003, **REST}
    plain = KrangBalanceEnv(**task)
    imu = KrangBalanceEnv(**task, sensor_tilt_tau=0.2)
    for seed in (1, 2):
        a, b = plain.reset(seed=seed)[0], imu.reset(seed=seed)[0]
        assert np.array_equal(a, b)
        for _ in range(200):
            assert np.array_equal(plain.step(ZERO)[0], imu.step(ZERO)[0])


def test_the_sensor_draws_follow_the_seed():
    env = KrangBalanceEnv(**REST, **IMU)
    runs = []
    for seed in (4, 4, 5):
        env.reset(seed=seed)
        runs.append(np.array([env.step(ZERO)[0] for _ in range(50)]))
    assert np.array_equal(runs[0], runs[1]) and not np.array_equal(runs[0], runs[2])
    assert np.std(runs[0][:, 1]) > 0.01, "the gyro is noisy"


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"sensor_tilt_tau": -0.1}, r"sensor_tilt_tau.*\[0, 1e4\] s"),
        ({"sensor_tilt_tau": float("nan")}, r"sensor_tilt_tau"),
        ({"sensor_tilt_tau": 0.1, "sensor_gyro_noise": -1.0}, r"sensor_gyro_noise.*\[0, 100\] rad/s"),
        ({"sensor_tilt_tau": 0.1, "sensor_gyro_bias_walk": float("inf")}, r"sensor_gyro_bias_walk.*\[0, 100\]"),
        ({"sensor_tilt_tau": 0.1, "sensor_gyro_bias_range": (0.1, -0.1)}, r"sensor_gyro_bias_range.*low <= high"),
        ({"sensor_tilt_tau": 0.1, "sensor_accel_noise": 4.0}, r"sensor_accel_noise.*\[0, 3.14"),
        ({"sensor_gyro_noise": 0.1}, r"sensor_gyro_noise.*unless sensor_tilt_tau"),
        ({"sensor_gyro_bias_range": (0.0, 0.1)}, r"sensor_gyro_bias_range.*unless sensor_tilt_tau"),
        ({"sensor_encoder_cpr": 0}, r"sensor_encoder_cpr.*>= 1"),
        ({"sensor_encoder_cpr": 2**30 + 1}, r"sensor_encoder_cpr.*\[1, 1073741824\]"),
        ({"sensor_period": 0}, r"sensor_period.*>= 1"),
        ({"sensor_period": 1001}, r"sensor_period.*\[1, 1000\]"),
    ],
)
def test_bad_values_are_refused_by_name_with_their_range(kwargs, match):
    with pytest.raises(ValueError, match=match):
        TaskConfig(**kwargs)
    with pytest.raises(ValueError, match=match):
        KrangBalanceVectorEnv(2, **kwargs)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"sensor_period": 2.0},
        {"sensor_period": "3"},
        {"sensor_encoder_cpr": 100.5},
        {"sensor_tilt_tau": "slow"},
        {"sensor_gyro_bias_range": 0.1},
    ],
)
def test_values_of_the_wrong_type_are_type_errors(kwargs):
    with pytest.raises(TypeError, match=next(iter(kwargs))):
        TaskConfig(**kwargs)
