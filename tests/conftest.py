"""Shared test setup: any pygame window opened by a test is headless, and the slow tests are
marked."""

import os
from pathlib import Path

import pytest

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")


#: The tests `make fast` leaves out (tests/slow_tests.txt says how they were chosen).
SLOW = {
    line.strip()
    for line in (Path(__file__).parent / "slow_tests.txt").read_text(encoding="utf-8").splitlines()
    if line.strip() and not line.startswith("#")
}


def pytest_collection_modifyitems(config, items):
    for item in items:
        name = f"{Path(str(item.fspath)).name}::{item.originalname}"
        if name in SLOW or f"{Path(str(item.fspath)).name}::*" in SLOW:
            item.add_marker(pytest.mark.slow)
