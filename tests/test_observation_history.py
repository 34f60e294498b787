"""A learned balancer that sees its latest observations (the zoo's ``frame_stack``): the loaded
policy keeps the history exactly as SB3's ``VecFrameStack`` kept it in training, its
``krang.json`` says how long it is, and every bad value is refused by name."""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from krang_env.learned import LearnedPolicy, ModelError, NumpyActor, Settings, load, read_settings, shipped_model_path
from krang_env.learned.settings import MAX_OBSERVATION_HISTORY

#: The checkout's zoo hyperparameter files (data the trainer reads).
HYPERPARAMS = Path(__file__).resolve().parent.parent / "baselines" / "hyperparams"

# Kicks of 3 kN early and a low fall threshold, so that episodes end and autoreset.
TASK = {"phi_limit": 0.055, "kick_start": (0.0, 0.2), "kick_magnitude": (3000.0, 3000.0)}


def _history_folder(tmp_path: Path, history, actor_steps: int = 0) -> Path:
    """The shipped TD3's files with settings that say it sees ``history`` observations, and
    with ``actor_steps`` a random actor reading that many steps of 4 in place of its own."""
    folder = tmp_path / "history"
    shutil.copytree(shipped_model_path("td3"), folder)
    settings = json.loads((folder / "krang.json").read_text())
    settings["observation_history"] = history
    if isinstance(history, int) and not isinstance(history, bool) and 1 <= history <= MAX_OBSERVATION_HISTORY:
        # One statistic per observation of the history, as VecNormalize keeps them.
        for key in ("mean", "var"):
            settings["observation_normalization"][key] *= history
    (folder / "krang.json").write_text(json.dumps(settings))
    if actor_steps:
        rng = np.random.default_rng(1)
        weights = [rng.normal(size=shape).astype(np.float32) for shape in ((4 * actor_steps, 8), (8,), (8, 1), (1,))]
        layers = [("linear", weights[0], weights[1]), ("tanh",), ("linear", weights[2], weights[3]), ("tanh",)]
        NumpyActor(layers).save(folder / "actor.npz")
    return folder


def test_the_loaded_policy_keeps_the_history_as_vecframestack_did_in_training():
    pytest.importorskip("stable_baselines3")
    import stable_baselines3 as sb3

    from krang_env.integrations.sb3 import KrangVecEnv
    from krang_env.integrations.sb3.export import ACTOR_TOLERANCE
    from krang_env.training.hyperparams import read_hyperparams
    from krang_env.training.sb3 import settings_of, wrap

    n, k, steps = 3, 4, 400
    params = read_hyperparams(HYPERPARAMS / "td3.yml", "KrangBalance-v0")
    params["frame_stack"] = k
    env = wrap(KrangVecEnv(n, "KrangBalance-v0", seed=3, **TASK), params, history=k)
    model = sb3.TD3("MlpPolicy", env, seed=0, policy_kwargs={"net_arch": [16, 16]})
    assert model.observation_space.shape == (4 * k,)
    # Observation statistics of some steps, then frozen, so that the settings hold them.
    env.reset()
    for _ in range(50):
        env.step(np.random.default_rng(0).uniform(-1, 1, size=(n, 1)))
    env.training = False
    args = argparse.Namespace(algo="td3", env="KrangBalance-v0", residual=None, residual_scale=5.0)
    settings = settings_of(args, env, params, {})
    assert settings.obs_mean is not None and len(settings.obs_mean) == 4 * k
    assert settings.observation_history == k and settings.family == f"TD3, history {k}"
    policy = LearnedPolicy(model, settings)

    stacked = env.reset()
    state, starts = None, np.ones(n, dtype=bool)
    ended = differs = 0
    for _ in range(steps):
        expected, _ = model.predict(stacked, deterministic=True)
        # The envs' latest observations: the newest step of VecNormalize's raw stack.
        raw = env.get_original_obs()[:, -4:]
        got, state = policy.predict(raw, state=state, episode_start=starts)
        np.testing.assert_allclose(got, 50.0 * np.asarray(expected), atol=50.0 * ACTOR_TOLERANCE)
        # The history is what the policy acts on: without it, the same observation gives
        # another current once the episode has run a few steps.
        alone, _ = policy.predict(raw)
        differs += int(np.count_nonzero(np.abs(alone - got) > 1e-3))
        stacked, _, dones, _ = env.step(expected)
        starts = dones
        ended += int(dones.sum())
    assert ended > n, "too few episodes ended: the reset of the history went untested"
    assert differs > steps, "the history changed no action"


