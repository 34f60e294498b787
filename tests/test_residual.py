"""Residual balancers: the composed policy, the training wrapper, and the zero start."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from krang_env.control.policies import GainPolicy, LQRPolicy
from krang_env.learned.residual import ResidualPolicy, reference_policy


class _Constant:
    def __init__(self, value):
        self.value = value

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        n = np.asarray(observation).reshape(-1, 4).shape[0]
        return np.full((n, 1), self.value, np.float32), state


def test_a_zero_correction_is_the_reference_exactly():
    obs = np.random.default_rng(0).normal(scale=[0.2, 1.0, 2.0, 1.0], size=(64, 4)).astype(np.float32)
    lqr = LQRPolicy()
    residual = ResidualPolicy(_Constant(0.0), lqr)
    np.testing.assert_array_equal(residual.predict(obs)[0], lqr.predict(obs)[0])
    assert residual.predict(obs[0])[0].shape == (1,)


def test_the_sum_is_clipped_at_the_limit():
    obs = np.zeros((3, 4), np.float32)
    obs[:, 0] = [-1.0, 0.0, 1.0]  # the reference alone asks for ±225 A and 0
    u, _ = ResidualPolicy(_Constant(10.0), GainPolicy([100.0, 0.0, 0.0, 0.0], max_current=None)).predict(obs)
    np.testing.assert_allclose(u[:, 0], [50.0, 10.0, -50.0])


def test_references_by_name_and_bad_arguments():
    assert np.array_equal(reference_policy("lqr").gains, LQRPolicy().gains)
    assert reference_policy("tuned").predict(np.zeros((1, 4), np.float32))[0].shape == (1, 1)
    with pytest.raises(ValueError, match="reference"):
        reference_policy("pid")
    with pytest.raises(TypeError, match="correction"):
        ResidualPolicy(object(), LQRPolicy())
    with pytest.raises(ValueError, match="max_current"):
        ResidualPolicy(_Constant(0.0), LQRPolicy(), max_current=float("nan"))


def test_training_through_the_wrapper_starts_at_the_reference():
    """Zero actions through ResidualActions drive the native VecEnv exactly as the reference
    does on its own, bit for bit, resets included."""
    pytest.importorskip("stable_baselines3")
    from krang_env.integrations.sb3 import KrangVecEnv
    from krang_env.integrations.sb3.residual import ResidualActions

    n, steps = 4, 400
    lqr = LQRPolicy()
    # Kicks of 3 kN early and a low fall threshold, so that episodes end and autoreset.
    task = {"phi_limit": 0.055, "kick_start": (0.0, 0.2), "kick_magnitude": (3000.0, 3000.0)}
    wrapped = ResidualActions(KrangVecEnv(n, "KrangBalance-v0", seed=3, **task), lqr, scale=20.0)
    plain = KrangVecEnv(n, "KrangBalance-v0", seed=3, **task)
    obs_w, obs_p = wrapped.reset(), plain.reset()
    dones = 0
    for _ in range(steps):
        np.testing.assert_array_equal(obs_w, obs_p)
        action = lqr.predict(obs_p)[0]
        obs_w, r_w, d_w, _ = wrapped.step(np.zeros((n, 1), np.float32))
        obs_p, r_p, d_p, _ = plain.step(action)
        np.testing.assert_array_equal(r_w, r_p)
        np.testing.assert_array_equal(d_w, d_p)
        dones += int(d_p.sum())
    assert dones > 0, "no episode ended: the autoreset path went untested"
    # A full action adds the scale to the reference's current (clipped beyond 1).
    obs_w, obs_p = wrapped.reset(), plain.reset()
    wrapped.step(np.full((n, 1), 3.0, np.float32))
    plain.step(np.asarray(lqr.predict(obs_p)[0], np.float64) + 20.0)
    np.testing.assert_array_equal(wrapped.venv.batch.state(0), plain.batch.state(0))
    with pytest.raises(ValueError, match="scale"):
        ResidualActions(plain, lqr, scale=0.0)


@pytest.mark.parametrize("algo", ["PPO", "SAC", "TD3"])
def test_zero_last_layer_makes_the_deterministic_action_zero(algo):
    sb3 = pytest.importorskip("stable_baselines3")
    from krang_env.integrations.sb3 import KrangVecEnv
    from krang_env.integrations.sb3.residual import ResidualActions, zero_last_layer

    env = ResidualActions(KrangVecEnv(2, "KrangBalance-v0", seed=0), LQRPolicy(), scale=20.0)
    model = getattr(sb3, algo)("MlpPolicy", env, seed=0, device="cpu")
    obs = np.random.default_rng(1).normal(size=(16, 4)).astype(np.float32)
    assert np.any(model.predict(obs, deterministic=True)[0] != 0.0)
    zero_last_layer(model)
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], 0.0)
    if algo == "TD3":
        # The target actor starts where the actor does.
        with __import__("torch").no_grad():
            target = model.policy.actor_target(model.policy.obs_to_tensor(obs)[0])
        np.testing.assert_array_equal(target.numpy(), 0.0)


def _residual_folder(tmp_path, reference="lqr", scale=20.0):
    """A shipped model's files with settings that say it corrects ``reference``."""
    import json
    import shutil

    from krang_env.learned import shipped_model_path

    folder = tmp_path / "residual"
    shutil.copytree(shipped_model_path("sac"), folder)
    settings = json.loads((folder / "krang.json").read_text())
    settings.update(residual={"reference": reference}, action_scale=scale)
    (folder / "krang.json").write_text(json.dumps(settings))
    return folder


