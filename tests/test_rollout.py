"""The batch rollout engine: one physics with the envs, determinism, falls, Kalman, errors."""

import math

import gymnasium as gym
import numpy as np
import pytest
from rollout_agreement import feedback

import krang_env
from krang_env._core import episode_cost, rollout
from krang_env.envs.task import make_task_config

#: The report's gains (section 4.2), x gain zeroed.
K = np.array([-225.8715, -70.5301, 0.0, -7.8310])


def test_rollout_matches_the_single_env_bit_for_bit():
    """rollout and KrangBalanceEnv step the same Rust code: identical states and currents."""
    s0 = np.array([0.05, 0.0, 0.0, 0.0])
    impulse = (1500.0, 0.3, 0.1)
    config = make_task_config(kick_probability=0.0)
    result = rollout(K, s0, 600, config, impulse=impulse)
    env = gym.make("KrangBalance-v0", kick_probability=0.0).unwrapped
    obs, info = env.reset(seed=0, options={"initial_state": s0, "impulse": impulse})
    state = info["state"]
    for k in range(600):
        assert np.array_equal(result.states[0, k], state)
        obs, _, terminated, _, info = env.step(np.array([feedback(K, state)]))
        assert info["current"] == result.currents[0, k]
        state = info["state"]
        assert not terminated
    assert np.array_equal(result.states[0, 600], state)


def test_a_rollout_of_many_envs_matches_the_vector_env_env_by_env():
    """The rollout keeps a chunk's states in the lane kernel between steps; the vector env
    gathers and scatters them every step. With kicks in some envs (each at its own time), plants
    of their own in some, measurement noise, a COM bias and envs that fall, every env's
    states, float32 observations, currents and falls agree exactly."""
    n, steps = 21, 400
    rng = np.random.default_rng(3)
    s0 = np.zeros((n, 4))
    s0[:, 0] = rng.uniform(-0.1, 0.1, n)
    s0[::5, 0] = 0.45  # past what the gain recovers within phi_limit: these fall
    kicks = [None if i % 3 else (800.0 + 100.0 * i, 0.05 + 0.01 * i, 0.1) for i in range(n)]
    params = [
        krang_env.KrangParams(body_mass=krang_env.KrangParams().body_mass * (0.8 + 0.02 * i))
        if i % 4 == 1
        else krang_env.KrangParams()
        for i in range(n)
    ]
    task = dict(kick_probability=0.0, noise_std=(0.002, 0.01, 0.0, 0.0), phi_bias=0.01, phi_limit=0.5)
    result = rollout(K, s0, steps, make_task_config(**task), impulse=kicks, params=params, seed=11)
    assert result.fell.any() and not result.fell.all()
    # The vector env, each env seeded as a rollout seeds it (seed + i) and fed the rollout's
    # commands: the same physics gives the same states, and its float32 observations are the
    # rollout's measurements.
    env = krang_env.envs.KrangBalanceVectorEnv(n, autoreset_mode="Disabled", **task)
    env.reset(seed=0)
    batch = env.batch
    batch.seed([(i, 11 + i) for i in range(n)])
    for i in range(n):  # one kick and plant per env: one masked reset each
        mask = [j == i for j in range(n)]
        obs, info = batch.reset(mask=mask, initial_state=s0[i], impulse=kicks[i], fix_impulse=True, params=params[i])
    fell = np.zeros(n, dtype=bool)
    for k in range(steps):
        up = ~fell
        assert np.array_equal(result.states[up, k], info[0][up]), k
        assert np.array_equal(result.measured[up, k].astype(np.float32), obs[up]), k
        commands = np.array([0.0 if fell[i] else feedback(K, result.measured[i, k]) for i in range(n)])
        obs, _, terminated, _, info, _ = batch.step(commands)
        assert np.array_equal(result.currents[up, k], info[1][up]), k
        assert np.array_equal(np.flatnonzero(terminated & up), np.flatnonzero(result.fall_step == k + 1)), k
        fell |= terminated
    assert np.array_equal(result.fell, fell)
    assert np.array_equal(result.states[~fell, steps], info[0][~fell])


