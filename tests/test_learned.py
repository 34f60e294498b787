"""Learned balancers: settings files, loading errors, the action hold, the NumPy actor and
the shipped models."""

from __future__ import annotations

import json
import math
import zipfile
from pathlib import Path

import numpy as np
import pytest

import krang_env
from krang_env.control.policies import LQRPolicy
from krang_env.learned import (
    SETTINGS_FILE,
    SHIPPED_MODELS,
    HeldPolicy,
    ModelError,
    Settings,
    hold_actions,
    load,
    read_settings,
    shipped_model_path,
)

SETTINGS = Settings(
    algo="sac",
    env_id="KrangBalance-v0",
    env_kwargs={"reward_current_weight": 0.1},
    action_repeat=1,
    action_scale=50.0,
    obs_mean=(0.0, 0.1, 0.2, 0.3),
    obs_var=(1.0, 2.0, 3.0, 4.0),
    clip_obs=10.0,
    epsilon=1e-8,
    training={"seed": 3},
)


def write_settings(folder: Path, document) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / SETTINGS_FILE).write_text(json.dumps(document) if not isinstance(document, str) else document)
    return folder


def test_settings_round_trip(tmp_path):
    folder = write_settings(tmp_path / "m", SETTINGS.to_json())
    assert read_settings(folder) == SETTINGS
    assert read_settings(folder / SETTINGS_FILE) == SETTINGS


def test_decision_period_follows_action_repeat_and_control_period():
    s = Settings(**{**vars(SETTINGS), "action_repeat": 10})
    assert s.control_period == krang_env._core.DEFAULT_CONTROL_PERIOD
    assert s.decision_period == pytest.approx(10 * s.control_period)
    s = Settings(**{**vars(SETTINGS), "env_kwargs": {"control_period": 0.005}})
    assert s.decision_period == 0.005


@pytest.mark.parametrize(
    "change, message",
    [
        ({"version": 99}, "settings version 99"),
        ({"algo": "dqn"}, "algo 'dqn'"),
        ({"action_repeat": 0}, "action_repeat must be an integer >= 1"),
        ({"action_repeat": True}, "action_repeat must be an integer >= 1"),
        ({"action_scale": -5}, "action_scale must be a current > 0 A"),
        ({"observation_normalization": {"mean": [0, 0], "var": [1, 1], "clip_obs": 10, "epsilon": 1e-8}}, "4 values"),
        ({"observation_normalization": {"mean": [0] * 4, "var": [-1] * 4, "clip_obs": 10, "epsilon": 1e-8}}, "finite"),
        ({"env_kwargs": [1, 2]}, "env_kwargs must be a JSON object"),
    ],
)
def test_bad_settings_name_the_file_and_the_field(tmp_path, change, message):
    folder = write_settings(tmp_path / "m", {**SETTINGS.to_json(), **change})
    with pytest.raises(ModelError, match=message) as info:
        read_settings(folder)
    assert str(folder / SETTINGS_FILE) in str(info.value)


def test_missing_key_and_corrupt_json_name_the_file(tmp_path):
    document = SETTINGS.to_json()
    del document["env_id"]
    folder = write_settings(tmp_path / "a", document)
    with pytest.raises(ModelError, match="missing key 'env_id'"):
        read_settings(folder)
    folder = write_settings(tmp_path / "b", "{not json")
    with pytest.raises(ModelError, match=r"b/krang\.json: unreadable settings file"):
        read_settings(folder)
    with pytest.raises(ModelError, match="no such settings file"):
        read_settings(tmp_path)


def test_unknown_names_and_paths():
    with pytest.raises(ModelError, match=r"'dqn' is neither a shipped model \(ppo, sac, td3, sac_residual\)"):
        load("dqn")
    with pytest.raises(ModelError, match="unknown shipped model"):
        shipped_model_path("dqn")
    assert isinstance(ModelError("x"), ValueError)


def test_missing_and_corrupt_model_files(tmp_path):
    folder = write_settings(tmp_path / "m", SETTINGS.to_json())
    with pytest.raises(ModelError, match=r"no actor\.npz"):
        load(folder)
    with pytest.raises(ModelError, match=r"model\.zip: no such model file"):
        load(folder, trust_pickle=True)
    (folder / "model.zip").write_bytes(b"garbage")
    with pytest.raises(ModelError, match="corrupt model file"):
        load(folder, trust_pickle=True)
    with zipfile.ZipFile(folder / "model.zip", "w") as archive:
        archive.writestr("something", "else")
    with pytest.raises(ModelError, match="not a Stable-Baselines3 model"):
        load(folder, trust_pickle=True)


