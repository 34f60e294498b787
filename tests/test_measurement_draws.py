"""Per-episode measurement errors: ``noise_std_range`` and ``phi_bias_range`` draw each
episode's noise std and bias on phi at reset, under its seed, the same in every front end."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from rollout_agreement import assert_batch_follows_rollout, assert_vector_env_follows_single_envs

import krang_env  # noqa: F401  (registers the ids)
from krang_env import TaskConfig
from krang_env._core import rollout
from krang_env.envs import KrangBalanceEnv, KrangBalanceVectorEnv
from krang_env.envs.task import make_task_config

#: Ranges on three components (x left exact) and a bias range around 0.
NOISE_RANGES = [[0.01, 0.05], [0.1, 0.2], [0.0, 0.0], [0.001, 0.002]]
BIAS_RANGE = (-0.05, 0.05)
DRAWN = {"noise_std_range": NOISE_RANGES, "phi_bias_range": BIAS_RANGE}

#: The report's gains (section 4.2), x gain zeroed.
K = np.array([-225.8715, -70.5301, 0.0, -7.8310])


def test_defaults_are_none_and_the_config_reads_them_back():
    defaults = TaskConfig.defaults()
    assert defaults["noise_std_range"] is None and defaults["phi_bias_range"] is None
    config = TaskConfig(**DRAWN)
    assert config.noise_std_range == [tuple(r) for r in NOISE_RANGES]
    assert config.phi_bias_range == BIAS_RANGE
    assert TaskConfig(**config.to_dict()) == config
    assert config != TaskConfig()


def test_drawn_values_lie_in_their_ranges_and_differ_across_episodes():
    env = KrangBalanceEnv(**DRAWN)
    stds, biases = [], []
    for seed in range(200):
        env.reset(seed=seed)
        stds.append(env.noise_std)
        biases.append(env.phi_bias)
    stds, biases = np.array(stds), np.array(biases)
    low, high = np.array(NOISE_RANGES).T
    assert np.all((low <= stds) & (stds <= high))
    assert np.all((BIAS_RANGE[0] <= biases) & (biases <= BIAS_RANGE[1]))
    assert len(set(biases)) == 200 and len(set(stds[:, 0])) == 200
    assert np.all(stds[:, 2] == 0.0)
    # Uniform draws: 200 of them come within 5 % of the range's width of either end.
    for values, (lo, hi) in [(stds[:, 0], NOISE_RANGES[0]), (biases, BIAS_RANGE)]:
        assert values.min() < lo + 0.05 * (hi - lo) and values.max() > hi - 0.05 * (hi - lo)
    # The same seed draws the same values; an unseeded reset continues the stream.
    env.reset(seed=7)
    again = (env.noise_std.copy(), env.phi_bias)
    env.reset()
    assert env.phi_bias != again[1]
    env.reset(seed=7)
    assert np.array_equal(env.noise_std, again[0]) and env.phi_bias == again[1]


def test_without_ranges_the_episode_values_are_the_fixed_ones():
    env = KrangBalanceEnv(noise_std=(0.01, 0.0, 0.0, 0.0), phi_bias=0.02)
    env.reset(seed=0)
    assert np.array_equal(env.noise_std, [0.01, 0.0, 0.0, 0.0]) and env.phi_bias == 0.02


def test_measured_minus_true_matches_the_drawn_std_and_bias():
    """From rest with no current and no kick the plant stays exactly at rest, so each
    observation is the episode's noise plus its bias. Over 20,000 steps the sample std of each
    component is within 3 % of the drawn std (6 standard errors: 1 / sqrt(2n) = 0.5 %) and the
    sample mean within 5 standard errors (std / sqrt(n)) of the drawn bias (0 off phi)."""
    n = 20_000
    env = KrangBalanceEnv(**DRAWN)
    for seed in (1, 2, 3):
        obs, _ = env.reset(seed=seed, options={"initial_state": [0.0] * 4, "impulse": None})
        std, bias = env.noise_std, env.phi_bias
        errors = np.empty((n, 4))
        for k in range(n):
            obs, _, terminated, truncated, info = env.step(np.zeros(1, np.float32))
            assert not (terminated or truncated)
            errors[k] = obs.astype(np.float64) - info["state"]
        assert np.array_equal(info["state"], np.zeros(4)), "the plant stayed at rest"
        mean = np.array([bias, 0.0, 0.0, 0.0])
        for j in range(4):
            if std[j] == 0.0:
                assert np.all(errors[:, j] == mean[j]), j
                continue
            assert abs(errors[:, j].std() / std[j] - 1.0) < 0.03, (seed, j, errors[:, j].std(), std[j])
            assert abs(errors[:, j].mean() - mean[j]) < 5.0 * std[j] / math.sqrt(n), (seed, j)


def test_single_env_and_vector_env_agree_bit_for_bit_with_falls_and_resets():
    task = {**DRAWN, "initial_state_range": (0.3, 0.5, 0.0, 0.0), "kick_start": (0.0, 0.2)}

    def same_draws(i, venv, env):
        assert venv.batch.phi_bias(i) == env.unwrapped.phi_bias
        assert np.array_equal(venv.batch.noise_std(i), env.unwrapped.noise_std)

    assert_vector_env_follows_single_envs(task, seed=40, per_env=same_draws)


def test_sb3_vec_env_agrees_with_single_envs_on_the_robust_id():
    pytest.importorskip("stable_baselines3")
    from krang_env.integrations.sb3 import KrangVecEnv

    n, seed, steps = 3, 9, 120
    vec = KrangVecEnv(n, "KrangBalanceRobust-v0", max_episode_steps=40)
    vec.seed(seed)
    vec_obs = [vec.reset()]
    actions = np.random.default_rng(1).uniform(-50.0, 50.0, (steps, n, 1)).astype(np.float32)
    vec_biases = [vec.get_attr("phi_bias")]
    for a in actions:
        vec_obs.append(vec.step(a)[0])
        vec_biases.append(vec.get_attr("phi_bias"))
    for i in range(n):
        env = gym.make("KrangBalanceRobust-v0", max_episode_steps=40)
        obs, _ = env.reset(seed=seed + i)
        assert np.array_equal(obs, vec_obs[0][i])
        assert env.unwrapped.phi_bias == vec_biases[0][i]
        for k, a in enumerate(actions):
            obs, _, terminated, truncated, _ = env.step(a[i])
            if terminated or truncated:
                obs, _ = env.reset()
            assert np.array_equal(obs, vec_obs[k + 1][i]), (i, k)
            assert env.unwrapped.phi_bias == vec_biases[k + 1][i], (i, k)


def test_rollout_agrees_with_the_vector_env_bit_for_bit():
    """A rollout env is reset as a batch env is, so it draws the same std and bias from the
    same seed and measures the same noise."""
    n, steps = 13, 300
    s0 = np.zeros((n, 4))
    s0[:, 0] = np.linspace(-0.1, 0.1, n)
    s0[::4, :2] = (0.45, 2.0)  # these fall
    task = {**DRAWN, "kick_probability": 0.0}
    result = rollout(K, s0, steps, make_task_config(**task), seed=21)
    assert result.fell.any() and not result.fell.all()
    venv = KrangBalanceVectorEnv(n, autoreset_mode="Disabled", **task)
    venv.reset(seed=0)
    batch = venv.batch
    assert_batch_follows_rollout(batch, result, K, s0, steps, seed=21)


def test_bias_range_alone_agrees_between_rollout_and_env():
    """Without noise the measurement is the state plus each env's own drawn bias."""
    task = {"phi_bias_range": BIAS_RANGE, "kick_probability": 0.0}
    s0 = np.zeros((6, 4))
    result = rollout(K, s0, 50, make_task_config(**task), seed=3)
    batch = KrangBalanceVectorEnv(6, autoreset_mode="Disabled", **task).batch
    batch.seed([(i, 3 + i) for i in range(6)])
    obs, _ = batch.reset(initial_state=s0)
    biases = np.array([batch.phi_bias(i) for i in range(6)])
    assert len(set(biases)) == 6
    assert np.array_equal(result.measured[:, 0, 0], biases)
    assert np.array_equal(obs[:, 0], biases.astype(np.float32))
    assert not result.fell.any()
    for k in range(1, 50):
        assert np.array_equal(result.measured[:, k, 0], result.states[:, k, 0] + biases), k
    assert np.array_equal(result.measured[:, 1:, 1:], result.states[:, 1:-1, 1:])


