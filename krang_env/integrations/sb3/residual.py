"""Training residual balancers with Stable-Baselines3 (see :mod:`krang_env.learned.residual`).

:class:`ResidualActions` sits on the native ``VecEnv`` in place of an action normaliser: the
agent acts in ``[-1, 1]``, and the env receives ``u_ref(obs) + scale * a`` A, ``u_ref`` the
reference on the raw observation the env returned last. :func:`zero_last_layer` sets the
actor's output layer to zero so that training starts at the reference (the correction is
``tanh(0) = 0`` for SAC and TD3, a mean of 0 for PPO).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

__all__ = ["ResidualActions", "zero_last_layer"]


class ResidualActions(VecEnvWrapper):
    """The agent's ``a`` in ``Box(-1, 1)`` becomes the current ``u_ref(obs) + scale * clip(a)``
    (A), which the env then clips to its limit.

    Args:
        venv: the native ``VecEnv`` (its observations raw, as the reference expects them).
        reference: a batched SB3-style policy returning currents in A.
        scale: the correction's authority, A: ``a = ±1`` adds ``±scale``.
    """

    def __init__(self, venv: VecEnv, reference: Any, scale: float):
        if not (isinstance(scale, (int, float)) and np.isfinite(scale) and scale > 0):
            raise ValueError(f"scale must be a finite number > 0 A, got {scale!r}")
        self.reference = reference
        self.scale = float(scale)
        self._obs: Any = None
        super().__init__(venv, action_space=spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32))

    def _reference(self) -> np.ndarray:
        if self._obs is None:
            raise RuntimeError("reset() the env before stepping it")
        base, _ = self.reference.predict(np.asarray(self._obs), deterministic=True)
        return np.asarray(base, dtype=np.float64).reshape(-1, 1)

    def step_async(self, actions: np.ndarray) -> None:
        a = np.clip(np.asarray(actions, dtype=np.float64).reshape(-1, 1), -1.0, 1.0)
        self.venv.step_async(self._reference() + self.scale * a)

    def reset(self):
        self._obs = self.venv.reset()
        return self._obs

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        # After an autoreset obs is the new episode's first observation: the next reference
        # current is for it, as it should be.
        self._obs = obs
        return obs, rewards, dones, infos


def zero_last_layer(model: Any) -> None:
    """Zeroes the weights and bias of the layer that produces the action mean of an SB3 PPO,
    SAC or TD3 model (and of TD3's target actor), so that its deterministic action is 0."""
    import torch
    from torch import nn

    def last_linear(module: nn.Module) -> nn.Linear:
        layers = [m for m in module.modules() if isinstance(m, nn.Linear)]
        if not layers:
            raise ValueError(f"no linear layer in {type(module).__name__}")
        return layers[-1]

    policy = model.policy
    if hasattr(policy, "action_net"):  # PPO: the Gaussian's mean
        targets = [policy.action_net]
    elif hasattr(policy, "actor") and hasattr(policy.actor, "mu"):  # SAC, TD3
        targets = [last_linear(policy.actor.mu)]
        if getattr(policy, "actor_target", None) is not None:
            targets.append(last_linear(policy.actor_target.mu))
    else:
        raise ValueError(f"cannot find the action layer of a {type(model).__name__}")
    with torch.no_grad():
        for layer in targets:
            layer.weight.zero_()
            layer.bias.zero_()
