"""Tests of KrangBalanceVectorEnv, the native Gymnasium vector env."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from gymnasium.wrappers import TimeLimit

import krang_env  # noqa: F401  (registers the ids)
from krang_env.envs import KrangBalanceEnv, KrangBalanceVectorEnv
from krang_env.envs.registration import VARIANTS

IDS = list(VARIANTS)
INFO_KEYS = ("state", "current", "force", "time", "diverged")

#: Task arguments that make episodes end by falls as well as by the step limit within a few
#: hundred steps of random actions.
SHORT = {"phi_limit": 0.1, "initial_state_range": (0.09, 0.5, 0.0, 0.0)}
T = 50


def task_kwargs(env_id, **extra):
    return {**VARIANTS[env_id][0], **extra}


def random_actions(rng, num_envs, limit):
    """Uniform actions, with env 1 pushed to +limit and env 2 to -limit so that they fall."""
    bias = np.zeros((num_envs, 1))
    if num_envs > 2:
        bias[1], bias[2] = limit, -limit
    return np.clip(bias + rng.uniform(-limit, limit, (num_envs, 1)), -limit, limit).astype(np.float32)


def single_envs(env_id, n, steps=T, **extra):
    return [TimeLimit(KrangBalanceEnv(**task_kwargs(env_id, **extra)), steps) for _ in range(n)]


# ----------------------------------------------------------------------------------------------
# make_vec
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("env_id", IDS)
def test_make_vec_returns_the_native_vector_env(env_id):
    venv = gym.make_vec(env_id, num_envs=3)
    assert isinstance(venv, KrangBalanceVectorEnv)
    assert venv.num_envs == 3
    assert venv.task_config.max_episode_steps == gym.spec(env_id).max_episode_steps
    single = KrangBalanceEnv(**VARIANTS[env_id][0])
    assert venv.single_observation_space == single.observation_space
    assert venv.single_action_space == single.action_space
    assert venv.observation_space == gym.spaces.Box(-np.inf, np.inf, (3, 4), np.float32)
    limit = single.action_space.high[0]
    assert venv.action_space == gym.spaces.Box(-limit, limit, (3, 1), np.float32)
    assert venv.task_config.max_current == single.task_config.max_current
    assert venv.spec is not None and venv.spec.id == env_id
    obs, infos = venv.reset(seed=0)
    assert obs in venv.observation_space
    obs, *_ = venv.step(venv.action_space.sample())
    assert obs in venv.observation_space
    venv.close()


def test_make_vec_hands_over_a_custom_step_limit():
    venv = gym.make_vec("KrangBalance-v0", num_envs=2, max_episode_steps=7)
    assert venv.task_config.max_episode_steps == 7
    venv.reset(seed=0)
    for step in range(1, 8):
        _, _, terminated, truncated, _ = venv.step(np.zeros((2, 1), np.float32))
        assert not terminated.any()
        assert truncated.all() == (step == 7) and truncated.any() == (step == 7)


def test_vector_lqr_episode_is_truncated_after_5000_steps():
    k = np.array([-225.8715, -70.5301, 0.0, -7.8310])
    venv = gym.make_vec("KrangBalance-v0", num_envs=2)
    obs, _ = venv.reset(seed=0)
    for step in range(1, 5001):
        obs, rewards, terminated, truncated, infos = venv.step((-(obs @ k))[:, None].astype(np.float32))
        assert not terminated.any()
        assert truncated.all() == (step == 5000) and truncated.any() == (step == 5000)
    assert np.all(infos["time"] == 10.0)
    obs, rewards, terminated, truncated, infos = venv.step(np.zeros((2, 1), np.float32))
    assert np.all(infos["time"] == 0.0) and np.all(rewards == 0.0)
    assert not terminated.any() and not truncated.any()


@pytest.mark.parametrize("env_id", ["KrangBalance-v0", "KrangBalanceNoisy-v0"])
def test_make_vec_sync_mode(env_id):
    sync = gym.make_vec(env_id, num_envs=3, vectorization_mode="sync")
    assert isinstance(sync, SyncVectorEnv)
    assert all(isinstance(e.unwrapped, KrangBalanceEnv) for e in sync.envs)
    assert all(e.spec.max_episode_steps == 5000 for e in sync.envs)
    native = gym.make_vec(env_id, num_envs=3)
    assert sync.single_observation_space == native.single_observation_space
    assert sync.single_action_space == native.single_action_space
    a, b = sync.reset(seed=4), native.reset(seed=4)
    assert data_equivalence(a, b, exact=True)
    rng = np.random.default_rng(0)
    for _ in range(30):
        actions = rng.uniform(-50, 50, (3, 1)).astype(np.float32)
        assert data_equivalence(sync.step(actions), native.step(actions), exact=True)
    sync.close()


# ----------------------------------------------------------------------------------------------
# Bit-for-bit equivalence with single envs (like Gymnasium's test_cartpole_vector_equiv)
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("env_id", IDS)
def test_vector_env_equals_single_envs_next_step(env_id):
    n, seed = 4, 123
    venv = gym.make_vec(env_id, num_envs=n, max_episode_steps=T, **SHORT)
    envs = single_envs(env_id, n, **SHORT)
    obs, infos = venv.reset(seed=seed)
    for i, env in enumerate(envs):
        o, info = env.reset(seed=seed + i)
        assert np.array_equal(obs[i], o) and np.array_equal(infos["state"][i], info["state"])
    rng = np.random.default_rng(0)
    limit = venv.single_action_space.high[0]
    done = np.zeros(n, dtype=bool)
    terminations = truncations = 0
    for _ in range(400):
        actions = random_actions(rng, n, limit)
        obs, rewards, terminated, truncated, infos = venv.step(actions)
        for i, env in enumerate(envs):
            if done[i]:
                o, info = env.reset()
                r, te, tr = 0.0, False, False
            else:
                o, r, te, tr, info = env.step(actions[i])
            assert np.array_equal(obs[i], o)
            assert rewards[i] == r
            assert terminated[i] == te and truncated[i] == tr
            for key in INFO_KEYS:
                assert np.array_equal(infos[key][i], info[key])
        done = terminated | truncated
        terminations += terminated.sum()
        truncations += truncated.sum()
    assert terminations > 0 and truncations > 0, "both kinds of episode end must be covered"


@pytest.mark.parametrize("mode", list(AutoresetMode))
@pytest.mark.parametrize(
    "env_id",
    [
        "KrangBalance-v0",
        "KrangBalanceNoisy-v0",
        "KrangBalanceRandomized-v0",
        "KrangBalance20ms-v0",
        "KrangBalanceRobust-v0",
        "KrangBalanceRealistic-v0",
    ],
)
def test_vector_env_equals_sync_vector_env(env_id, mode):
    """Everything, infos, final_obs and final_info included, equals Gymnasium's SyncVectorEnv,
    also after masked resets of envs whose episodes ended at different times (the info rows
    under a False mask hold zeros there, as Gymnasium fills them)."""
    n, seed = 4, 9
    native = KrangBalanceVectorEnv(n, max_episode_steps=T, autoreset_mode=mode, **task_kwargs(env_id, **SHORT))
    sync = SyncVectorEnv(
        [lambda: TimeLimit(KrangBalanceEnv(**task_kwargs(env_id, **SHORT)), T) for _ in range(n)],
        autoreset_mode=mode,
    )
    assert native.metadata["autoreset_mode"] == sync.metadata["autoreset_mode"] == mode
    assert data_equivalence(native.reset(seed=seed), sync.reset(seed=seed), exact=True)
    rng = np.random.default_rng(1)
    ends = 0
    for _ in range(300):
        actions = random_actions(rng, n, 50.0)
        a = native.step(actions)
        b = sync.step(actions)
        assert data_equivalence(a, b, exact=True)
        ended = a[2] | a[3]
        ends += ended.sum()
        if mode == AutoresetMode.DISABLED and ended.any():
            mask = ended.copy()
            reset_a = native.reset(options={"reset_mask": mask})
            reset_b = sync.reset(options={"reset_mask": mask.copy()})
            assert data_equivalence(reset_a, reset_b, exact=True)
    assert ends > 0


def test_thread_count_does_not_change_trajectories():
    n, seed = 1024, 77
    kwargs = {
        "max_episode_steps": 60,
        "noise_std": (0.01, 0.02, 0.0, 0.0),
        "param_ranges": {"body_mass": (0.8, 1.2)},
        **SHORT,
    }
    one = KrangBalanceVectorEnv(n, num_threads=1, **kwargs)
    two = KrangBalanceVectorEnv(n, num_threads=2, **kwargs)
    assert one.num_threads == 1 and two.num_threads == 2
    single = TimeLimit(KrangBalanceEnv(**{k: v for k, v in kwargs.items() if k != "max_episode_steps"}), 60)
    watched = 700  # an env past the first thread's share
    assert data_equivalence(one.reset(seed=seed), two.reset(seed=seed), exact=True)
    o, _ = single.reset(seed=seed + watched)
    rng = np.random.default_rng(2)
    done, ends = False, 0
    for _ in range(200):
        actions = random_actions(rng, n, 50.0)
        a, b = one.step(actions), two.step(actions)
        assert data_equivalence(a, b, exact=True)
        if done:
            o, info = single.reset()
        else:
            o, _, te, tr, info = single.step(actions[watched])
        assert np.array_equal(a[0][watched], o) and np.array_equal(a[4]["state"][watched], info["state"])
        done = bool(a[2][watched] or a[3][watched])
        ends += int(np.sum(a[2] | a[3]))
    assert ends > n, "episodes must end and restart across the batch"


# ----------------------------------------------------------------------------------------------
# Autoreset modes
# ----------------------------------------------------------------------------------------------


def test_same_step_final_obs_and_final_info():
    n, seed = 4, 31
    venv = KrangBalanceVectorEnv(n, max_episode_steps=T, autoreset_mode=AutoresetMode.SAME_STEP, **SHORT)
    envs = single_envs("KrangBalance-v0", n, **SHORT)
    venv.reset(seed=seed)
    for i, env in enumerate(envs):
        env.reset(seed=seed + i)
    rng = np.random.default_rng(3)
    seen_end = False
    for _ in range(300):
        actions = random_actions(rng, n, 50.0)
        obs, rewards, terminated, truncated, infos = venv.step(actions)
        ended = terminated | truncated
        if not ended.any():
            assert "final_obs" not in infos and "final_info" not in infos
        else:
            seen_end = True
            assert infos["final_obs"].dtype == object and infos["final_obs"].shape == (n,)
            assert infos["_final_obs"].dtype == np.bool_ and np.array_equal(infos["_final_obs"], ended)
            assert np.array_equal(infos["_final_info"], ended)
            final_info = infos["final_info"]
            assert set(final_info) == {k for key in INFO_KEYS for k in (key, f"_{key}")}
            for key in INFO_KEYS:
                assert np.array_equal(final_info[f"_{key}"], ended)
        for i, env in enumerate(envs):
            o, r, te, tr, info = env.step(actions[i])
            assert rewards[i] == r and terminated[i] == te and truncated[i] == tr
            if te or tr:
                # The final observation and info are what the single env returned.
                assert np.array_equal(infos["final_obs"][i], o)
                for key in INFO_KEYS:
                    assert np.array_equal(infos["final_info"][key][i], info[key])
                # The returned observation is the new episode's first.
                o, info = env.reset()
                assert info["time"] == 0.0
            elif "final_obs" in infos:
                assert infos["final_obs"][i] is None
            assert np.array_equal(obs[i], o)
            for key in INFO_KEYS:
                assert np.array_equal(infos[key][i], info[key])
    assert seen_end


def test_disabled_reset_mask_resets_only_the_masked_envs():
    n = 4
    venv = KrangBalanceVectorEnv(n, autoreset_mode="Disabled", noise_std=(0.01, 0.0, 0.0, 0.0))
    assert venv.metadata["autoreset_mode"] == AutoresetMode.DISABLED
    venv.reset(seed=10)
    for _ in range(20):
        obs, _, _, _, infos = venv.step(np.full((n, 1), 5.0, np.float32))
    states = [venv.batch.state(i) for i in range(n)]
    params = [venv.batch.params(i) for i in range(n)]
    mask = np.array([True, False, True, False])
    new_obs, new_infos = venv.reset(options={"reset_mask": mask})
    for i in range(n):
        if mask[i]:
            assert new_infos["time"][i] == 0.0
            assert not np.array_equal(new_obs[i], obs[i])
        else:
            assert np.array_equal(new_obs[i], obs[i])
            assert np.array_equal(venv.batch.state(i), states[i])
            assert venv.batch.params(i) == params[i]
            # No info for an env that was not reset: its row holds zeros, as in SyncVectorEnv.
            assert not new_infos["_time"][i] and new_infos["time"][i] == 0.0 and infos["time"][i] > 0.0
    # A seed given with a mask reseeds only the masked envs (env i with seed + i).
    mask = np.array([False, True, False, True])
    kept = [venv.batch.state(i) for i in range(n)]
    obs, infos = venv.reset(seed=500, options={"reset_mask": mask})
    for i in range(n):
        if mask[i]:
            o, info = KrangBalanceEnv(noise_std=(0.01, 0.0, 0.0, 0.0)).reset(seed=500 + i)
            assert np.array_equal(obs[i], o) and np.array_equal(infos["state"][i], info["state"])
        else:
            assert np.array_equal(venv.batch.state(i), kept[i])


def test_disabled_reset_with_seed_and_mask_matches_sync_vector_env():
    n = 3
    native = KrangBalanceVectorEnv(n, autoreset_mode="Disabled")
    sync = SyncVectorEnv([lambda: KrangBalanceEnv() for _ in range(n)], autoreset_mode=AutoresetMode.DISABLED)
    assert np.array_equal(native.reset(seed=1)[0], sync.reset(seed=1)[0])
    actions = np.full((n, 1), -3.0, np.float32)
    for _ in range(5):
        assert data_equivalence(native.step(actions), sync.step(actions), exact=True)
    mask = np.array([True, False, True])
    assert np.array_equal(
        native.reset(seed=[7, 8, 9], options={"reset_mask": mask})[0],
        sync.reset(seed=[7, 8, 9], options={"reset_mask": mask.copy()})[0],
    )
    for _ in range(5):
        assert data_equivalence(native.step(actions), sync.step(actions), exact=True)
    # The env left out of the seeded reset kept its own stream.
    mask = np.array([False, True, False])
    assert np.array_equal(
        native.reset(options={"reset_mask": mask})[0], sync.reset(options={"reset_mask": mask.copy()})[0]
    )
    for _ in range(5):
        assert data_equivalence(native.step(actions), sync.step(actions), exact=True)


@pytest.mark.parametrize("mode", list(AutoresetMode))
def test_metadata_reflects_the_autoreset_mode(mode):
    for venv in (
        KrangBalanceVectorEnv(2, autoreset_mode=mode),
        KrangBalanceVectorEnv(2, autoreset_mode=mode.value),
        gym.make_vec("KrangBalance-v0", num_envs=2, autoreset_mode=mode),
    ):
        assert venv.metadata["autoreset_mode"] == mode
        assert venv.autoreset_mode == mode
    assert KrangBalanceVectorEnv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert KrangBalanceVectorEnv(2).metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP


def test_next_step_autoreset_step_returns_the_reset():
    venv = KrangBalanceVectorEnv(2, max_episode_steps=3)
    venv.reset(seed=0)
    for _ in range(3):
        _, _, _, truncated, _ = venv.step(np.zeros((2, 1), np.float32))
    assert truncated.all()
    obs, rewards, terminated, truncated, infos = venv.step(np.full((2, 1), 50.0, np.float32))
    assert np.all(rewards == 0.0) and not terminated.any() and not truncated.any()
    assert np.all(infos["time"] == 0.0) and np.all(infos["current"] == 0.0)
    assert np.array_equal(obs, infos["state"].astype(np.float32))
    # The command of the autoreset step is ignored: the next step starts from the reset state.
    _, _, _, _, infos = venv.step(np.zeros((2, 1), np.float32))
    assert np.allclose(infos["time"], 0.002) and np.all(infos["current"] == 0.0)


# ----------------------------------------------------------------------------------------------
# Infos, dtypes, seeds
# ----------------------------------------------------------------------------------------------


def check_infos(infos, n):
    assert set(infos) == {k for key in INFO_KEYS for k in (key, f"_{key}")}
    for key in INFO_KEYS:
        mask = infos[f"_{key}"]
        assert mask.dtype == np.bool_ and mask.shape == (n,) and mask.all()
        assert infos[key].dtype == (np.bool_ if key == "diverged" else np.float64)
    assert infos["state"].shape == (n, 4)
    for key in ("current", "force", "time", "diverged"):
        assert infos[key].shape == (n,)


def test_infos_and_dtypes():
    n = 5
    venv = KrangBalanceVectorEnv(n)
    obs, infos = venv.reset(seed=0)
    assert obs.dtype == np.float32 and obs.shape == (n, 4)
    check_infos(infos, n)
    assert np.all(infos["time"] == 0.0) and np.all(infos["current"] == 0.0)
    obs, rewards, terminated, truncated, infos = venv.step(np.full((n, 1), 80.0))
    assert obs.dtype == np.float32 and obs.shape == (n, 4)
    assert rewards.dtype == np.float64 and rewards.shape == (n,)
    assert terminated.dtype == np.bool_ and terminated.shape == (n,)
    assert truncated.dtype == np.bool_ and truncated.shape == (n,)
    check_infos(infos, n)
    assert np.all(infos["current"] == 50.0)
    assert np.array_equal(obs, infos["state"].astype(np.float32))
    # Actions of shape (N,) work too.
    obs2, *_ = venv.step(np.zeros(n, np.float32))
    assert obs2.shape == (n, 4)


def test_seed_list():
    n = 3
    venv = KrangBalanceVectorEnv(n)
    a, _ = venv.reset(seed=[5, 6, 7])
    b, _ = KrangBalanceVectorEnv(n).reset(seed=5)
    assert np.array_equal(a, b)
    c, infos = venv.reset(seed=[40, 3, 1000])
    for i, s in enumerate([40, 3, 1000]):
        o, info = KrangBalanceEnv().reset(seed=s)
        assert np.array_equal(c[i], o) and np.array_equal(infos["state"][i], info["state"])
    state = [venv.batch.state(i) for i in range(n)]
    for bad in ([1, 2], [1, 2, 3, 4]):
        with pytest.raises(ValueError):
            venv.reset(seed=bad)
    assert all(np.array_equal(venv.batch.state(i), state[i]) for i in range(n))


def test_unseeded_reset_continues_the_stream():
    n = 3
    venv = KrangBalanceVectorEnv(n)
    venv.reset(seed=3)
    obs, _ = venv.reset()
    for i in range(n):
        env = KrangBalanceEnv()
        first, _ = env.reset(seed=3 + i)
        second, _ = env.reset()
        assert np.array_equal(obs[i], second)
        assert not np.array_equal(first, second)


def test_reset_options_apply_to_every_env():
    n = 3
    venv = KrangBalanceVectorEnv(n)
    states = np.array([[0.01, 0.0, 0.0, 0.0], [-0.02, 0.1, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
    obs, infos = venv.reset(seed=0, options={"initial_state": states, "impulse": (100.0, 0.5, 0.1)})
    assert np.array_equal(infos["state"], states)
    assert all(venv.batch.impulse(i) == (100.0, 0.5, 0.1) for i in range(n))
    obs, infos = venv.reset(options={"initial_state": states[0], "impulse": None})
    assert np.array_equal(infos["state"], np.tile(states[0], (n, 1)))
    assert all(venv.batch.impulse(i) is None for i in range(n))


# ----------------------------------------------------------------------------------------------
# Invalid input
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "actions",
    [
        np.zeros((3, 2)),
        np.zeros(4),
        np.zeros((2, 1)),
        np.zeros((1, 3)),
        np.zeros((3, 1, 1)),
        np.array([[0.0], [np.nan], [0.0]]),
        np.array([0.0, 0.0, np.inf]),
        "abc",
        None,
        0.0,
        np.float32(1.0),
    ],
    ids=["3x2", "4", "2x1", "1x3", "3x1x1", "nan", "inf", "str", "None", "scalar", "numpy scalar"],
)
def test_bad_actions_raise_and_leave_the_batch_unchanged(actions):
    n = 3
    venv, twin = KrangBalanceVectorEnv(n), KrangBalanceVectorEnv(n)
    venv.reset(seed=0)
    twin.reset(seed=0)
    good = np.full((n, 1), 7.0, np.float32)
    venv.step(good)
    twin.step(good)
    before = [venv.batch.state(i) for i in range(n)]
    # As SyncVectorEnv: a wrong type (no real numbers, or a scalar, which it cannot iterate
    # over) is a TypeError, a bad value a ValueError.
    with pytest.raises(TypeError if actions is None or np.ndim(actions) == 0 else ValueError):
        venv.step(actions)
    assert all(np.array_equal(venv.batch.state(i), before[i]) for i in range(n))
    assert data_equivalence(venv.step(good), twin.step(good), exact=True)


@pytest.mark.parametrize(
    "args, kwargs, name",
    [
        ((0,), {}, "num_envs"),
        ((-2,), {}, "num_envs"),
        ((1.5,), {}, "num_envs"),
        ((2,), {"num_threads": 0}, "num_threads"),
        ((2,), {"autoreset_mode": "sometimes"}, "autoreset_mode"),
        ((2,), {"render_mode": "human"}, "render_mode"),
        ((2,), {"max_episode_steps": 0}, "max_episode_steps"),
        ((2,), {"control_period": 0}, "control_period"),
        ((2,), {"param_ranges": {"mass": (0.9, 1.1)}}, "param_ranges"),
    ],
)
def test_bad_constructor_arguments(args, kwargs, name):
    with pytest.raises((ValueError, TypeError)) as excinfo:
        KrangBalanceVectorEnv(*args, **kwargs)
    assert name in str(excinfo.value)


def test_make_vec_with_zero_envs_raises():
    with pytest.raises(ValueError, match="num_envs"):
        gym.make_vec("KrangBalance-v0", num_envs=0)


@pytest.mark.parametrize(
    "options",
    [
        {"reset_mask": np.array([True, False])},
        {"reset_mask": np.array([1, 0, 1])},
        {"initial_state": np.zeros((2, 4))},
        {"initial_state": np.full(4, np.nan)},
        {"impulse": (1.0, 2.0)},
        {"bogus": True},
    ],
)
def test_bad_reset_options_raise_and_change_nothing(options):
    n = 3
    venv = KrangBalanceVectorEnv(n)
    venv.reset(seed=0)
    venv.step(np.full((n, 1), 7.0))
    before = [venv.batch.state(i) for i in range(n)]
    with pytest.raises((ValueError, TypeError)):
        venv.reset(seed=1, options=options)
    assert all(np.array_equal(venv.batch.state(i), before[i]) for i in range(n))


# ----------------------------------------------------------------------------------------------
# Rendering
# ----------------------------------------------------------------------------------------------


def test_rgb_array_render_returns_one_frame_per_env():
    n = 3
    venv = gym.make_vec("KrangBalance-v0", num_envs=n, render_mode="rgb_array")
    envs = [KrangBalanceEnv(render_mode="rgb_array") for _ in range(n)]
    venv.reset(seed=2)
    for i, env in enumerate(envs):
        env.reset(seed=2 + i)
    actions = np.array([[50.0], [-50.0], [0.0]], np.float32)
    for _ in range(60):
        venv.step(actions)
        for i, env in enumerate(envs):
            env.step(actions[i])
    frames = venv.render()
    assert isinstance(frames, tuple) and len(frames) == n
    for i, frame in enumerate(frames):
        assert isinstance(frame, np.ndarray) and frame.dtype == np.uint8
        assert frame.ndim == 3 and frame.shape[2] == 3
        assert np.array_equal(frame, envs[i].render())
    assert not np.array_equal(frames[0], frames[1])


def test_render_without_mode_returns_none():
    venv = KrangBalanceVectorEnv(2)
    venv.reset(seed=0)
    assert venv.render() is None


def test_masked_reset_reports_infos_only_for_the_reset_envs_and_needs_one_env():
    env = KrangBalanceVectorEnv(3, autoreset_mode=AutoresetMode.DISABLED)
    env.reset(seed=0)
    env.step(np.zeros(3))
    mask = np.array([False, True, False])
    _, infos = env.reset(options={"reset_mask": mask})
    assert np.array_equal(infos["_state"], mask)
    assert infos["time"][1] == 0.0 and env.batch.state(0)[0] != 0.0
    # The rows of the envs not reset hold zeros, not their live values (as SyncVectorEnv).
    assert np.all(infos["state"][[0, 2]] == 0.0) and np.all(infos["time"][[0, 2]] == 0.0)
    with pytest.raises(ValueError, match="reset_mask"):
        env.reset(options={"reset_mask": np.zeros(3, dtype=bool)})


def test_unknown_task_keyword_names_the_class():
    with pytest.raises(TypeError, match="KrangBalanceVectorEnv.*'mass'"):
        KrangBalanceVectorEnv(2, mass=3.0)
    with pytest.raises(TypeError, match="KrangBalanceEnv.*'mass'"):
        gym.make("KrangBalance-v0", mass=3.0)