def test_a_residual_folder_loads_as_reference_plus_correction(tmp_path):
    from krang_env.learned import LearnedPolicy, NumpyActor, load, read_settings

    folder = _residual_folder(tmp_path)
    policy = load(folder)
    assert isinstance(policy, ResidualPolicy) and policy.settings.family == "SAC + LQR (Q = I)"
    settings = read_settings(folder)
    correction = LearnedPolicy(None, settings, actor=NumpyActor.read(folder / "actor.npz"))
    obs = np.random.default_rng(2).normal(scale=[0.05, 0.2, 0.5, 0.2], size=(32, 4)).astype(np.float32)
    expected = np.clip(
        LQRPolicy().predict(obs)[0].astype(np.float64) + correction.predict(obs)[0].astype(np.float64), -50, 50
    )
    np.testing.assert_array_equal(policy.predict(obs)[0], expected.astype(np.float32))
    # The settings say what it stands on, and a round trip keeps it.
    assert settings.to_json()["residual"] == {"reference": "lqr"}
    # A run trained with the smoothness term is a family of its own: it must not pool with
    # the plain residual's seeds.
    smoothed = dataclasses.replace(settings, training={**settings.training, "smoothness": 1.0})
    assert smoothed.family == "SAC + LQR (Q = I), smoothed"
    # ... and a run that charged the change's size is another.
    absolute = dataclasses.replace(smoothed, training={**smoothed.training, "smoothness_norm": "absolute"})
    assert absolute.family == "SAC + LQR (Q = I), smoothed (absolute)"
    assert dataclasses.replace(settings, training={**settings.training, "smoothness": 0.0}).family == settings.family


@pytest.mark.parametrize("residual", [{"reference": "pid"}, {"reference": "lqr", "scale": 3}, "lqr", []])
def test_a_bad_residual_setting_is_refused_by_name(tmp_path, residual):
    import json

    from krang_env.learned import ModelError, load

    folder = _residual_folder(tmp_path)
    settings = json.loads((folder / "krang.json").read_text())
    settings["residual"] = residual
    (folder / "krang.json").write_text(json.dumps(settings))
    with pytest.raises(ModelError, match="residual"):
        load(folder)