def test_hold_decides_every_k_calls_and_on_episode_start():
    calls = []

    def decide(obs):
        calls.append(obs.shape[0])
        return obs[:, :1].astype(np.float32) * 10

    obs = np.arange(8, dtype=np.float64).reshape(2, 4)
    state = None
    seen = []
    for k in range(7):
        start = np.array([k == 0, k == 4])
        actions, state = hold_actions(decide, obs + k, state, start, 3)
        seen.append(actions[:, 0].tolist())
    # env 0 decides at calls 0, 3, 6; env 1 at 0, 3 and (episode start) 4, then holds to 6.
    assert [row[0] for row in seen] == [0, 0, 0, 30, 30, 30, 60]
    assert [row[1] for row in seen] == [40, 40, 40, 70, 80, 80, 80]
    single, _ = hold_actions(decide, obs[0], None, None, 2)
    assert single.shape == (1,)
    with pytest.raises(ValueError, match=r"shape \(N, 4\)"):
        hold_actions(decide, np.zeros((2, 3)), None, None, 2)


def test_held_lqr_on_the_2ms_task_equals_lqr_on_the_action_repeat_task():
    """An LQR held for 10 periods of the 2 ms task and the same LQR on a task whose steps hold
    the current for 10 periods drive the same plant bit for bit."""
    held_env = gym_vec(2, {})
    repeat_env = gym_vec(2, {"action_repeat": 10})
    lqr = LQRPolicy(control_period=0.02)
    held = HeldPolicy(lqr, 10)
    obs_h, info_h = held_env.reset(seed=5)
    obs_r, info_r = repeat_env.reset(seed=5)
    np.testing.assert_array_equal(info_h["state"], info_r["state"])
    state = None
    for step in range(60):
        for k in range(10):
            actions, state = held.predict(obs_h, state=state, episode_start=np.array([step == 0 and k == 0] * 2))
            obs_h, _, _, _, info_h = held_env.step(actions)
        obs_r, _, _, _, info_r = repeat_env.step(lqr.predict(obs_r)[0])
        np.testing.assert_array_equal(info_h["state"], info_r["state"])


def gym_vec(n, kwargs):
    import gymnasium as gym

    return gym.make_vec("KrangBalance-v0", num_envs=n, vectorization_mode="vector_entry_point", **kwargs)


def test_held_policy_rejects_bad_repeat_and_passes_overrides():
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="action_repeat must be an integer >= 1"):
            HeldPolicy(LQRPolicy(), bad)
    held = HeldPolicy(LQRPolicy(), 10).with_overrides(position_control=False)
    assert held.policy.gains[2] == 0.0 and held.action_repeat == 10


# ------------------------------------------------------------------------------------------
# With Stable-Baselines3
# ------------------------------------------------------------------------------------------


def test_numpy_actor_matches_sb3_predict_for_every_algorithm():
    sb3 = pytest.importorskip("stable_baselines3")
    from krang_env.learned import NumpyActor

    rng = np.random.default_rng(0)
    obs = (rng.normal(size=(256, 4)) * 3).astype(np.float32)
    for name, kwargs in (("PPO", {"use_sde": True}), ("PPO", {}), ("SAC", {}), ("TD3", {})):
        env = _unit_env()
        model = getattr(sb3, name)("MlpPolicy", env, seed=1, device="cpu", **kwargs)
        actor = NumpyActor.from_model(model)
        assert actor is not None, name
        expected = model.predict(obs, deterministic=True)[0]
        np.testing.assert_allclose(actor(obs), expected, atol=1e-5, err_msg=name)


def _unit_env():
    from gymnasium import spaces
    from stable_baselines3.common.vec_env import VecEnvWrapper

    from krang_env.integrations.sb3 import KrangVecEnv

    class Unit(VecEnvWrapper):
        def __init__(self, venv):
            super().__init__(venv, action_space=spaces.Box(-1.0, 1.0, (1,), np.float32))

        def reset(self):
            return self.venv.reset()

        def step_async(self, actions):
            self.venv.step_async(actions * 50.0)

        def step_wait(self):
            return self.venv.step_wait()

    return Unit(KrangVecEnv(2, "KrangBalance-v0", seed=0))


