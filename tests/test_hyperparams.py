"""The zoo hyperparameter files of baselines/hyperparams: readable as rl-baselines3-zoo reads
them, with keys the SB3 algorithms and the env accept."""

from __future__ import annotations

import inspect
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import pytest

import krang_env  # noqa: F401  (registers the ids)

sb3 = pytest.importorskip("stable_baselines3")
yaml = pytest.importorskip("yaml")

from krang_env.training import hyperparams as train  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
FILES = sorted((ROOT / "baselines" / "hyperparams").glob("*.yml"))


def test_one_file_per_algorithm():
    assert [f.stem for f in FILES] == ["ppo", "sac", "td3"]


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_entries_are_valid_for_the_algorithm_and_the_env(path):
    table = yaml.safe_load(path.read_text())
    assert {"KrangBalance-v0", "KrangBalance20ms-v0"} <= set(table) <= set(krang_env.envs.registration.VARIANTS)
    algorithm = getattr(sb3, path.stem.upper())
    accepted = set(inspect.signature(algorithm.__init__).parameters)
    for env_id in table:
        params = train.read_hyperparams(path, env_id)
        for key in set(params) - set(train.RUN_KEYS):
            assert key in accepted, f"{path.name}: {env_id}: {key} is not an argument of {algorithm.__name__}"
        assert isinstance(train.read_literal(params["policy_kwargs"], "policy_kwargs"), dict)
        assert train.read_literal(params["normalize"], "normalize")["norm_obs"] is True
        train.check_wrappers(params["env_wrapper"], path)
        env = gym.make(env_id, **params["env_kwargs"])  # every env keyword is a task argument
        env.close()
        assert params["n_envs"] >= 1 and float(params["n_timesteps"]) > 0


def test_unknown_entry_and_bad_wrapper_are_one_line_errors(tmp_path):
    with pytest.raises(SystemExit, match="has no entry for KrangBalanceBiased-v0"):
        train.read_hyperparams(FILES[0], "KrangBalanceBiased-v0")
    with pytest.raises(SystemExit, match="env_wrapper must be"):
        train.check_wrappers(["gymnasium.wrappers.ClipAction"], FILES[0])
    with pytest.raises(ValueError, match="policy_kwargs: cannot read"):
        train.read_literal("__import__('os')", "policy_kwargs")


def test_command_line_overrides_read_yaml_values():
    assert train.overrides(["use_sde:False", "gamma:0.99", "env_kwargs:{}"]) == {
        "use_sde": False,
        "gamma": 0.99,
        "env_kwargs": {},
    }
    with pytest.raises(SystemExit, match="KEY:VALUE"):
        train.overrides(["gamma=0.99"])


def test_zoo_strings_are_read_as_literals_and_nothing_else_runs():
    assert train.read_literal("dict(log_std_init=-1.0, net_arch=dict(pi=[64, 64], vf=(8,)))", "k") == {
        "log_std_init": -1.0,
        "net_arch": {"pi": [64, 64], "vf": (8,)},
    }
    assert train.read_literal("{'norm_obs': True, 'norm_reward': None}", "k") == {"norm_obs": True, "norm_reward": None}
    assert train.read_literal(0.5, "k") == 0.5  # YAML already gave a value
    # The zoo's eval would run each of these; here each is refused by the key's name.
    for text in (
        "().__class__.__bases__[0].__subclasses__()",
        "dict(**{'a': 1})",
        "[x for x in range(3)]",
        "open('/etc/passwd')",
        "dict([('a', 1)])",
        "-'a'",
    ):
        with pytest.raises(ValueError, match=r"^net: cannot read"):
            train.read_literal(text, "net")


def test_the_script_runs_the_packages_trainer_on_its_own_files():
    # The script finds the checkout's own package, as the tests do (not another installed copy).
    path = os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p)
    done = subprocess.run(
        [sys.executable, str(ROOT / "baselines" / "train_sb3.py"), "--help"],
        capture_output=True,
        text=True,
        check=True,
        env={**os.environ, "PYTHONPATH": path},
    )
    assert done.stdout.startswith("usage: train_sb3.py")
    assert "<algo>.yml of the trainer's hyperparameter folder" in " ".join(done.stdout.split())
