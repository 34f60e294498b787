"""Tests of krang_env.integrations.sb3.KrangVecEnv: DummyVecEnv semantics, bit-identity with the single env,
and training with Stable-Baselines3."""

import pickle
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.monitor import Monitor  # noqa: E402
from stable_baselines3.common.utils import check_for_correct_spaces  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor, VecNormalize  # noqa: E402
from stable_baselines3.common.vec_env.util import obs_space_info  # noqa: E402

import krang_env  # noqa: E402, F401  (registers the ids)
from krang_env import KrangParams  # noqa: E402
from krang_env.integrations.sb3 import KrangVecEnv  # noqa: E402

ENV_ID = "KrangBalance-v0"
STEPS = 40
# A tight tilt limit and fast starting tilt rates (rad/s), so that some episodes terminate
# (fall) within the 40-step limit while others are truncated.
FALLING = {"phi_limit": 0.06, "initial_state_range": (0.03, 1.5, 0.0, 0.0)}


def actions_for(n, steps, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(-50.0, 50.0, size=(steps, n, 1)).astype(np.float32)


def run_vec(env, actions, seed):
    env.seed(seed)
    obs = env.reset()
    record = {"reset_obs": obs, "reset_infos": [dict(i) for i in env.reset_infos], "steps": []}
    for a in actions:
        obs, rewards, dones, infos = env.step(a)
        record["steps"].append((obs, rewards, dones, infos, [dict(i) for i in env.reset_infos]))
    return record


def assert_info_equal(a, b):
    assert set(a) == set(b)
    for key in a:
        if isinstance(a[key], np.ndarray):
            assert a[key].dtype == b[key].dtype, key
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)
        else:
            assert a[key] == b[key], key


# ------------------------------------------------------------------------------------------
# Import hygiene
# ------------------------------------------------------------------------------------------