def test_a_model_for_other_spaces_is_refused(tmp_path):
    sb3 = pytest.importorskip("stable_baselines3")
    import gymnasium as gym

    model = sb3.PPO("MlpPolicy", gym.make("Pendulum-v1"), n_steps=64, device="cpu")
    folder = write_settings(tmp_path / "pendulum", {**SETTINGS.to_json(), "algo": "ppo"})
    model.save(folder / "model.zip")
    with pytest.raises(ModelError, match=r"a model for other spaces \(observations \(3,\)"):
        load(folder, trust_pickle=True)
    folder = write_settings(tmp_path / "wrong_algo", SETTINGS.to_json())  # says SAC, holds PPO
    model.save(folder / "model.zip")
    with pytest.raises(ModelError, match="cannot be loaded as SAC"):
        load(folder, trust_pickle=True)


@pytest.mark.parametrize("name", SHIPPED_MODELS)
def test_shipped_model_keeps_the_nominal_task_up(name):
    """Every shipped balancer loads by name and keeps 20 seeded nominal episodes of
    KrangBalance-v0 up, deciding every 2 ms (a stale or broken model fails here)."""
    policy = load(name)
    s = policy.settings
    algo, _, variant = name.partition("_")
    env_id = "KrangBalanceRobust-v0" if variant == "residual" else "KrangBalance-v0"
    assert (s.algo, s.env_id, s.action_repeat) == (algo, env_id, 1)
    assert (s.residual is not None) == (variant == "residual")
    assert s.training["seed"] == 0, "the shipped model is training seed 0, chosen before training"
    assert (shipped_model_path(name) / "model.zip").stat().st_size < 1_000_000
    result = krang_env.evaluate(policy, ["nominal"], episodes=20, seed=123).results[0]
    assert result.success_rate == 1.0
    assert math.isfinite(result.cost_mean) and result.peak_current <= 50.0


def test_balancer_folder_names_shipped_models_and_trained_folders(tmp_path):
    from krang_env.learned import balancer_folder

    assert balancer_folder("sac") == shipped_model_path("sac")
    folder = write_settings(tmp_path / "run", SETTINGS.to_json())
    assert balancer_folder(folder) == folder
    assert balancer_folder(folder / "model.zip") == folder  # the zip need not exist yet
    assert balancer_folder(folder / SETTINGS_FILE) == folder
    assert balancer_folder(tmp_path) is None  # a folder without krang.json
    assert balancer_folder(tmp_path / "bare.zip") is None  # a bare SB3 zip: load_sb3_policy's


def test_a_committed_seed_is_labelled_by_its_folder():
    root = Path(__file__).resolve().parent.parent
    assert load("ppo").name == "PPO"
    assert load(root / "baselines" / "models" / "ppo_s1").name == "PPO (ppo_s1)"


# ------------------------------------------------------------------------------------------
# Every field of the settings and every array of the actor checked on load
# ------------------------------------------------------------------------------------------

NORM = SETTINGS.to_json()["observation_normalization"]


