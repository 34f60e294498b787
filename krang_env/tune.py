"""Deprecated alias of :mod:`krang_env.control.tune`.

The package is laid out in layers; import from there instead. This module will be removed.
"""

from typing import Any

from krang_env import _moved

_moved.warn(__name__, "krang_env.control.tune")


def __getattr__(name: str) -> Any:
    return _moved.forward(__name__, "krang_env.control.tune", name, {"main": "krang_env.control.tune_cli"})
