"""Model folders are a trust boundary: loading, evaluating and comparing through the default
paths reads JSON and arrays only, never a pickle; pickles load only when asked to."""

from __future__ import annotations

import base64
import json
import pickle
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from krang_env.evaluation import cli as evaluate_cli
from krang_env.evaluation import evaluate, make_policy
from krang_env.learned import (
    ACTOR_FILE,
    MODEL_FILE,
    SETTINGS_FILE,
    SHIPPED_MODELS,
    ModelError,
    load,
    shipped_model_path,
)
from krang_env.learned.residual import ResidualPolicy
from krang_env.studies.comparison.cli import main as compare_cli

ROOT = Path(__file__).resolve().parent.parent


class Payload:
    """A pickle that creates ``marker`` when unpickled: what a crafted model file would do."""

    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def planted_folder(tmp_path: Path, marker: Path, with_actor: bool = True) -> Path:
    """A copy of the shipped PPO with the payload in every place a pickle could hide: every
    serialised entry of ``model.zip``'s ``data``, its ``.pth`` members, ``vecnormalize.pkl``,
    and stray ``.pkl``/``.pth`` files beside them (also in an RLlib-style checkpoint folder)."""
    folder = tmp_path / ("planted" if with_actor else "planted_no_actor")
    folder.mkdir()
    source = shipped_model_path("ppo")
    shutil.copy(source / SETTINGS_FILE, folder / SETTINGS_FILE)
    if with_actor:
        shutil.copy(source / ACTOR_FILE, folder / ACTOR_FILE)
    bomb = pickle.dumps(Payload(marker))
    with zipfile.ZipFile(source / MODEL_FILE) as original, zipfile.ZipFile(folder / MODEL_FILE, "w") as planted:
        for item in original.namelist():
            content = original.read(item)
            if item == "data":
                data = json.loads(content)
                for value in data.values():
                    if isinstance(value, dict) and ":serialized:" in value:
                        value[":serialized:"] = base64.b64encode(bomb).decode()
                content = json.dumps(data).encode()
            elif item.endswith(".pth"):
                content = bomb
            planted.writestr(item, content)
    for name in ("vecnormalize.pkl", "extra.pkl", "weights.pth", "checkpoint/state.pkl"):
        (folder / name).parent.mkdir(exist_ok=True)
        (folder / name).write_bytes(bomb)
    return folder


def test_the_payload_is_live(tmp_path):
    """The planted pickles do run when unpickled (so the tests below could fail)."""
    marker = tmp_path / "ran"
    pickle.loads(pickle.dumps(Payload(marker)))
    assert marker.exists()


def test_default_paths_never_unpickle(tmp_path, capsys):
    marker = tmp_path / "ran"
    folder = planted_folder(tmp_path, marker)
    policy = load(folder)
    assert policy.model is None
    for spec in (folder, folder / MODEL_FILE, folder / SETTINGS_FILE):
        make_policy(spec)
    evaluate(str(folder), ["nominal"], episodes=1)
    assert evaluate_cli(["--policy", str(folder), "--scenarios", "nominal", "--episodes", "1"]) == 0
    out = tmp_path / "out"
    status = compare_cli(
        ["--models", str(folder), "--scenarios", "nominal", "--episodes", "1", "--no-robustness", "--no-plots"]
        + ["--out", str(out)]
    )
    assert status == 0
    # The pickles themselves, named directly, are refused without trust_pickle.
    bare = tmp_path / "bare"
    bare.mkdir()
    shutil.copy(folder / MODEL_FILE, bare / MODEL_FILE)
    shutil.copy(folder / "vecnormalize.pkl", bare / "vecnormalize.pkl")
    with pytest.raises(ValueError, match="trust_pickle"):
        make_policy(bare / MODEL_FILE)
    (folder / "checkpoint" / "rllib_checkpoint.json").write_text("{}")
    with pytest.raises(ValueError, match="trust_pickle"):
        make_policy(folder / "checkpoint")
    assert evaluate_cli(["--policy", str(bare / MODEL_FILE), "--scenarios", "nominal"]) == 2
    assert "--trust-pickle" in capsys.readouterr().err
    assert not marker.exists()


def test_a_folder_without_actor_needs_trust_pickle(tmp_path):
    marker = tmp_path / "ran"
    folder = planted_folder(tmp_path, marker, with_actor=False)
    with pytest.raises(ModelError, match=r"no actor\.npz.*runs code.*trust_pickle=True"):
        load(folder)
    assert compare_cli(["--models", str(folder), "--scenarios", "nominal", "--out", str(tmp_path / "o")]) == 2
    assert not marker.exists()
    pytest.importorskip("stable_baselines3")
    # Asked to, SB3 unpickles the model, and the payload runs: it is code.
    with pytest.raises(ModelError):
        load(folder, trust_pickle=True)
    assert marker.exists()


