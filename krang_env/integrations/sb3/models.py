"""Stable-Baselines3 models as policies for :func:`krang_env.evaluation.evaluate`: loading a
saved model with its ``VecNormalize`` statistics, and feeding it what it was trained on.

A saved SB3 model (its ``data`` entry is decoded with cloudpickle) and a ``VecNormalize`` file
are pickles: **loading one runs code from it, so load them only from a source you trust**.
A trained balancer's folder loads without either through :func:`krang_env.learned.load`.

Importing this module imports the package :mod:`krang_env.integrations.sb3`, and so Stable-Baselines3;
:class:`NormalizedPolicy` itself needs nothing but NumPy.
"""

from __future__ import annotations

import math
import os
import pickle
from pathlib import Path
from typing import TYPE_CHECKING, Any, Optional, Union

import numpy as np
from numpy.typing import ArrayLike, NDArray

from krang_env._core import DEFAULT_MAX_CURRENT

if TYPE_CHECKING:
    from stable_baselines3.common.base_class import BaseAlgorithm

__all__ = ["NormalizedPolicy", "load_sb3_policy"]


class NormalizedPolicy:
    """A model trained on transformed observations and/or actions, fed raw observations and
    returning currents in A.

    * Observations (with ``obs_mean``/``obs_var``, as ``VecNormalize.normalize_obs``):
      ``clip((obs - obs_mean) / sqrt(obs_var + epsilon), -clip_obs, clip_obs)``, float32.
    * Actions (with ``action_low``/``action_high``, as Gymnasium's ``RescaleAction`` and the
      ``NormalizeActions`` wrapper of ``baselines/train_sb3.py``): the model acts in
      ``[-1, 1]``; ``a`` is clipped to it and mapped to ``low + (a + 1) / 2 * (high - low)``.

    Args:
        model: anything with SB3's ``predict``.
        obs_mean, obs_var: the running observation statistics, (4,)
            (``vecnormalize.obs_rms.mean`` and ``.var``); ``None``: observations pass as they
            are.
        clip_obs: the clip on normalised observations (``VecNormalize``'s default 10).
        epsilon: as ``VecNormalize``'s (default 1e-8).
        action_low, action_high: the env's action bounds, A (e.g. -50, 50); ``None``: actions
            pass as they are.
    """

    def __init__(
        self,
        model: Any,
        obs_mean: Optional[ArrayLike] = None,
        obs_var: Optional[ArrayLike] = None,
        clip_obs: float = 10.0,
        epsilon: float = 1e-8,
        action_low: Optional[float] = None,
        action_high: Optional[float] = None,
    ):
        self.model = model
        if (obs_mean is None) != (obs_var is None):
            raise ValueError("obs_mean and obs_var go together")
        self.obs_mean: Optional[NDArray[np.float64]] = None
        self.obs_var: Optional[NDArray[np.float64]] = None
        if obs_mean is not None and obs_var is not None:
            self.obs_mean = np.asarray(obs_mean, dtype=np.float64)
            self.obs_var = np.asarray(obs_var, dtype=np.float64)
            if self.obs_mean.shape != (4,) or self.obs_var.shape != (4,):
                raise ValueError(
                    f"obs_mean and obs_var must have shape (4,), got {self.obs_mean.shape} and {self.obs_var.shape}"
                )
        if (action_low is None) != (action_high is None):
            raise ValueError("action_low and action_high go together")
        self.action_low: Optional[float] = None
        self.action_high: Optional[float] = None
        if action_low is not None and action_high is not None:
            if not float(action_low) < float(action_high):
                raise ValueError(f"action_low must be < action_high, got {action_low} and {action_high}")
            self.action_low, self.action_high = float(action_low), float(action_high)
        self.clip_obs = float(clip_obs)
        self.epsilon = float(epsilon)

    @classmethod
    def from_vecnormalize(
        cls, model: Any, vecnormalize: Any, action_low: Optional[float] = None, action_high: Optional[float] = None
    ) -> NormalizedPolicy:
        """Wrap ``model`` with the observation statistics of a ``VecNormalize`` (the object,
        or the path of its pickle; none if it does not normalise observations) and optional
        action bounds. A path is unpickled, which runs code from the file: only for a file
        from a source you trust."""
        if isinstance(vecnormalize, (str, os.PathLike)):
            with open(vecnormalize, "rb") as f:
                vecnormalize = pickle.load(f)
        if not getattr(vecnormalize, "norm_obs", True):
            return cls(model, action_low=action_low, action_high=action_high)
        rms = vecnormalize.obs_rms
        return cls(
            model,
            rms.mean,
            rms.var,
            clip_obs=vecnormalize.clip_obs,
            epsilon=vecnormalize.epsilon,
            action_low=action_low,
            action_high=action_high,
        )

    def normalize(self, observation: ArrayLike) -> NDArray[np.float32]:
        """The observation as the model sees it."""
        obs = np.asarray(observation, dtype=np.float64)
        if self.obs_mean is None or self.obs_var is None:
            return obs.astype(np.float32)
        return np.clip(
            (obs - self.obs_mean) / np.sqrt(self.obs_var + self.epsilon), -self.clip_obs, self.clip_obs
        ).astype(np.float32)

    def predict(self, observation: ArrayLike, state: Any = None, episode_start: Any = None, deterministic: bool = True):
        actions, state = self.model.predict(
            self.normalize(observation), state=state, episode_start=episode_start, deterministic=deterministic
        )
        if self.action_low is not None and self.action_high is not None:
            a = np.clip(np.asarray(actions, dtype=np.float64), -1.0, 1.0)
            actions = (self.action_low + (a + 1.0) * 0.5 * (self.action_high - self.action_low)).astype(np.float32)
        return actions, state

    def __repr__(self) -> str:
        parts = [type(self.model).__name__]
        if self.obs_mean is not None:
            parts.append("normalized observations")
        if self.action_low is not None:
            parts.append(f"actions scaled to [{self.action_low:g}, {self.action_high:g}]")
        return f"NormalizedPolicy({', '.join(parts)})"


