"""The task keywords `action_repeat` and `reward_*`: one decision held over several control
periods, and the training reward's weights, in the single env, the vector env and the SB3
VecEnv alike."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.wrappers import TimeLimit

from krang_env.envs import KrangBalanceEnv, KrangBalanceVectorEnv

#: Noise and kicks early enough to land inside the steps below.
TASK = {"noise_std": (0.01, 0.02, 0.0, 0.0), "kick_start": (0.02, 0.1), "kick_magnitude": (100.0, 600.0)}

#: Falls within a few steps of random actions.
FALLING = {"phi_limit": 0.1, "initial_state_range": (0.09, 0.5, 0.0, 0.0)}


def held_actions(steps, seed=0, limit=50.0):
    return np.random.default_rng(seed).uniform(-limit, limit, (steps, 1)).astype(np.float32)


def test_repeated_step_equals_that_many_periods_of_the_held_action():
    k = 5
    repeated = KrangBalanceEnv(action_repeat=k, kick_start=(0.02, 0.1), kick_magnitude=(100.0, 600.0))
    periods = KrangBalanceEnv(kick_start=(0.02, 0.1), kick_magnitude=(100.0, 600.0))
    obs_r, info_r = repeated.reset(seed=3)
    obs_p, info_p = periods.reset(seed=3)
    assert obs_r.tobytes() == obs_p.tobytes() and repeated.impulse == periods.impulse
    kicked = False
    for step, action in enumerate(held_actions(30, seed=1, limit=5.0)):
        obs_r, reward_r, term_r, trunc_r, info_r = repeated.step(action)
        total = 0.0
        for _ in range(k):
            obs_p, reward_p, term_p, trunc_p, info_p = periods.step(action)
            total += reward_p
        assert info_r["state"].tobytes() == info_p["state"].tobytes(), step
        assert obs_r.tobytes() == obs_p.tobytes(), step
        assert reward_r == total, step
        for key in ("current", "force", "time"):
            assert info_r[key] == info_p[key], (step, key)
        assert not (term_r or trunc_r or term_p or trunc_p)
        kicked |= info_r["force"] != 0.0
    assert kicked, "a kick must fall inside the compared steps"
    assert info_r["time"] == pytest.approx(30 * k * 0.002)


def test_observation_noise_is_drawn_once_per_step():
    """The noise of step j is the generator's j-th draw, whatever the repeat."""
    kwargs = {"noise_std": (0.01, 0.02, 0.0, 0.0), "kick_probability": 0.0}
    repeated, single = KrangBalanceEnv(action_repeat=4, **kwargs), KrangBalanceEnv(**kwargs)
    repeated.reset(seed=8)
    single.reset(seed=8)
    for action in held_actions(20, limit=5.0):
        obs_r, _, _, _, info_r = repeated.step(action)
        obs_s, _, _, _, info_s = single.step(action)
        noise_r = obs_r.astype(np.float64) - info_r["state"]
        noise_s = obs_s.astype(np.float64) - info_s["state"]
        np.testing.assert_allclose(noise_r, noise_s, atol=1e-6)
        assert np.all(np.abs(noise_r[:2]) > 0.0)


def test_a_repeated_step_stops_at_the_terminating_period():
    options = {"initial_state": [0.45, 1.0, 0.0, 0.0], "impulse": None}
    repeated, periods = KrangBalanceEnv(action_repeat=50), KrangBalanceEnv()
    repeated.reset(seed=0, options=options)
    periods.reset(seed=0, options=options)
    obs, reward, terminated, truncated, info = repeated.step(np.array([0.0]))
    assert terminated and not truncated
    total, count = 0.0, 0
    while True:
        _, r, term, _, info_p = periods.step(np.array([0.0]))
        total += r
        count += 1
        if term:
            break
    assert 1 < count < 50
    assert reward == total
    assert info["time"] == info_p["time"] == pytest.approx(count * 0.002)
    assert info["state"].tobytes() == info_p["state"].tobytes()


def test_max_episode_steps_counts_decisions():
    venv = KrangBalanceVectorEnv(2, max_episode_steps=5, action_repeat=10, kick_probability=0.0)
    venv.reset(seed=0)
    for step in range(5):
        _, _, terminated, truncated, infos = venv.step(np.zeros((2, 1), np.float32))
        assert not terminated.any()
        assert truncated.all() == (step == 4)
    np.testing.assert_allclose(infos["time"], 5 * 10 * 0.002)


BAD_REPEATS = [
    (0, ValueError),
    (-1, ValueError),
    (1.5, TypeError),
    (True, TypeError),
    ("2", TypeError),
    (None, TypeError),
]


@pytest.mark.parametrize("value, error", BAD_REPEATS)
def test_bad_action_repeat_is_named(value, error):
    for make in (lambda: KrangBalanceEnv(action_repeat=value), lambda: KrangBalanceVectorEnv(2, action_repeat=value)):
        with pytest.raises(error, match="action_repeat") as excinfo:
            make()
        if error is ValueError:
            assert ">= 1" in str(excinfo.value)


def test_numpy_integers_are_accepted():
    assert KrangBalanceEnv(action_repeat=np.int64(3)).task_config.action_repeat == 3


