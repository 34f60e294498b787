"""One env (a slot) of a native :class:`krang_env._core.Batch` as the Python envs see it: its
info dict and its frame. :class:`KrangBalanceEnv`, :class:`KrangBalanceVectorEnv` and the SB3
``KrangVecEnv`` share these."""

from __future__ import annotations

from typing import Any

import numpy as np

from krang_env._core import Batch
from krang_env.envs.rendering import render_frame

__all__ = ["slot_frame", "slot_info"]


def slot_info(arrays: tuple[Any, Any, Any, Any, Any], index: int) -> dict[str, Any]:
    """Env ``index``'s info from the native ``(state, current, force, time, diverged)`` arrays:
    the true ``state`` (float64 (4,), a copy), the applied ``current`` (A), the mean ``force``
    over the step (N), the ``time`` since its episode began (s) and ``diverged`` (the episode
    ended because the physics diverged)."""
    state, current, force, time, diverged = arrays
    return {
        "state": state[index].copy(),
        "current": float(current[index]),
        "force": float(force[index]),
        "time": float(time[index]),
        "diverged": bool(diverged[index]),
    }


def slot_frame(batch: Batch, index: int) -> np.ndarray:
    """Env ``index``'s RGB frame, (H, W, 3) uint8: its true state, plant, force and time."""
    params, info = batch.params(index), batch.last_info(index)
    return render_frame(
        info["state"],
        wheel_radius=params.wheel_radius,
        com_height=params.com_height,
        force=info["force"],
        time=info["time"],
    )