@pytest.mark.parametrize(
    "change, field",
    [
        ({"version": True}, "settings version True"),
        ({"version": 1.0}, "settings version 1.0"),
        ({"version": "1"}, "settings version '1'"),
        ({"library": 3}, "library 3"),
        ({"algo": ["sac"]}, r"algo \['sac'\]"),
        ({"env_id": "CartPole-v1"}, "env_id 'CartPole-v1' is not a Krang id"),
        ({"env_id": 7}, "env_id 7"),
        ({"env_kwargs": {"control_period": -0.002}}, "env_kwargs: .*control_period"),
        ({"env_kwargs": {"control_period": 1e9}}, "env_kwargs: .*control_period"),
        ({"env_kwargs": {"control_period": "fast"}}, "env_kwargs: .*control_period"),
        ({"env_kwargs": {"not_a_knob": 1}}, "env_kwargs: .*not_a_knob"),
        ({"action_repeat": 10}, "action_repeat 10 is not the 1 of its task"),
        ({"action_repeat": 2.0}, "action_repeat must be an integer"),
        ({"action_repeat": 10**12, "env_id": "KrangBalance20ms-v0"}, "action_repeat"),
        ({"action_scale": float("nan")}, "not standard JSON"),
        ({"action_scale": float("inf")}, "not standard JSON"),
        ({"action_scale": 0}, "action_scale must be a current > 0 A"),
        ({"action_scale": "50"}, "action_scale must be a number"),
        ({"action_scale": True}, "action_scale must be a number"),
        ({"action_scale": 1e6}, r"action_scale must be a finite number in \(0, 50\] A"),
        ({"observation_normalization": [1, 2]}, "observation_normalization must be a JSON object"),
        ({"observation_normalization": {**NORM, "mean": [0, 0, 0, "x"]}}, r"observation_normalization\.mean\[3\]"),
        ({"observation_normalization": {**NORM, "mean": [0, 0, 0, True]}}, r"observation_normalization\.mean\[3\]"),
        ({"observation_normalization": {**NORM, "var": [1, 1, 1, 1e400]}}, "not standard JSON"),
        ({"observation_normalization": {**NORM, "clip_obs": 0}}, r"observation_normalization\.clip_obs"),
        ({"observation_normalization": {**NORM, "clip_obs": -10}}, r"observation_normalization\.clip_obs"),
        ({"observation_normalization": {**NORM, "clip_obs": 1e300}}, r"observation_normalization\.clip_obs"),
        ({"observation_normalization": {**NORM, "epsilon": -1e-8}}, r"observation_normalization\.epsilon"),
        ({"observation_normalization": {**NORM, "epsilon": 1e300}}, r"observation_normalization\.epsilon"),
        ({"observation_normalization": {**NORM, "epsilon": "1e-8"}}, r"observation_normalization\.epsilon"),
        (
            {"observation_normalization": {**NORM, "var": [0, 1, 1, 1], "epsilon": 0}},
            "a variance of 0 needs an epsilon > 0",
        ),
        ({"observation_normalization": {**NORM, "extra": 1}}, "observation_normalization: unknown keys 'extra'"),
        ({"training": [1]}, "training must be a JSON object"),
        ({"action_scal": 50}, "unknown keys 'action_scal'"),
    ],
)
def test_every_settings_field_is_checked(tmp_path, change, field):
    folder = write_settings(tmp_path / "m", {**SETTINGS.to_json(), **change})
    with pytest.raises(ModelError, match=field) as info:
        read_settings(folder)
    assert str(folder / SETTINGS_FILE) in str(info.value) and "\n" not in str(info.value)


def test_the_committed_settings_pass_the_checks():
    root = Path(__file__).resolve().parent.parent
    for path in [*root.glob("krang_env/models/*/krang.json"), *root.glob("baselines/models/*/krang.json")]:
        assert read_settings(path.parent).to_json()["version"] == 1


def test_deeply_nested_and_oversized_settings_are_refused(tmp_path):
    folder = write_settings(tmp_path / "deep", "[" * 100_000 + "]" * 100_000)
    with pytest.raises(ModelError, match="unreadable settings file"):
        read_settings(folder)
    folder = write_settings(tmp_path / "big", json.dumps({**SETTINGS.to_json(), "training": {"x": "y" * (2 << 20)}}))
    with pytest.raises(ModelError, match="larger than the"):
        read_settings(folder)


def test_a_fifo_or_an_endless_device_is_refused_at_once(tmp_path):
    import os
    import threading

    fifo = tmp_path / "fifo"
    fifo.mkdir()
    os.mkfifo(fifo / SETTINGS_FILE)
    zero = tmp_path / "zero"
    zero.mkdir()
    (zero / SETTINGS_FILE).symlink_to("/dev/zero")
    actor = write_settings(tmp_path / "actor", SETTINGS.to_json())
    os.mkfifo(actor / "actor.npz")
    outcome = {}

    def attempt():
        for folder, call in ((fifo, read_settings), (zero, read_settings), (actor, load)):
            try:
                call(folder)
            except ModelError as exc:
                outcome[folder.name] = str(exc)

    worker = threading.Thread(target=attempt, daemon=True)
    worker.start()
    worker.join(timeout=20)
    assert not worker.is_alive(), "reading a FIFO or /dev/zero hung"
    assert "not a regular file (a FIFO)" in outcome["fifo"]
    assert "not a regular file (a device or socket)" in outcome["zero"]
    assert "not a regular file (a FIFO)" in outcome["actor"]