def test_a_single_observation_and_a_wrong_state_are_handled_by_name(tmp_path):
    policy = load(_history_folder(tmp_path, 3, actor_steps=3))
    obs = np.array([0.01, 0.0, 0.0, 0.0], dtype=np.float32)
    action, state = policy.predict(obs)
    assert action.shape == (1,) and state.shape == (1, 12)
    # The second call shifts the first observation one step back.
    _, later = policy.predict(obs, state=state)
    np.testing.assert_array_equal(later[0, 4:8], state[0, 8:12])
    np.testing.assert_array_equal(later[0, :4], np.zeros(4, dtype=np.float32))
    with pytest.raises(ValueError, match=r"state must be the \(2, 12\) history"):
        policy.predict(np.zeros((2, 4)), state=state)
    with pytest.raises(ValueError, match="observation must have shape"):
        policy.predict(np.zeros((2, 5)))


def test_the_settings_carry_the_history_and_keep_the_old_files_as_they_are(tmp_path):
    plain = read_settings(shipped_model_path("td3"))
    assert plain.observation_history == 1 and "observation_history" not in plain.to_json()
    folder = _history_folder(tmp_path, 8)
    settings = read_settings(folder)
    assert settings.observation_history == 8 and settings.family == "TD3, history 8"
    assert Settings.from_json(settings.to_json(), "round trip") == settings
    assert dataclasses.replace(settings, observation_history=1).family == "TD3"
    # Statistics for one observation do not normalise a history of eight.
    short = {**settings.to_json(), "observation_normalization": plain.to_json()["observation_normalization"]}
    with pytest.raises(ModelError, match=r"must hold 32 values each \(4 per observation\)"):
        Settings.from_json(short, "short")


@pytest.mark.parametrize("history", [0, MAX_OBSERVATION_HISTORY + 1, True, 2.0, "8", None])
def test_a_bad_history_is_refused_by_name(tmp_path, history):
    with pytest.raises(ModelError, match=r"observation_history must be an integer in \[1, 64\]"):
        read_settings(_history_folder(tmp_path, history))


def test_a_history_needs_an_sb3_model_deciding_every_period(tmp_path):
    document = read_settings(shipped_model_path("td3")).to_json()
    held = {**document, "env_id": "KrangBalance20ms-v0", "action_repeat": 10, "observation_history": 2}
    with pytest.raises(ModelError, match="observation_history 2 needs a model deciding every period, not every 10"):
        Settings.from_json(held, "held")
    rllib = {**document, "library": "rllib", "observation_history": 2}
    with pytest.raises(ModelError, match="observation_history 2 is for SB3 models only"):
        Settings.from_json(rllib, "rllib")


def test_an_actor_for_another_history_is_refused(tmp_path):
    # The shipped actor reads 4 observations; settings that promise 3 steps of 4 do not fit it.
    with pytest.raises(ModelError, match="do not follow 12 inputs"):
        load(_history_folder(tmp_path, 3))
    with pytest.raises(ModelError, match="do not follow 8 inputs"):
        NumpyActor.read(shipped_model_path("td3") / "actor.npz", observation_history=2)


def test_training_with_frame_stack_writes_a_folder_that_loads_with_its_history(tmp_path):
    pytest.importorskip("stable_baselines3")
    from krang_env.training.sb3 import main

    out = tmp_path / "run"
    argv = ["--algo", "td3", "-n", "400", "--n-envs", "2", "--eval-episodes", "1", "--no-progress", "--out", str(out)]
    main([*argv, "--hyperparams", "frame_stack:3", "learning_starts:100"], HYPERPARAMS)
    policy = load(out)
    assert isinstance(policy, LearnedPolicy) and policy.settings.observation_history == 3
    assert policy.settings.training["hyperparams"]["frame_stack"] == 3
    actions, state = policy.predict(np.zeros((5, 4)))
    assert actions.shape == (5, 1) and state.shape == (5, 12)
    assert json.loads((out / "eval.json").read_text())["episodes"] == 1


@pytest.mark.parametrize("value", [0, 65, 2.5, True])
def test_a_bad_frame_stack_is_one_line_before_training(tmp_path, value):
    pytest.importorskip("stable_baselines3")
    from krang_env.training.sb3 import main

    with pytest.raises(SystemExit, match=r"frame_stack must be an integer in \[1, 64\]"):
        main(["--algo", "td3", "--hyperparams", f"frame_stack:{value}", "--out", str(tmp_path / "x")], HYPERPARAMS)
    assert not (tmp_path / "x").exists()
