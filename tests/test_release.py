"""The release: ``maturin build`` makes one abi3 wheel that installs into a fresh virtualenv and
runs there with no Rust toolchain on ``PATH``; ``maturin sdist`` holds what a source build needs.

The wheel is built with the repository's Cargo target folder, so a checkout that has built the
extension before rebuilds little. The installed copy is run from outside the checkout, so that
Python imports it and not the source folder ``krang_env/``.
"""

import json
import math
import os
import re
import shutil
import subprocess
import sys
import tarfile
import textwrap
import zipfile
from pathlib import Path

import gymnasium as gym
import pytest

from krang_env.control.policies import LQRPolicy

ROOT = Path(__file__).resolve().parent.parent

# What the fresh install runs: the registered env, one LQR episode, the shipped PPO balancer.
SCRIPT = textwrap.dedent(
    """
    import json

    import gymnasium as gym
    import numpy as np

    import krang_env
    from krang_env.control.policies import LQRPolicy; from krang_env.learned import load

    env = gym.make("KrangBalance-v0")
    obs, _ = env.reset(seed=0)
    first = env.step(np.zeros(1, dtype=np.float32))
    policy = LQRPolicy()
    obs, _ = env.reset(seed=0)
    steps, total = 0, 0.0
    while True:
        action, _ = policy.predict(obs, deterministic=True)
        obs, reward, terminated, truncated, _ = env.step(action)
        steps, total = steps + 1, total + float(reward)
        if terminated or truncated:
            break
    ppo = load("ppo")
    currents, _ = ppo.predict(np.zeros((3, 4), dtype=np.float32), deterministic=True)
    env.close()
    print(json.dumps({
        "file": krang_env.__file__,
        "first_obs": [float(v) for v in first[0]],
        "steps": steps,
        "return": total,
        "terminated": bool(terminated),
        "ppo": [float(v) for v in np.ravel(currents)],
    }))
    """
)


def _maturin() -> str:
    """The virtualenv's maturin, else the one on PATH; the test is skipped without either."""
    beside = Path(sys.executable).with_name("maturin")
    found = str(beside) if beside.exists() else shutil.which("maturin")
    if found is None:
        pytest.skip("maturin is not installed: it builds the wheel and the sdist (pip install maturin)")
    return found


def _lqr_episode() -> tuple[int, float, bool]:
    """The script's LQR episode in this process, with the checkout's build."""
    env = gym.make("KrangBalance-v0")
    obs, _ = env.reset(seed=0)
    policy = LQRPolicy()
    steps, total = 0, 0.0
    while True:
        action, _ = policy.predict(obs, deterministic=True)
        obs, reward, terminated, truncated, _ = env.step(action)
        steps, total = steps + 1, total + float(reward)
        if terminated or truncated:
            env.close()
            return steps, total, bool(terminated)


def _run(args: list, **kwargs) -> subprocess.CompletedProcess:
    result = subprocess.run(args, capture_output=True, text=True, **kwargs)
    assert result.returncode == 0, f"{args[:3]} failed:\n{result.stdout[-3000:]}\n{result.stderr[-3000:]}"
    return result


def _tracked_package_files() -> list[str]:
    """The package's files as git tracks them (the folder's files without git)."""
    try:
        out = subprocess.run(
            ["git", "ls-files", "krang_env"], cwd=ROOT, capture_output=True, text=True, check=True
        ).stdout
        return [line for line in out.splitlines() if line]
    except (OSError, subprocess.CalledProcessError):
        return [
            p.relative_to(ROOT).as_posix()
            for p in (ROOT / "krang_env").rglob("*")
            if p.is_file() and "__pycache__" not in p.parts and not p.name.startswith("_core.")
        ]


def test_the_wheel_installs_and_runs_without_rust_and_the_sdist_builds(tmp_path):
    maturin = _maturin()
    dist = tmp_path / "dist"
    _run([maturin, "build", "--release", "--interpreter", sys.executable, "--out", str(dist)], cwd=ROOT)
    wheels = list(dist.glob("*.whl"))
    assert len(wheels) == 1, wheels
    wheel = wheels[0]
    assert "-abi3-" in wheel.name, wheel.name

    # Everything the package tracks ships, the models and tuned gains among them, and the core.
    with zipfile.ZipFile(wheel) as archive:
        names = set(archive.namelist())
    missing = [f for f in _tracked_package_files() if f not in names]
    assert not missing, f"the wheel lacks {missing}"
    assert "krang_env/models/ppo/actor.npz" in names and "krang_env/control/tuned_gains.json" in names
    assert "krang_env/_core.abi3.so" in names

    # The README states the wheel's size; it must still be about right.
    size_mb = wheel.stat().st_size / 1e6
    stated = re.search(r"The wheel is about ([0-9.]+) MB", (ROOT / "README.md").read_text())
    assert stated is not None, "the README's install section states no wheel size"
    assert abs(float(stated.group(1)) - size_mb) <= max(0.3, 0.2 * size_mb), (stated.group(0), size_mb)

    # A fresh virtualenv and a PATH with no Rust toolchain (nor the test's virtualenv) on it.
    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", str(venv)])
    path = os.pathsep.join([str(venv / "bin"), "/usr/bin", "/bin"])
    assert shutil.which("cargo", path=path) is None and shutil.which("rustc", path=path) is None
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    env.update(PATH=path, VIRTUAL_ENV=str(venv))
    python = str(venv / "bin" / "python")
    _run([python, "-m", "pip", "install", "-q", "--disable-pip-version-check", str(wheel)], env=env, cwd=tmp_path)
    script = tmp_path / "smoke.py"
    script.write_text(SCRIPT)
    report = json.loads(_run([python, str(script)], env=env, cwd=tmp_path).stdout.strip().splitlines()[-1])

    assert Path(report["file"]).resolve().is_relative_to((venv / "lib").resolve()), report["file"]
    assert len(report["first_obs"]) == 4 and all(math.isfinite(v) for v in report["first_obs"])
    # The installed wheel runs the episode the checkout's build runs, and the LQR stays up.
    steps, total, terminated = _lqr_episode()
    assert (report["steps"], report["terminated"]) == (steps, terminated)
    assert report["return"] == pytest.approx(total, rel=1e-9)
    assert not terminated and steps == gym.spec("KrangBalance-v0").max_episode_steps
    assert len(report["ppo"]) == 3 and all(math.isfinite(v) and abs(v) <= 50.0 for v in report["ppo"])

    # The sdist holds the crate, its lock file, the package and the project file.
    _run([maturin, "sdist", "--out", str(dist)], cwd=ROOT)
    sdists = list(dist.glob("*.tar.gz"))
    assert len(sdists) == 1, sdists
    with tarfile.open(sdists[0]) as archive:
        members = {name.split("/", 1)[1] for name in archive.getnames() if "/" in name}
    for needed in ("Cargo.toml", "Cargo.lock", "pyproject.toml", "src/lib.rs", "krang_env/__init__.py"):
        assert needed in members, f"the sdist lacks {needed}"
    assert not any(m.startswith("target/") for m in members)
    missing = [f for f in _tracked_package_files() if f not in members]
    assert not missing, f"the sdist lacks {missing}"
    print(f"wheel {wheel.name}: {size_mb:.2f} MB")