def test_a_snapshot_keeps_the_episodes_draws():
    env = KrangBalanceEnv(**DRAWN)
    env.reset(seed=5)
    for _ in range(20):
        env.step(np.zeros(1, np.float32))
    state = env.get_state()
    other = KrangBalanceEnv(**DRAWN)
    other.reset(seed=6)
    other.set_state(state)
    assert np.array_equal(other.noise_std, env.noise_std) and other.phi_bias == env.phi_bias
    for _ in range(50):
        a, *_ = env.step(np.full(1, 3.0, np.float32))
        b, *_ = other.step(np.full(1, 3.0, np.float32))
        assert np.array_equal(a, b)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"noise_std_range": [[0.2, 0.1], [0, 0], [0, 0], [0, 0]]}, "noise_std_range.*low <= high"),
        ({"noise_std_range": [[-0.1, 0.1], [0, 0], [0, 0], [0, 0]]}, "noise_std_range.*0 <= low"),
        ({"noise_std_range": [[0.0, math.nan], [0, 0], [0, 0], [0, 0]]}, "noise_std_range"),
        ({"noise_std_range": [[0.0, math.inf], [0, 0], [0, 0], [0, 0]]}, "noise_std_range"),
        ({"noise_std_range": [[0.0, 0.1], [0.0, 1e3], [0, 0], [0, 0]]}, "noise_std_range.*100"),
        ({"noise_std_range": [0.0, 0.1]}, r"noise_std_range must have shape \(4, 2\)"),
        ({"noise_std_range": [[0.0, 0.1]] * 4, "noise_std": (0.01, 0, 0, 0)}, "noise_std_range.*noise_std is set"),
        ({"phi_bias_range": (0.1, -0.1)}, "phi_bias_range.*low <= high"),
        ({"phi_bias_range": (0.0, 4.0)}, "phi_bias_range.*3.14"),
        ({"phi_bias_range": (-math.inf, 0.0)}, "phi_bias_range"),
        ({"phi_bias_range": (math.nan, 0.0)}, "phi_bias_range"),
        ({"phi_bias_range": (-0.1, 0.1), "phi_bias": 0.01}, "phi_bias_range.*phi_bias is set"),
    ],
)
def test_bad_ranges_are_refused_by_name(kwargs, match):
    with pytest.raises(ValueError, match=match):
        TaskConfig(**kwargs)
    with pytest.raises(ValueError, match=match):
        KrangBalanceEnv(**kwargs)


