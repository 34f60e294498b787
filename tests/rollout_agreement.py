"""What the tests of every task option share: linear feedback summed as the core sums it, and
the checks that every front end (single env, vector env, SB3 VecEnv, native ``rollout``) gives
the same numbers for a task."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from krang_env._core import rollout
from krang_env.envs import KrangBalanceEnv, KrangBalanceVectorEnv
from krang_env.envs.task import make_task_config

#: The report's Q = I gain at 2 ms (A/rad, A s/rad, A/m, A s/m), x gain zeroed.
K = np.array([-225.8715, -70.5301, 0.0, -7.8310])


def feedback(gains, state):
    """-K·s summed left to right, as the Rust core sums it, so commands agree to the bit."""
    return -(((gains[0] * state[0] + gains[1] * state[1]) + gains[2] * state[2]) + gains[3] * state[3])


def assert_batch_follows_rollout(batch, result, gains, s0, steps, seed):
    """The batch, seeded env by env from ``seed`` and reset to ``s0``, stepped ``steps`` periods
    with the feedback on the rollout's measurements (0 once an env fell), passes through the
    rollout's states and measurements bit for bit and falls where it fell."""
    n = len(s0)
    batch.seed([(i, seed + i) for i in range(n)])
    obs, info = batch.reset(initial_state=s0)
    fell = np.zeros(n, dtype=bool)
    for k in range(steps):
        up = ~fell
        assert np.array_equal(result.states[up, k], info[0][up]), k
        assert np.array_equal(result.measured[up, k].astype(np.float32), obs[up]), k
        commands = np.array([0.0 if fell[i] else feedback(gains, result.measured[i, k]) for i in range(n)])
        obs, _, terminated, _, info, _ = batch.step(commands)
        fell |= terminated
    assert np.array_equal(result.fell, fell)


def assert_vector_env_follows_single_envs(task, *, seed, per_env=None, n=5, steps=300, limit=60):
    """``n`` single envs under ``TimeLimit(limit)``, reset with ``seed + i``, step with the
    vector env of ``task`` bit for bit through falls and resets (rewards, ends, observations,
    true states, applied currents), under uniform ±50 A actions; returns how many episodes
    ended. ``per_env(i, vector_env, single_env)`` adds the option's own checks after the reset
    and after every step."""
    venv = KrangBalanceVectorEnv(n, max_episode_steps=limit, **task)
    envs = [gym.wrappers.TimeLimit(KrangBalanceEnv(**task), limit) for _ in range(n)]
    obs, _ = venv.reset(seed=seed)
    for i, env in enumerate(envs):
        o, _ = env.reset(seed=seed + i)
        assert np.array_equal(obs[i], o)
        if per_env is not None:
            per_env(i, venv, env)
    rng = np.random.default_rng(0)
    done = np.zeros(n, dtype=bool)
    ends = 0
    for _ in range(steps):
        actions = rng.uniform(-50.0, 50.0, (n, 1)).astype(np.float32)
        obs, rewards, terminated, truncated, infos = venv.step(actions)
        for i, env in enumerate(envs):
            if done[i]:
                o, info = env.reset()
            else:
                o, r, te, tr, info = env.step(actions[i])
                assert rewards[i] == r and terminated[i] == te and truncated[i] == tr
            assert np.array_equal(obs[i], o)
            assert np.array_equal(infos["state"][i], info["state"]) and infos["current"][i] == info["current"]
            if per_env is not None:
                per_env(i, venv, env)
        done = terminated | truncated
        ends += done.sum()
    assert ends > 2 * n, "later episodes, with draws of their own, are compared too"
    return ends


def assert_sb3_vec_env_follows_single_envs(task, *, n=3, seed=9, steps=120, limit=40):
    """The SB3 ``KrangVecEnv`` of ``task`` (same-step autoreset) passes through the observations
    of ``n`` single envs under ``TimeLimit(limit)`` reset with ``seed + i`` and after each end,
    bit for bit."""
    pytest.importorskip("stable_baselines3")
    from krang_env.integrations.sb3 import KrangVecEnv

    vec = KrangVecEnv(n, max_episode_steps=limit, **task)
    vec.seed(seed)
    vec_obs = [vec.reset()]
    actions = np.random.default_rng(1).uniform(-50.0, 50.0, (steps, n, 1)).astype(np.float32)
    for a in actions:
        vec_obs.append(vec.step(a)[0])
    for i in range(n):
        env = gym.wrappers.TimeLimit(KrangBalanceEnv(**task), limit)
        obs, _ = env.reset(seed=seed + i)
        assert np.array_equal(obs, vec_obs[0][i])
        for k, a in enumerate(actions):
            obs, _, terminated, truncated, _ = env.step(a[i])
            if terminated or truncated:
                obs, _ = env.reset()
            assert np.array_equal(obs, vec_obs[k + 1][i]), (i, k)


def assert_rollout_follows_vector_env(task, *, n=13, steps=300, seed=21):
    """The native ``rollout`` of :data:`K` under ``task``, from tilts across ±0.1 rad with
    every fourth env starting to fall, and the vector env's batch stepped with the same
    feedback agree bit for bit (see :func:`assert_batch_follows_rollout`)."""
    s0 = np.zeros((n, 4))
    s0[:, 0] = np.linspace(-0.1, 0.1, n)
    s0[::4, :2] = (0.45, 2.0)  # these fall
    result = rollout(K, s0, steps, make_task_config(**task), seed=seed)
    assert result.fell.any() and not result.fell.all()
    batch = KrangBalanceVectorEnv(n, autoreset_mode="Disabled", **task).batch
    assert_batch_follows_rollout(batch, result, K, s0, steps, seed=seed)
