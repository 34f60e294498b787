"""The zoo hyperparameter files of baselines/hyperparams: readable as rl-baselines3-zoo reads
them, with keys the SB3 algorithms and the env accept."""

from __future__ import annotations

import inspect
from pathlib import Path

import gymnasium as gym
import pytest

import krang_env  # noqa: F401  (registers the ids)

sb3 = pytest.importorskip("stable_baselines3")
yaml = pytest.importorskip("yaml")

ROOT = Path(__file__).resolve().parent.parent
FILES = sorted((ROOT / "baselines" / "hyperparams").glob("*.yml"))


def test_one_file_per_algorithm():
    assert [f.stem for f in FILES] == ["ppo", "sac", "td3"]


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_entries_are_valid_for_the_algorithm_and_the_env(path, train_script):
    train = train_script
    table = yaml.safe_load(path.read_text())
    assert {"KrangBalance-v0", "KrangBalance20ms-v0"} <= set(table) <= set(krang_env.envs.registration.VARIANTS)
    algorithm = getattr(sb3, path.stem.upper())
    accepted = set(inspect.signature(algorithm.__init__).parameters)
    for env_id in table:
        params = train.read_hyperparams(path, env_id)
        for key in set(params) - set(train._RUN_KEYS):
            assert key in accepted, f"{path.name}: {env_id}: {key} is not an argument of {algorithm.__name__}"
        assert isinstance(train._literal(params["policy_kwargs"], "policy_kwargs"), dict)
        assert train._literal(params["normalize"], "normalize")["norm_obs"] is True
        train._check_wrappers(params["env_wrapper"], path)
        env = gym.make(env_id, **params["env_kwargs"])  # every env keyword is a task argument
        env.close()
        assert params["n_envs"] >= 1 and float(params["n_timesteps"]) > 0


def test_unknown_entry_and_bad_wrapper_are_one_line_errors(tmp_path, train_script):
    train = train_script
    with pytest.raises(SystemExit, match="has no entry for KrangBalanceBiased-v0"):
        train.read_hyperparams(FILES[0], "KrangBalanceBiased-v0")
    with pytest.raises(SystemExit, match="env_wrapper must be"):
        train._check_wrappers(["gymnasium.wrappers.ClipAction"], FILES[0])
    with pytest.raises(ValueError, match="policy_kwargs: cannot read"):
        train._literal("__import__('os')", "policy_kwargs")


def test_command_line_overrides_read_yaml_values(train_script):
    train = train_script
    assert train.overrides(["use_sde:False", "gamma:0.99", "env_kwargs:{}"]) == {
        "use_sde": False,
        "gamma": 0.99,
        "env_kwargs": {},
    }
    with pytest.raises(SystemExit, match="KEY:VALUE"):
        train.overrides(["gamma=0.99"])
