"""A smoothness term for training: a penalty on how much the applied current changes.

Policies trained on the task's reward alone chatter: their command changes several times as
much per period as LQR's, which a real motor drive and gearbox would not forgive. CAPS
(Mysore et al., "Regularizing Action Policies for Smooth Control with Reinforcement
Learning", ICRA 2021) adds a temporal-smoothness term to the objective; :class:`SmoothCurrent`
adds it to the reward, on the quantity the benchmark's ``chatter`` measures:
the current the env applied, so that a residual policy is charged for the change of its
total command (reference plus correction), not of its correction alone.

The term is for training only: the task's reward, and every evaluation, are unchanged.
"""

from __future__ import annotations

import math

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

__all__ = ["NORMS", "SmoothCurrent"]


#: The norms of the change the term charges: ``"squared"``, ``(du / limit)**2``, weighs large
#: changes and leaves a chatter of a few hundredths of an ampere all but free; ``"absolute"``,
#: ``|du| / limit``, is CAPS's own (the Euclidean distance of successive actions, for one
#: action), and charges a small change in proportion.
NORMS = ("squared", "absolute")


class SmoothCurrent(VecEnvWrapper):
    """Subtracts ``weight * ((u_k - u_{k-1}) / current_limit)**2`` (``norm="squared"``) or
    ``weight * |u_k - u_{k-1}| / current_limit`` (``norm="absolute"``) from each step's reward,
    ``u_k`` the current the env applied at step ``k`` (``info["current"]``, A). An episode's
    first step has no previous current and is not charged, so that the large first command
    a tilted start needs costs nothing.

    Args:
        venv: a ``VecEnv`` whose infos carry ``"current"`` (the native :class:`KrangVecEnv`,
            or a wrapper on it that passes infos through).
        weight: the penalty for a change of the full limit in one step, in reward units
            (the task's reward is in [0, 1] per 2 ms period); 0 turns the term off.
        current_limit: the env's current limit, A (> 0).
        norm: one of :data:`NORMS`.
    """

    def __init__(self, venv: VecEnv, weight: float, current_limit: float, norm: str = "squared"):
        if norm not in NORMS:
            raise ValueError(f"norm must be one of {', '.join(NORMS)}, got {norm!r}")
        for name, value, low in (("weight", weight, 0.0), ("current_limit", current_limit, None)):
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise TypeError(f"{name} must be a number, got {type(value).__name__}")
            if not math.isfinite(value) or (value < 0.0 if low is not None else value <= 0.0):
                bound = ">= 0" if low is not None else "> 0 A"
                raise ValueError(f"{name} must be a finite number {bound}, got {value!r}")
        super().__init__(venv)
        self.weight = float(weight)
        self.current_limit = float(current_limit)
        self.norm = norm
        # NaN marks "no previous current in this episode".
        self._previous = np.full(self.num_envs, np.nan)

    def reset(self):
        self._previous[:] = np.nan
        return self.venv.reset()

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        current = np.array([info["current"] for info in infos], dtype=np.float64)
        change = np.where(np.isnan(self._previous), 0.0, current - self._previous)
        scaled = change / self.current_limit
        charge = scaled**2 if self.norm == "squared" else np.abs(scaled)
        rewards = np.asarray(rewards, dtype=np.float32) - (self.weight * charge).astype(np.float32)
        # An env that ended has already been reset: its next step starts a new episode.
        self._previous = np.where(dones, np.nan, current)
        return obs, rewards, dones, infos
