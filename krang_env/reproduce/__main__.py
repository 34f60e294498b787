"""Deprecated: ``python -m krang_env.reproduce`` is ``python -m krang_env.studies.reproduce``."""

import runpy

from krang_env import _moved

_moved.warn("krang_env.reproduce", "krang_env.studies.reproduce")
runpy.run_module("krang_env.studies.reproduce", run_name="__main__", alter_sys=True)