def test_loading_and_evaluating_shipped_models_needs_no_torch_and_no_pickle():
    """In a fresh interpreter with pickle's loaders disabled: every shipped model loads and
    balances, and neither torch nor Stable-Baselines3 is imported."""
    script = """
import pickle, sys
def refuse(*args, **kwargs):
    raise AssertionError("something was unpickled")
pickle.load = pickle.loads = refuse
pickle.Unpickler = refuse
from krang_env.evaluation import evaluate
from krang_env.learned import SHIPPED_MODELS, load
for name in SHIPPED_MODELS:
    assert evaluate(load(name), ["nominal"], episodes=2).results[0].success_rate == 1.0
heavy = sorted(m for m in ("torch", "stable_baselines3", "ray", "cloudpickle") if m in sys.modules)
assert not heavy, heavy
print("ok")
"""
    done = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip() == "ok"


def test_every_committed_folder_has_its_actor():
    folders = [shipped_model_path(name) for name in SHIPPED_MODELS]
    folders += sorted(p.parent for p in (ROOT / "baselines" / "models").glob(f"*/{SETTINGS_FILE}"))
    assert len(folders) == len(SHIPPED_MODELS) + 69
    for folder in folders:
        policy = load(folder)
        # A residual is its reference plus a learned correction: the correction is the actor.
        learned = policy.correction if isinstance(policy, ResidualPolicy) else policy
        assert learned.model is None and learned._actor is not None, folder
        action, _ = learned.predict(np.zeros((1, 4)), episode_start=np.ones(1, dtype=bool))
        assert np.all(np.abs(action) <= learned.settings.action_scale)


def _local_folder(cwd: Path, name: str) -> Path:
    """A folder ``name`` in ``cwd`` holding another algorithm's balancer (the shipped SAC)."""
    folder = cwd / name
    shutil.copytree(shipped_model_path("sac"), folder)
    return folder


@pytest.mark.parametrize("name", ["ppo", "PPO", "Ppo"])
def test_a_shipped_name_always_means_the_shipped_model(tmp_path, monkeypatch, name):
    monkeypatch.chdir(tmp_path)
    _local_folder(tmp_path, name)
    with pytest.warns(UserWarning) as record:
        policy = load(name)
    assert policy.settings.algo == "ppo" and policy.name == "PPO"
    assert len(record) == 1
    message = str(record[0].message)
    assert "\n" not in message and f"./{name}" in message and "shipped" in message
    # Given as a path, the local folder loads.
    for spec in (f"./{name}", str(tmp_path / name), f"{name}/", Path(name)):
        assert load(spec).settings.algo == "sac", spec


def test_shipped_names_ignore_case_consistently():
    from krang_env.learned import balancer_folder

    for name in SHIPPED_MODELS:
        for spelling in (name, name.upper(), name.capitalize()):
            assert balancer_folder(spelling) == shipped_model_path(name) == shipped_model_path(spelling)
            assert load(spelling).settings == load(name).settings


def test_a_stray_file_of_a_shipped_name_is_ignored_with_one_warning(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "td3").write_text("not a model")
    with pytest.warns(UserWarning, match=r"local file 'td3' is ignored"):
        assert load("td3").settings.algo == "td3"
    with pytest.raises(ModelError, match="neither a shipped model"):
        load("./td3")


#: How tables call the shipped residual balancer: its algorithm, reference and training task.
RESIDUAL_FAMILY = "SAC + LQR (tuned) [KrangBalanceRobust-v0]"


def test_the_default_comparison_ignores_local_folders_of_shipped_names(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    for name in SHIPPED_MODELS:
        _local_folder(tmp_path, name)
    with pytest.warns(UserWarning, match="is ignored"):
        status = compare_cli(["--scenarios", "nominal", "--episodes", "1", "--no-robustness", "--no-plots"])
    assert status == 0
    captured = capsys.readouterr()
    assert f"| PPO | SAC | TD3 | {RESIDUAL_FAMILY} |" in captured.out
    from krang_env.studies.comparison.runner import learned_controllers

    with pytest.warns(UserWarning):
        families = [c.family for c in learned_controllers(SHIPPED_MODELS)]
    assert families == ["PPO", "SAC", "TD3", RESIDUAL_FAMILY]


def test_the_command_line_warns_in_one_line(tmp_path, monkeypatch, capsys):
    from krang_env.cli import main

    monkeypatch.chdir(tmp_path)
    _local_folder(tmp_path, "sac")
    assert main(["evaluate", "--policy", "sac", "--scenarios", "nominal", "--episodes", "1"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("krang-env: warning: ") and "./sac" in err[0]