@pytest.mark.parametrize(
    "kwargs",
    [{"noise_std_range": "wide"}, {"phi_bias_range": 0.1}, {"phi_bias_range": "a"}],
)
def test_ranges_of_the_wrong_type_are_type_errors(kwargs):
    name = next(iter(kwargs))
    with pytest.raises(TypeError, match=name):
        TaskConfig(**kwargs)


def test_the_robust_id_draws_every_disturbance_per_episode():
    env = gym.make("KrangBalanceRobust-v0").unwrapped
    seen = {"tilt": [], "kick": [], "mass": [], "std": [], "bias": []}
    nominal = krang_env.KrangParams().body_mass
    for seed in range(300):
        env.reset(seed=seed)
        seen["tilt"].append(env.state[0])
        force, start, _ = env.impulse
        assert 1.0 <= start <= 8.0
        seen["kick"].append(force)
        seen["mass"].append(env.params.body_mass / nominal)
        seen["std"].append(env.noise_std[0])
        seen["bias"].append(env.phi_bias)
    tilt, kick, mass, std, bias = (np.array(seen[k]) for k in ("tilt", "kick", "mass", "std", "bias"))
    assert np.abs(tilt).max() <= 0.4 and np.abs(tilt).max() > 0.38
    assert np.abs(kick).max() <= 20_000.0 and np.abs(kick).max() > 19_000.0 and (kick < 0).any() and (kick > 0).any()
    assert 0.5 <= mass.min() < 0.55 and 1.95 < mass.max() <= 2.0
    assert 0.0 <= std.min() and std.max() <= math.radians(5.0) and std.max() > math.radians(4.8)
    three, nearly = math.radians(3.0), math.radians(2.8)
    assert np.abs(bias).max() <= three and bias.min() < -nearly and bias.max() > nearly