def test_rollout_matches_simulate():
    """Without noise, a rollout is the report's one-shot simulation."""
    s0 = [0.0, 0.0, 0.0, 0.0]
    impulse = (9000.0, 0.0, 0.1)
    sim = krang_env.simulate(s0, 4.0, gains=K, impulse=impulse)
    result = rollout(K, s0, 2000, make_task_config(kick_probability=0.0, phi_limit=math.pi), impulse=impulse)
    assert np.array_equal(sim.states, result.states[0])
    assert np.array_equal(sim.currents, result.currents[0])


def test_threads_do_not_change_results_and_envs_are_independent():
    rng = np.random.default_rng(0)
    n = 64
    s0 = np.zeros((n, 4))
    s0[:, 0] = rng.uniform(-0.3, 0.3, n)
    config = make_task_config(kick_probability=0.0, noise_std=(0.01, 0.0, 0.0, 0.0))
    one = rollout(K, s0, 300, config, seed=7, num_threads=1)
    two = rollout(K, s0, 300, config, seed=7, num_threads=2)
    for name in ("states", "measured", "currents", "fell", "fall_step", "cost"):
        assert np.array_equal(getattr(one, name), getattr(two, name)), name
    alone = rollout(K, s0[5], 300, config, seed=7 + 5)
    assert np.array_equal(alone.states[0], one.states[5]), "env i is seeded with seed + i"


def test_falls_are_detected_and_held():
    s0 = np.array([[0.02, 0, 0, 0], [0.02, 0, 0, 0]])
    gains = np.stack([K, np.zeros(4)])
    result = rollout(gains, s0, 2000, make_task_config(kick_probability=0.0, phi_limit=0.5))
    assert result.fell.tolist() == [False, True]
    step = result.fall_step[1]
    assert 0 < step < 2000
    assert abs(result.states[1, step, 0]) > 0.5
    assert np.array_equal(result.states[1, step], result.states[1, -1]), "a fallen env is held"
    assert result.fall_step[0] == -1
    assert np.all(np.isfinite(result.states))


def test_record_every_subsamples_and_per_env_arguments():
    params = [krang_env.KrangParams(), krang_env.KrangParams(body_mass=100.0)]
    gains = np.stack([K, 0.9 * K])
    full = rollout(
        gains,
        np.zeros((2, 4)),
        100,
        make_task_config(kick_probability=0.0),
        impulse=[(500.0, 0, 0.1), None],
        params=params,
    )
    sub = rollout(
        gains,
        np.zeros((2, 4)),
        100,
        make_task_config(kick_probability=0.0),
        impulse=[(500.0, 0, 0.1), None],
        params=params,
        record_every=10,
    )
    assert sub.states.shape == (2, 11, 4) and sub.currents.shape == (2, 10)
    assert np.array_equal(sub.states, full.states[:, ::10])
    assert np.array_equal(sub.currents, full.currents[:, ::10])
    assert np.all(full.states[1] == 0.0), "no kick and rest: env 1 never moves"
    assert np.isclose(sub.t[-1], 0.2)


def test_kalman_filter_reduces_the_cost_of_noise():
    """Section 4.9.1: filtering a 20° noise on phi keeps the robot calmer."""
    config = make_task_config(kick_probability=0.0, noise_std=(math.radians(20.0), 0, 0, 0), phi_limit=math.pi)
    s0 = np.zeros((8, 4))
    raw = rollout(K, s0, 2500, config, seed=1)
    filtered = rollout(K, s0, 2500, config, seed=1, kalman=True)

    def noise(r):
        return r.measured - r.states[:, :-1]

    assert np.allclose(noise(raw), noise(filtered), rtol=0, atol=1e-12), "the same noise stream"
    assert not np.array_equal(filtered.estimated, filtered.measured)
    assert np.median(filtered.cost) < 0.5 * np.median(raw.cost)


