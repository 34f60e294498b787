"""Shared test setup: any pygame window opened by a test is headless."""

import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