def test_import_krang_env_does_not_import_sb3_or_torch():
    code = (
        "import sys, krang_env, gymnasium; gymnasium.make('KrangBalance-v0');"
        "bad = [m for m in ('torch', 'stable_baselines3') if m in sys.modules];"
        "assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_missing_sb3_gives_an_install_hint():
    code = (
        "import sys; sys.modules['stable_baselines3'] = None\n"
        "try:\n    import krang_env.integrations.sb3\nexcept ImportError as e:\n    print(e)\n"
        "else:\n    raise SystemExit('no ImportError')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout
    assert 'pip install "krang-env[sb3]"' in out


# ------------------------------------------------------------------------------------------
# Spaces and the VecEnv contract
# ------------------------------------------------------------------------------------------


def test_spaces_and_return_types_follow_sb3():
    env = KrangVecEnv(3, ENV_ID, seed=0)
    single = gym.make(ENV_ID)
    check_for_correct_spaces(env, single.observation_space, single.action_space)
    keys, shapes, dtypes = obs_space_info(env.observation_space)
    assert keys == [None] and shapes[None] == (4,) and dtypes[None] == np.float32
    assert env.num_envs == 3 and env.action_space.shape == (1,)
    assert np.all(env.action_space.high == 50.0)
    obs = env.reset()
    assert obs.shape == (3, 4) and obs.dtype == np.float32
    assert len(env.reset_infos) == 3 and set(env.reset_infos[0]) == {"state", "current", "force", "time", "diverged"}
    obs, rewards, dones, infos = env.step(np.zeros((3, 1), np.float32))
    assert obs.shape == (3, 4) and obs.dtype == np.float32
    assert rewards.shape == (3,) and rewards.dtype == np.float32
    assert dones.shape == (3,) and dones.dtype == np.bool_
    assert isinstance(infos, list) and len(infos) == 3
    assert infos[0]["state"].dtype == np.float64 and infos[0]["time"] == pytest.approx(0.002)
    assert infos[0]["TimeLimit.truncated"] is False
    # (n,) actions are accepted as well as (n, 1).
    env.step(np.zeros(3))
    env.close()


def test_env_id_kwargs_are_used_and_task_kwargs_override():
    noisy = KrangVecEnv(2, "KrangBalanceNoisy-v0", seed=1)
    plain = KrangVecEnv(2, ENV_ID, seed=1).reset()
    assert not np.array_equal(noisy.reset(), plain)  # noise on phi
    quiet = KrangVecEnv(2, "KrangBalanceNoisy-v0", seed=1, noise_std=(0.0, 0.0, 0.0, 0.0))
    np.testing.assert_array_equal(quiet.reset(), plain)
    assert KrangVecEnv(1, "KrangBalanceUnsaturated-v0").action_space.high[0] == 200.0
    assert noisy.spec.id == "KrangBalanceNoisy-v0" and KrangVecEnv(1).spec is None
    with pytest.raises(ValueError, match="unknown env_id"):
        KrangVecEnv(1, "NoSuchEnv-v0")
    with pytest.raises(ValueError, match="not a Krang"):
        KrangVecEnv(1, "CartPole-v1")
    with pytest.raises(ValueError, match="n_envs"):
        KrangVecEnv(0)
    with pytest.raises(ValueError, match="render_mode"):
        KrangVecEnv(1, render_mode="human")


# ------------------------------------------------------------------------------------------
# Bit-identity
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("task", [{}, FALLING], ids=["truncations", "falls"])
def test_bit_identical_to_single_envs(task):
    n, seed, steps = 4, 123, 130
    actions = actions_for(n, steps)
    vec = run_vec(KrangVecEnv(n, ENV_ID, max_episode_steps=STEPS, **task), actions, seed)
    ends = {"terminated": 0, "truncated": 0}
    for i in range(n):
        single = gym.make(ENV_ID, max_episode_steps=STEPS, **task)
        obs, info = single.reset(seed=seed + i)
        np.testing.assert_array_equal(obs, vec["reset_obs"][i])
        assert_info_equal(info, vec["reset_infos"][i])
        for k, a in enumerate(actions):
            obs, reward, terminated, truncated, info = single.step(a[i])
            v_obs, v_rew, v_done, v_info, v_reset_infos = vec["steps"][k]
            assert v_rew[i] == np.float32(reward), (i, k)
            assert v_done[i] == (terminated or truncated), (i, k)
            assert v_info[i]["TimeLimit.truncated"] == (truncated and not terminated)
            assert_info_equal(info, {key: v_info[i][key] for key in info})
            if terminated or truncated:
                ends["terminated" if terminated else "truncated"] += 1
                np.testing.assert_array_equal(v_info[i]["terminal_observation"], obs)
                assert v_info[i]["terminal_observation"].dtype == np.float32
                obs, info = single.reset()
                assert_info_equal(info, v_reset_infos[i])
            else:
                assert "terminal_observation" not in v_info[i]
            np.testing.assert_array_equal(v_obs[i], obs, err_msg=f"env {i} step {k}")
    if task:
        assert ends["terminated"] > 0 and ends["truncated"] > 0
    else:
        assert ends["truncated"] == n * (steps // STEPS)


def test_bit_identical_to_dummy_vec_env():
    n, seed, steps = 4, 7, 130
    actions = actions_for(n, steps, seed=1)

    def make(i):
        return lambda: gym.make(ENV_ID, max_episode_steps=STEPS, **FALLING)

    dummy = DummyVecEnv([make(i) for i in range(n)])
    ours = KrangVecEnv(n, ENV_ID, max_episode_steps=STEPS, **FALLING)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the passive env checker's remarks
        expected = run_vec(dummy, actions, seed)
    got = run_vec(ours, actions, seed)
    np.testing.assert_array_equal(got["reset_obs"], expected["reset_obs"])
    for a, b in zip(got["reset_infos"], expected["reset_infos"]):
        assert_info_equal(a, b)
    for k, (g, e) in enumerate(zip(got["steps"], expected["steps"])):
        for x, y in zip(g[:3], e[:3]):
            assert x.dtype == y.dtype and x.shape == y.shape
            np.testing.assert_array_equal(x, y, err_msg=f"step {k}")
        for a, b in zip(g[3], e[3]):
            assert_info_equal(a, b)
        for a, b in zip(g[4], e[4]):
            assert_info_equal(a, b)
    terminated = [not info["TimeLimit.truncated"] for step in got["steps"] for d, info in zip(step[2], step[3]) if d]
    assert any(terminated) and not all(terminated)
    # A second reset without seeds continues each env's stream, as DummyVecEnv's envs do.
    np.testing.assert_array_equal(ours.reset(), dummy.reset())


def test_seeding():
    a = KrangVecEnv(3, seed=5)
    b = KrangVecEnv(3)
    assert b.seed(5) == [5, 6, 7]
    np.testing.assert_array_equal(a.reset(), b.reset())
    # Seeds are used once: the next reset draws new starts.
    assert not np.array_equal(a.reset(), b.seed(5) and b.reset())
    np.testing.assert_array_equal(KrangVecEnv(3, seed=5).reset(), KrangVecEnv(3, seed=5).reset())
    # Unseeded envs differ from each other.
    obs = KrangVecEnv(8).reset()
    assert len(set(obs[:, 0].tolist())) == 8
    with pytest.raises(ValueError, match="seed"):
        a.seed(-1)


# ------------------------------------------------------------------------------------------
# SB3 wrappers and training
# ------------------------------------------------------------------------------------------


def test_vec_monitor_and_vec_normalize_wrap_it(tmp_path):
    env = VecNormalize(VecMonitor(KrangVecEnv(2, ENV_ID, max_episode_steps=20, seed=0)))
    obs = env.reset()
    assert obs.shape == (2, 4)
    total = np.zeros(2)
    for _ in range(20):
        obs, rewards, dones, infos = env.step(np.zeros((2, 1), np.float32))
        total += env.get_original_reward()
    assert dones.all()
    for i in range(2):
        episode = infos[i]["episode"]
        assert episode["l"] == 20
        assert episode["r"] == pytest.approx(total[i], abs=1e-4)
        assert infos[i]["terminal_observation"].shape == (4,)
    env.save(str(tmp_path / "vecnormalize.pkl"))
    loaded = VecNormalize.load(str(tmp_path / "vecnormalize.pkl"), KrangVecEnv(2, ENV_ID))
    np.testing.assert_array_equal(loaded.obs_rms.mean, env.obs_rms.mean)


@pytest.fixture
def one_torch_thread():
    # A tiny MLP gains nothing from more threads and, on small machines, loses a lot.
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def test_ppo_learns_without_error(one_torch_thread):
    env = VecNormalize(VecMonitor(KrangVecEnv(8, ENV_ID, max_episode_steps=300)))
    model = PPO("MlpPolicy", env, n_steps=256, batch_size=64, seed=0, device="cpu")
    model.learn(3000)
    obs = env.reset()
    actions, _ = model.predict(obs, deterministic=True)
    assert actions.shape == (8, 1)
    env.step(actions)
    assert len(model.ep_info_buffer) > 0  # VecMonitor reported episodes


# ------------------------------------------------------------------------------------------
# Attributes, methods, rendering, options
# ------------------------------------------------------------------------------------------


def test_get_attr():
    env = KrangVecEnv(3, ENV_ID, seed=0, param_ranges={"body_mass": (0.5, 1.5)})
    env.reset()
    params = env.get_attr("params")
    assert len(params) == 3 and all(isinstance(p, KrangParams) for p in params)
    masses = [p.body_mass for p in params]
    assert len(set(masses)) == 3  # the true, randomised plants
    single = gym.make(ENV_ID, param_ranges={"body_mass": (0.5, 1.5)})
    single.reset(seed=1)
    assert env.get_attr("params", 1)[0] == single.unwrapped.params
    assert env.get_attr("render_mode") == [None] * 3
    assert env.get_attr("state", [0, 2])[1].shape == (4,)
    assert env.get_attr("max_episode_steps", 0) == [5000]
    assert env.get_attr("metadata")[0]["render_fps"] == 50
    assert env.has_attr("impulse") and not env.has_attr("nope")
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        env.get_attr("nope")
    with pytest.raises(IndexError):
        env.get_attr("state", 3)


def test_set_attr():
    env = KrangVecEnv(2, seed=0)
    with pytest.raises(AttributeError, match="read-only"):
        env.set_attr("params", KrangParams())
    with pytest.raises(AttributeError, match="no attribute 'gravity'"):
        env.set_attr("gravity", 1.0)
    with pytest.raises(ValueError, match="all envs"):
        env.set_attr("render_mode", "rgb_array", indices=0)
    env.set_attr("render_mode", "rgb_array")
    assert env.render_mode == "rgb_array" and env.get_attr("render_mode") == ["rgb_array"] * 2
    env.reset()
    assert env.render().shape == (800, 600, 3)  # two 600x400 frames, tiled one above the other


def test_set_attr_keeps_other_attributes_per_env_as_dummy_vec_env_does():
    env = KrangVecEnv(3, seed=0)
    env.set_attr("episode_label", "a")
    env.set_attr("episode_label", "b", indices=[2])
    assert env.get_attr("episode_label") == ["a", "a", "b"]
    assert env.env_method("get_wrapper_attr", "episode_label", indices=2) == ["b"]
    env.env_method("set_wrapper_attr", "episode_label", "c", indices=0)
    assert env.get_attr("episode_label") == ["c", "a", "b"]
    env.set_attr("only_here", 1, indices=1)
    assert env.has_attr("only_here") is False  # not on every env
    assert env.get_attr("only_here", 1) == [1]
    with pytest.raises(AttributeError, match="no attribute 'only_here'"):
        env.get_attr("only_here", 0)
    for task_name in ("max_current", "action_repeat", "body_mass"):
        with pytest.raises(AttributeError, match=f"no attribute '{task_name}' to set"):
            env.set_attr(task_name, 1.0)
    with pytest.raises(AttributeError, match="read-only"):
        env.set_attr("state", np.zeros(4), indices=0)


def test_env_method_reset_of_several_envs_matches_single_envs():
    env = KrangVecEnv(3, ENV_ID, seed=0)
    env.reset()
    results = env.env_method("reset", seed=7, indices=[0, 2])
    single = gym.make(ENV_ID)
    expected, info = single.reset(seed=7)
    for obs, got in results:
        np.testing.assert_array_equal(obs, expected)
        np.testing.assert_array_equal(got["state"], info["state"])
    np.testing.assert_array_equal(env.get_attr("state", 0)[0], env.get_attr("state", 2)[0])


def test_env_method_and_env_is_wrapped():
    env = KrangVecEnv(3, ENV_ID)
    env.seed(10)
    env.reset()
    assert env.env_is_wrapped(Monitor) == [False] * 3
    ((obs, info),) = env.env_method("reset", seed=42, indices=1)
    single = gym.make(ENV_ID)
    expected, _ = single.reset(seed=42)
    np.testing.assert_array_equal(obs, expected)
    assert env.reset_infos[1]["time"] == 0.0
    assert env.env_method("get_wrapper_attr", "render_mode") == [None] * 3
    assert env.env_method("has_wrapper_attr", "params") == [True] * 3
    assert env.env_method("render") == [None] * 3
    with pytest.raises(AttributeError, match="no method 'compute_reward'"):
        env.env_method("compute_reward")


def test_render_and_get_images():
    env = KrangVecEnv(3, render_mode="rgb_array", seed=0)
    env.reset()
    images = env.get_images()
    assert len(images) == 3 and images[0].shape == (400, 600, 3) and images[0].dtype == np.uint8
    assert env.render("rgb_array").shape == (800, 1200, 3)  # 2x2 tiles, one blank
    assert env.render().shape == (800, 1200, 3)
    assert env.metadata["render_fps"] == 50
    with pytest.warns(UserWarning):
        assert KrangVecEnv(2).render() is None


def test_set_options_fix_the_next_reset():
    env = KrangVecEnv(2, seed=0)
    env.set_options(
        [{"initial_state": [0.1, 0.0, 0.0, 0.0], "impulse": None}, {"params": KrangParams(body_mass=100.0)}]
    )
    obs = env.reset()
    assert obs[0, 0] == np.float32(0.1) and env.get_attr("impulse", 0) == [None]
    assert env.get_attr("params", 1)[0].body_mass == 100.0
    # Options are used once.
    env.reset()
    assert env.get_attr("params", 1)[0].body_mass == KrangParams().body_mass
    env.set_options({"reset_mask": np.array([True, False])})
    with pytest.raises(ValueError, match="reset_mask"):
        env.reset()
    env.set_options({"bogus": 1})
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset()


@pytest.mark.parametrize(
    "bad",
    [np.zeros((3, 1)), np.zeros((2, 2)), np.array([[0.0], [np.nan]]), np.array([np.inf, 0.0]), "ab", [[0.0], None]],
    ids=["too-many", "2-wide", "nan", "inf", "string", "none"],
)
def test_invalid_actions_raise_and_leave_the_state_alone(bad):
    env, twin = KrangVecEnv(2, seed=3), KrangVecEnv(2, seed=3)
    env.reset(), twin.reset()
    env.step(np.ones(2)), twin.step(np.ones(2))
    before = np.array(env.get_attr("state"))
    # A bad value is a ValueError, a wrong type (no real numbers) a TypeError, as in Gymnasium.
    wrong_type = isinstance(bad, (str, list))
    with pytest.raises(TypeError if wrong_type else ValueError):
        env.step(bad)
    np.testing.assert_array_equal(np.array(env.get_attr("state")), before)
    a, b = env.step(np.ones(2)), twin.step(np.ones(2))
    np.testing.assert_array_equal(a[0], b[0])
    with pytest.raises(RuntimeError, match="step_async"):
        env.step_wait()


def test_step_before_reset_raises():
    with pytest.raises(RuntimeError, match="reset"):
        KrangVecEnv(1).step(np.zeros(1))


def test_vec_normalize_pickles_without_the_native_batch():
    env = VecNormalize(KrangVecEnv(2, seed=0))
    env.reset()
    state = pickle.dumps(env.__getstate__())
    assert len(state) > 0


def test_default_episode_limit_is_the_registered_one():
    """10 s of decisions for every id: 500 steps where each step holds 10 control periods."""
    assert KrangVecEnv(1, "KrangBalance20ms-v0").task_config.max_episode_steps == 500
    assert KrangVecEnv(1, "KrangBalance-v0").task_config.max_episode_steps == 5000
    assert KrangVecEnv(1).task_config.max_episode_steps == 5000
    assert KrangVecEnv(1, "KrangBalance20ms-v0", max_episode_steps=None).task_config.max_episode_steps is None