def test_vector_env_agrees_with_single_envs_under_action_repeat():
    n, seed, steps, k = 4, 11, 60, 3
    venv = KrangBalanceVectorEnv(n, max_episode_steps=25, action_repeat=k, **TASK, **FALLING)
    singles = [TimeLimit(KrangBalanceEnv(action_repeat=k, **TASK, **FALLING), 25) for _ in range(n)]
    obs, _ = venv.reset(seed=seed)
    for i, env in enumerate(singles):
        assert env.reset(seed=seed + i)[0].tobytes() == obs[i].tobytes()
    actions = held_actions(steps * n, seed=2).reshape(steps, n, 1)
    ends = 0
    done = np.zeros(n, bool)
    for step in range(steps):
        obs, rewards, terminated, truncated, infos = venv.step(actions[step])
        for i, env in enumerate(singles):
            if done[i]:
                # NEXT_STEP autoreset: this step reset env i.
                o, info = env.reset()
                r, term, trunc = 0.0, False, False
            else:
                o, r, term, trunc, info = env.step(actions[step, i])
            assert o.tobytes() == obs[i].tobytes(), (step, i)
            assert r == rewards[i] and (term, trunc) == (terminated[i], truncated[i]), (step, i)
            assert info["state"].tobytes() == infos["state"][i].tobytes()
            assert info["time"] == infos["time"][i]
        done = terminated | truncated
        ends += int(done.sum())
    assert ends > n, "episodes must end by falls and by truncation"


def test_sb3_vec_env_agrees_with_the_single_env_under_action_repeat():
    pytest.importorskip("stable_baselines3")
    from krang_env.integrations.sb3 import KrangVecEnv

    n, seed, steps, k = 3, 5, 50, 4
    vec = KrangVecEnv(n, max_episode_steps=20, seed=seed, action_repeat=k, **TASK, **FALLING)
    singles = [TimeLimit(KrangBalanceEnv(action_repeat=k, **TASK, **FALLING), 20) for _ in range(n)]
    obs = vec.reset()
    for i, env in enumerate(singles):
        assert env.reset(seed=seed + i)[0].tobytes() == obs[i].tobytes()
    actions = held_actions(steps * n, seed=4).reshape(steps, n, 1)
    dones = 0
    for step in range(steps):
        obs, rewards, done, infos = vec.step(actions[step])
        for i, env in enumerate(singles):
            o, r, term, trunc, info = env.step(actions[step, i])
            assert rewards[i] == np.float32(r) and done[i] == (term or trunc), (step, i)
            assert info["state"].tobytes() == infos[i]["state"].tobytes()
            if term or trunc:
                assert infos[i]["terminal_observation"].tobytes() == o.tobytes()
                o, _ = env.reset()
            assert obs[i].tobytes() == o.tobytes(), (step, i)
        dones += int(done.sum())
    assert dones > n


def test_reward_weights_set_the_training_reward():
    weights, current_weight, scale = (2.0, 0.5, 0.0, 3.0), 0.25, 400.0
    env = KrangBalanceEnv(reward_state_weights=weights, reward_current_weight=current_weight, reward_cost_scale=scale)
    env.reset(seed=0)
    for action in held_actions(40, limit=30.0):
        _, reward, terminated, _, info = env.step(action)
        # The core's order of operations, so that the comparison is exact.
        cost = current_weight * info["current"] * info["current"]
        for w, s in zip(weights, info["state"]):
            cost += w * s * s
        assert reward == 1.0 - min(cost / scale, 1.0)
        if terminated:
            break
    # The defaults: Q = I, R = 1, cost scale R·(50 A)² = 2500.
    default = KrangBalanceEnv()
    default.reset(seed=0)
    _, reward, _, _, info = default.step(np.array([30.0], np.float32))
    cost = 1.0 * 30.0 * 30.0
    for s in info["state"]:
        cost += 1.0 * s * s
    assert reward == 1.0 - min(cost / 2500.0, 1.0)


@pytest.mark.parametrize(
    "kwargs, error",
    [
        ({"reward_state_weights": (1.0, 1.0, 1.0)}, ValueError),
        ({"reward_state_weights": (1.0, -1.0, 1.0, 1.0)}, ValueError),
        ({"reward_current_weight": -0.5}, ValueError),
        ({"reward_current_weight": "1"}, TypeError),
        ({"reward_cost_scale": 0.0}, ValueError),
        ({"reward_cost_scale": float("inf")}, ValueError),
        ({"reward_cost_scale": True}, TypeError),
    ],
)
def test_bad_reward_weights_are_named(kwargs, error):
    (name,) = kwargs
    with pytest.raises(error, match=name):
        KrangBalanceEnv(**kwargs)


def test_rollout_refuses_action_repeat():
    """A rollout's feedback acts every control period: a repeat would silently change it."""
    import krang_env

    with pytest.raises(ValueError, match="action_repeat"):
        krang_env.rollout(np.zeros(4), np.zeros((2, 4)), 10, action_repeat=2)
    assert krang_env.rollout(np.zeros(4), np.zeros((2, 4)), 10, action_repeat=1).states.shape == (2, 11, 4)
