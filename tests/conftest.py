"""Shared test setup: any pygame window opened by a test is headless; ``train_script`` is
``baselines/train_sb3.py`` as a module (the script is not part of the package)."""

import importlib.util
import os
from pathlib import Path

import pytest

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")


@pytest.fixture(scope="session")
def train_script():
    """``baselines/train_sb3.py``, imported (it needs Stable-Baselines3 and PyYAML)."""
    pytest.importorskip("stable_baselines3")
    pytest.importorskip("yaml")
    path = Path(__file__).resolve().parent.parent / "baselines" / "train_sb3.py"
    spec = importlib.util.spec_from_file_location("train_sb3", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
