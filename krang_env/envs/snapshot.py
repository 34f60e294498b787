"""Snapshots of the Python envs for ``get_state`` / ``set_state``: the native batch's own
versioned snapshot (plant, state, clock, kick, native random stream) plus what the Python
side keeps (its ``np_random`` and its reset bookkeeping), in one dict that pickles.

A snapshot is checked whole before anything changes: a corrupt, foreign or newer one, or one
of another task (its ``"task"`` fingerprint: another control period, current limit, plant or
any other task argument), is a ``ValueError`` and leaves the env as it was, with no side
effect anywhere (NumPy's global generator included).
"""

from __future__ import annotations

import hashlib
from typing import Any, Optional

import numpy as np

from krang_env._core import Batch, TaskConfig

__all__ = [
    "SNAPSHOT_FORMAT",
    "SNAPSHOT_VERSION",
    "check_snapshot",
    "np_random_state",
    "restore_np_random",
    "snapshot",
    "task_fingerprint",
]

#: What a snapshot says it is.
SNAPSHOT_FORMAT = "krang_env.env_state"

#: The version of the dict's layout (the native part carries its own). 2: with the task's
#: fingerprint.
SNAPSHOT_VERSION = 2

#: The bit generators a snapshot's ``np_random`` may name: NumPy's own. Any other name (a
#: function of ``np.random`` such as ``seed``) is refused before it is called.
_BIT_GENERATORS = frozenset({"PCG64", "PCG64DXSM", "MT19937", "Philox", "SFC64"})


def task_fingerprint(config: TaskConfig) -> str:
    """A short digest of every task argument of ``config`` (its ``repr`` lists them all, floats
    exactly): two tasks share it only when they are the same task."""
    return hashlib.sha256(repr(config).encode("utf-8")).hexdigest()[:16]


def np_random_state(env: Any) -> Optional[dict[str, Any]]:
    """The state of ``env``'s ``np_random`` (with its seed), or ``None`` if it has none yet."""
    rng = env._np_random
    if rng is None:
        return None
    return {"bit_generator": rng.bit_generator.state, "seed": env._np_random_seed}


def _rebuild_np_random(state: Optional[dict[str, Any]]) -> Optional[np.random.Generator]:
    if state is None:
        return None
    try:
        name = state["bit_generator"]["bit_generator"]
        if name not in _BIT_GENERATORS:
            raise ValueError(f"unknown bit generator {name!r}")
        bit_generator = getattr(np.random, name)()
        bit_generator.state = state["bit_generator"]
    except (KeyError, TypeError, AttributeError, ValueError) as error:
        raise ValueError(f"state['np_random'] is not the state of a NumPy generator ({error!r})") from None
    return np.random.Generator(bit_generator)


def restore_np_random(env: Any, state: Optional[dict[str, Any]]) -> None:
    """Puts ``env``'s ``np_random`` where :func:`np_random_state` read it."""
    env._np_random = _rebuild_np_random(state)
    env._np_random_seed = None if state is None else state["seed"]


def snapshot(kind: str, batch: Batch, *, np_random: Optional[dict[str, Any]], **flags: Any) -> dict[str, Any]:
    """The snapshot of an env of class ``kind`` over ``batch``: the task's fingerprint, the
    native batch's bytes and the env's ``np_random`` state and bookkeeping ``flags``."""
    return {
        "format": SNAPSHOT_FORMAT,
        "version": SNAPSHOT_VERSION,
        "kind": kind,
        "task": task_fingerprint(batch.config),
        "native": batch.get_state(),
        "np_random": np_random,
        **flags,
    }


def check_snapshot(kind: str, state: Any, batch: Batch, **flag_shapes: Optional[int]) -> dict[str, Any]:
    """Checks a snapshot of an env of class ``kind`` whole, then restores its native part into
    ``batch``; returns its bookkeeping flags. ``flag_shapes`` names each flag: ``None`` for a
    bool, ``n`` for a list of n bools. Nothing changes when it raises.

    Raises:
        ValueError: not such a snapshot (the message says what is wrong).
    """
    if not isinstance(state, dict) or state.get("format") != SNAPSHOT_FORMAT:
        raise ValueError(f"state must be a snapshot from {kind}.get_state(), got {type(state).__name__}")
    if state.get("version") != SNAPSHOT_VERSION:
        raise ValueError(
            f"state has snapshot version {state.get('version')!r}; this krang_env reads {SNAPSHOT_VERSION}"
        )
    if state.get("kind") != kind:
        raise ValueError(f"state is a snapshot of a {state.get('kind')!r}, not of a {kind}")
    if state.get("task") != task_fingerprint(batch.config):
        raise ValueError(
            f"state is a snapshot of another task (fingerprint {state.get('task')!r}, this env's "
            f"{task_fingerprint(batch.config)!r}): restore it into an env made with the same task arguments"
        )
    flags: dict[str, Any] = {}
    for name, length in flag_shapes.items():
        value = state.get(name)
        if length is None:
            ok = isinstance(value, bool)
        else:
            ok = isinstance(value, list) and len(value) == length and all(isinstance(v, bool) for v in value)
        if not ok:
            shape = "a bool" if length is None else f"a list of {length} bools"
            raise ValueError(f"state[{name!r}] must be {shape}, got {value!r}")
        flags[name] = value
    _rebuild_np_random(state.get("np_random"))
    native = state.get("native")
    if not isinstance(native, bytes):
        raise ValueError(f"state['native'] must be the native snapshot (bytes), got {type(native).__name__}")
    batch.set_state(native)
    return flags