def _actor_file(path: Path, **arrays) -> Path:
    base = {
        "kinds": np.array(["linear", "tanh", "linear"]),
        "w0": np.full((4, 3), 0.1, np.float32),
        "b0": np.zeros(3, np.float32),
        "w2": np.full((3, 1), 0.1, np.float32),
        "b2": np.zeros(1, np.float32),
    }
    base.update(arrays)
    np.savez(path, **{k: v for k, v in base.items() if v is not None})
    return path


@pytest.mark.parametrize(
    "arrays, message",
    [
        ({"w0": np.full((4, 3), np.nan, np.float32)}, "w0 must be finite"),
        ({"w0": np.full((4, 3), 1e30)}, "w0 must be finite with magnitudes"),
        ({"b2": np.array([np.inf], np.float32)}, "b2 must be finite"),
        ({"w0": np.ones((4, 3), np.int64)}, "w0 must be a 2-d float array"),
        ({"w0": np.ones((4, 3), bool)}, "w0 must be a 2-d float array"),
        ({"b0": np.zeros((3, 1), np.float32)}, "b0 must be a 1-d float array"),
        ({"w0": np.ones((5, 3), np.float32)}, r"do not follow 4 inputs"),
        ({"w2": np.ones((3, 2), np.float32), "b2": np.zeros(2, np.float32)}, "4 observations -> 2 actions"),
        ({"w2": None}, "no w2 array"),
        ({"kinds": np.array(["linear", "sigmoid", "linear"])}, r"kinds\[1\]: unknown layer 'sigmoid'"),
        ({"kinds": np.array([1, 2, 3])}, "kinds must be 1 to 64 layer names"),
        ({"kinds": np.array([], dtype=str)}, "kinds must be 1 to 64 layer names"),
        ({"extra": np.zeros(2)}, "arrays extra belong to no layer"),
        (
            {"kinds": np.array(["linear", "clip", "linear"]), "low1": np.float32(1), "high1": np.float32(-1)},
            "low1 must be < high1",
        ),
        (
            {"kinds": np.array(["linear", "clip", "linear"]), "low1": np.float32(np.nan), "high1": np.float32(1)},
            "low1 must be finite",
        ),
        ({"kinds": np.array(["tanh"]), "w0": None, "b0": None, "w2": None, "b2": None}, "no linear layer"),
    ],
)
def test_every_actor_array_is_checked(tmp_path, arrays, message):
    from krang_env.learned import NumpyActor

    path = _actor_file(tmp_path / "actor.npz", **arrays)
    with pytest.raises(ModelError, match=message) as info:
        NumpyActor.read(path)
    assert str(path) in str(info.value)


def test_an_actor_that_overflows_is_refused_and_a_good_one_loads(tmp_path):
    from krang_env.learned import NumpyActor

    good = NumpyActor.read(_actor_file(tmp_path / "good.npz"))
    assert good(np.zeros((2, 4), np.float32)).shape == (2, 1)
    deep = {"kinds": np.array(["linear"] * 8)}
    for i in range(8):
        deep[f"w{i}"] = np.full((4, 4) if i < 7 else (4, 1), 1e4, np.float32)
        deep[f"b{i}"] = np.zeros(4 if i < 7 else 1, np.float32)
    np.savez(tmp_path / "deep.npz", **deep)
    with pytest.raises(ModelError, match="actions are not finite"):
        NumpyActor.read(tmp_path / "deep.npz")
    (tmp_path / "empty.npz").write_bytes(b"")
    with pytest.raises(ModelError, match="not a valid actor file"):
        NumpyActor.read(tmp_path / "empty.npz")


def test_a_bad_model_stops_the_comparison_before_any_episode(tmp_path, capsys):
    from krang_env.studies.comparison.cli import main as compare_main

    folder = write_settings(tmp_path / "bad", {**SETTINGS.to_json(), "action_scale": -1})
    _actor_file(folder / "actor.npz")
    assert compare_main(["--models", str(folder), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "action_scale" in err[0] and str(folder) in err[0]
    assert not (tmp_path / "out").exists()