def _sb3_algorithm(path: Path, algo: Union[str, type[BaseAlgorithm], None]) -> type[BaseAlgorithm]:
    import stable_baselines3 as sb3

    if isinstance(algo, type):
        return algo
    if algo is not None:
        try:
            return getattr(sb3, str(algo).upper())
        except AttributeError:
            raise ValueError(f"unknown SB3 algorithm {algo!r}") from None
    from stable_baselines3.common.save_util import load_from_zip_file

    data, _, _ = load_from_zip_file(path, load_data=True, device="cpu")
    if data is None:
        raise ValueError(f"{path} holds no SB3 model data")
    policy_class = data.get("policy_class")
    module = getattr(policy_class, "__module__", "") or str(policy_class)
    for name in ("sac", "td3", "ddpg", "dqn", "ppo", "a2c"):
        if f".{name}." in module:
            return getattr(sb3, name.upper())
    # PPO and A2C share ActorCriticPolicy; only PPO saves a clip range.
    return sb3.PPO if "clip_range" in data else sb3.A2C


def _unit_box(space: Any) -> bool:
    low, high = getattr(space, "low", None), getattr(space, "high", None)
    return low is not None and high is not None and bool(np.all(low == -1.0) and np.all(high == 1.0))


def load_sb3_policy(
    path: Union[str, os.PathLike],
    vecnormalize: Union[str, os.PathLike, bool, None] = None,
    algo: Union[str, type[BaseAlgorithm], None] = None,
    action_bound: Union[float, str, None] = "auto",
    device: str = "cpu",
) -> Any:
    """Load a Stable-Baselines3 model for :func:`krang_env.evaluation.evaluate`.

    This unpickles the model and its ``VecNormalize`` file, **which runs code from them: load
    only files from a source you trust.** (:func:`krang_env.evaluation.make_policy` and
    ``krang-env evaluate`` come here only with ``trust_pickle=True`` / ``--trust-pickle``.)

    Args:
        path: the model's ``.zip`` (the suffix may be left out).
        vecnormalize: the ``VecNormalize`` pickle of the training run; ``None``: use
            ``vecnormalize.pkl`` beside the model if it exists; ``False``: none.
        algo: the algorithm (``"PPO"``, ``"SAC"``, a class, ...); ``None``: inferred from the
            saved policy class (SAC, TD3, DDPG, DQN; PPO vs A2C by the saved clip range).
        action_bound: the current, A, that an action of 1 stands for, for a model that acts in
            ``[-1, 1]`` (as ``baselines/train_sb3.py`` trains them): actions are scaled to
            ``±action_bound``. ``"auto"``: 50 A (the default task's Box) when the model's
            action space is ``Box(-1, 1)``, else no scaling; ``None``: no scaling.
        device: torch device.

    Returns:
        The model, or a :class:`NormalizedPolicy` around it when observations are normalised
        or actions scaled.
    """
    path = Path(path)
    if not path.exists() and path.suffix != ".zip" and path.with_suffix(".zip").exists():
        path = path.with_suffix(".zip")
    if not path.exists():
        raise FileNotFoundError(f"no SB3 model at {path}")
    model = _sb3_algorithm(path, algo).load(path, device=device)
    if action_bound == "auto":
        action_bound = DEFAULT_MAX_CURRENT if _unit_box(model.action_space) else None
    elif action_bound is not None:
        action_bound = float(action_bound)
        if not (math.isfinite(action_bound) and action_bound > 0):
            raise ValueError(f"action_bound must be > 0 A, 'auto' or None, got {action_bound!r}")
    bounds = {} if action_bound is None else {"action_low": -action_bound, "action_high": action_bound}
    if vecnormalize is None:
        beside = path.parent / "vecnormalize.pkl"
        vecnormalize = beside if beside.exists() else False
    if vecnormalize is not False:
        return NormalizedPolicy.from_vecnormalize(model, vecnormalize, **bounds)
    return NormalizedPolicy(model, **bounds) if bounds else model