def _period_major(result):
    """A rollout's periods as ``episode_cost`` takes them: the states at their ends (T, N, 4),
    the currents (T, N) and which periods cost (up to and including the fall)."""
    states = np.transpose(result.states[:, 1:], (1, 0, 2))
    currents = result.currents.T
    steps = np.arange(currents.shape[0])[:, None]
    counted = (result.fall_step[None, :] < 0) | (steps < result.fall_step[None, :])
    return states, currents, counted


def test_episode_cost_chunk_by_chunk_is_the_rollouts_cost_bit_for_bit():
    config = make_task_config(
        kick_probability=0.0, reward_state_weights=(2.0, 0.5, 3.0, 1.5), reward_current_weight=0.25
    )
    s0 = np.column_stack([np.linspace(-0.45, 0.45, 7), np.full(7, 0.8), np.zeros((7, 2))])
    result = rollout(K, s0, 1500, config)
    assert 0 < result.fell.sum() < 7
    states, currents, counted = _period_major(result)
    cost = None
    for start in range(0, 1500, 512):  # the evaluation harness's chunks
        cost = episode_cost(
            config, states[start : start + 512], currents[start : start + 512], counted[start : start + 512], cost
        )
    assert np.array_equal(cost, result.cost)
    # Another task's weights give another cost: the weights are the config's.
    assert not np.allclose(episode_cost(make_task_config(), states, currents, counted), result.cost)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"states": np.zeros((3, 2, 5))}, "states"),
        ({"currents": np.zeros((3, 3))}, "currents"),
        ({"counted": np.ones((2, 2), bool)}, "counted"),
        ({"cost": np.zeros(3)}, "cost"),
        ({"states": np.full((3, 2, 4), np.nan)}, "states"),
        ({"cost": np.array([0.0, np.inf])}, "cost"),
        ({"currents": "7"}, "currents"),
    ],
)
def test_episode_cost_refuses_arrays_that_do_not_fit(kwargs, name):
    args = {
        "config": make_task_config(),
        "states": np.zeros((3, 2, 4)),
        "currents": np.zeros((3, 2)),
        "counted": np.ones((3, 2), bool),
    }
    args.update(kwargs)
    with pytest.raises((ValueError, TypeError), match=name):
        episode_cost(**args)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"gains": np.ones(3)}, "gains"),
        ({"gains": np.full(4, np.nan)}, "gains"),
        ({"initial_states": np.zeros((2, 5))}, "initial_states"),
        ({"steps": 0}, "steps"),
        ({"record_every": 7}, "record_every"),
        ({"impulse": (1.0, 0.0, -1.0)}, "impulse"),
        ({"impulse": [(1.0, 0.0, 0.1)] * 3}, "impulse"),
        ({"num_threads": 0}, "num_threads"),
    ],
)
def test_invalid_arguments_name_themselves(kwargs, name):
    args = {"gains": K, "initial_states": np.zeros((2, 4)), "steps": 10, "config": make_task_config()}
    args.update(kwargs)
    with pytest.raises(ValueError, match=name):
        rollout(**args)


def test_public_rollout_takes_scenario_keywords():
    """krang_env.rollout builds the task from the env's keywords; kicks are off by default."""
    s0 = np.zeros((3, 4))
    quiet = krang_env.rollout(K, s0, 200)
    assert np.all(quiet.states == 0.0), "no kick by default: rest stays rest"
    biased = krang_env.rollout(K, s0, 200, phi_bias=math.radians(1.0), control_period=0.01)
    assert np.isclose(biased.t[-1], 2.0)
    assert np.all(biased.states[:, -1, 0] < 0), "the bias pushes phi to minus the error (4.8.4)"
    with pytest.raises(ValueError, match="control_period"):
        krang_env.rollout(K, s0, 10, control_period=-1.0)
