"""Loading a trained balancer as a policy: :func:`load` (a shipped name or a folder), the
:class:`LearnedPolicy` it returns, and the trusted, pickled path of SB3's own files.
"""

from __future__ import annotations

import os
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING, Any, Optional, Union

import numpy as np
from numpy.typing import ArrayLike, NDArray

from krang_env.extras import install_hint
from krang_env.learned.actor import NumpyActor
from krang_env.learned.folders import read_settings, resolve_folder, shipped_model_path
from krang_env.learned.holding import HoldingPolicy, observation_batch
from krang_env.learned.settings import ACTOR_FILE, MODEL_FILE, SHIPPED_MODELS, ModelError, Settings

if TYPE_CHECKING:
    from krang_env.learned.residual import ResidualPolicy


class LearnedPolicy(HoldingPolicy):
    """A trained SB3 model on the task: raw observations in, currents in A out, each decision
    held for the model's ``action_repeat`` control periods.

    Args:
        model: anything with SB3's ``predict`` acting in ``[-1, 1]``; ``None`` with ``actor``.
        settings: the model's :class:`Settings`.
        name: how tables and plots call it (default: :attr:`Settings.family`).
        actor: the deterministic actor as NumPy layers (default: translated from ``model``
            where :meth:`NumpyActor.from_model` can).
    """

    def __init__(self, model: Any, settings: Settings, name: Optional[str] = None, actor: Optional[NumpyActor] = None):
        if model is None and actor is None:
            raise ValueError("LearnedPolicy needs a model or an actor")
        self.model = model
        self.settings = settings
        self.name = name or settings.family
        self._mean = None if settings.obs_mean is None else np.asarray(settings.obs_mean, dtype=np.float64)
        self._std = (
            None
            if settings.obs_var is None
            else np.sqrt(np.asarray(settings.obs_var, dtype=np.float64) + settings.epsilon)
        )
        self._actor = actor if actor is not None else NumpyActor.from_model(model)

    @property
    def action_repeat(self) -> int:
        """Control periods each decision is held for."""
        return self.settings.action_repeat

    def normalize(self, observation: ArrayLike) -> NDArray[np.float32]:
        """The observation (or history) as the model saw it in training
        (``VecNormalize.normalize_obs``)."""
        obs = np.asarray(observation, dtype=np.float64)
        if self._mean is None or self._std is None:
            return obs.astype(np.float32)
        clip = self.settings.clip_obs
        return np.clip((obs - self._mean) / self._std, -clip, clip).astype(np.float32)

    def decide(self, observation: ArrayLike) -> NDArray[np.float32]:
        """A fresh decision for each row of ``observation`` (N, 4): currents (N, 1), A. For
        a model with an observation history, ``observation`` is that history as
        :meth:`predict` keeps it: ``(N, 4 * observation_history)``."""
        seen = self.normalize(observation)
        actions = self._actor(seen) if self._actor is not None else self.model.predict(seen, deterministic=True)[0]
        unit = np.clip(np.asarray(actions, dtype=np.float64).reshape(-1, 1), -1.0, 1.0)
        return (unit * self.settings.action_scale).astype(np.float32)

    def predict(
        self,
        observation: ArrayLike,
        state: Any = None,
        episode_start: Optional[ArrayLike] = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], Any]:
        """Currents for a batch of raw observations, one call per control period (see
        :meth:`HoldingPolicy.predict`).

        A model with an observation history of ``k`` keeps, in ``state``, the ``(N, 4 k)``
        latest observations of each env, oldest first and in float32, as SB3's
        ``VecFrameStack`` kept them in training: an env whose ``episode_start`` is true (all
        of them when ``state`` is ``None``) starts from zeros. Pass the returned state back in.
        """
        k = self.settings.observation_history
        if k == 1:
            return super().predict(observation, state, episode_start, deterministic)
        obs, single = observation_batch(observation)
        n = obs.shape[0]
        if state is None:
            history = np.zeros((n, 4 * k), dtype=np.float32)
            starts = np.ones(n, dtype=bool)
        else:
            history = np.array(state, dtype=np.float32)
            if history.shape != (n, 4 * k):
                raise ValueError(f"state must be the ({n}, {4 * k}) history predict returned, got {history.shape}")
            starts = np.zeros(n, dtype=bool)
        if episode_start is not None:
            starts |= np.asarray(episode_start, dtype=bool).reshape(n)
        history[starts] = 0.0
        history = np.roll(history, -4, axis=1)
        history[:, -4:] = obs
        actions = self.decide(history)
        return (actions[0] if single else actions), history

    def __repr__(self) -> str:
        s = self.settings
        return (
            f"LearnedPolicy({self.name}: {s.family} trained on {s.env_id}, deciding every "
            f"{s.decision_period * 1e3:g} ms, actions scaled to ±{s.action_scale:g} A)"
        )


def _check_zip(path: Path) -> None:
    if not path.is_file():
        raise ModelError(f"{path}: no such model file")
    try:
        with zipfile.ZipFile(path) as archive:
            if "data" not in archive.namelist() or "policy.pth" not in archive.namelist():
                raise ModelError(f"{path}: not a Stable-Baselines3 model (no data or policy.pth inside)")
            bad = archive.testzip()
    except zipfile.BadZipFile:
        raise ModelError(f"{path}: corrupt model file (not a zip archive)") from None
    if bad is not None:
        raise ModelError(f"{path}: corrupt model file ({bad} fails its checksum)")


def load(
    name_or_path: Union[str, os.PathLike],
    device: str = "cpu",
    name: Optional[str] = None,
    *,
    trust_pickle: bool = False,
) -> Union[LearnedPolicy, ResidualPolicy]:
    """Load a trained balancer: a shipped model by name (``"ppo"``, ``"sac"``, ``"td3"``) or a
    folder written by ``baselines/train_sb3.py`` or ``baselines/train_rllib.py``.

    By default only ``krang.json`` and ``actor.npz`` are read (JSON and arrays, nothing
    unpickled, no torch needed), and a folder without ``actor.npz`` is refused.

    Args:
        name_or_path: a shipped name, or the path of a folder (or of its ``krang.json``).
        device: torch device, for ``trust_pickle=True`` only.
        name: how tables call it (default: the algorithm, with the folder's name unless shipped).
        trust_pickle: for a folder without ``actor.npz``, load its ``model.zip`` through
            Stable-Baselines3, which unpickles it: **that runs code from the file, so pass
            True only for a folder from a source you trust.**

    Raises:
        ModelError: a missing or corrupt file, an unknown name, or a model whose spaces are
            not the task's (4 observations, 1 action in ``[-1, 1]``).
        ImportError: ``trust_pickle=True`` without Stable-Baselines3 (with the install hint).
    """
    folder = resolve_folder(name_or_path)
    settings = read_settings(folder)
    shipped = folder.parent == shipped_model_path(SHIPPED_MODELS[0]).parent
    default_label = settings.family if shipped else f"{settings.family} ({folder.name})"
    if (folder / ACTOR_FILE).exists() or settings.library == "rllib":
        actor = NumpyActor.read(folder / ACTOR_FILE, settings.observation_history)
        return on_reference(LearnedPolicy(None, settings, name=name or default_label, actor=actor))
    if not trust_pickle:
        raise ModelError(
            f"{folder}: no {ACTOR_FILE}; its {MODEL_FILE} is a pickle, which runs code when loaded: "
            "if you trust its source, load it with trust_pickle=True or write its actor once with "
            "baselines/export_actors.py"
        )
    model = load_sb3_model(folder, settings, device=device, trust_pickle=trust_pickle)
    return on_reference(LearnedPolicy(model, settings, name=name or default_label))


def on_reference(policy: LearnedPolicy) -> Union[LearnedPolicy, ResidualPolicy]:
    """``policy`` as it acts on the task: itself, or for a residual model
    (``settings.residual``) a :class:`~krang_env.learned.residual.ResidualPolicy` adding its
    correction to the reference's current."""
    residual = policy.settings.residual
    if residual is None:
        return policy
    from krang_env.envs.registration import VARIANTS
    from krang_env.envs.task import action_limit, make_task_config
    from krang_env.learned.residual import ResidualPolicy, reference_policy

    s = policy.settings
    limit = action_limit(make_task_config(**{**VARIANTS[s.env_id][0], **s.env_kwargs}))
    return ResidualPolicy(policy, reference_policy(residual["reference"]), max_current=limit, name=policy.name)


def load_sb3_model(folder: Path, settings: Settings, device: str = "cpu", *, trust_pickle: bool = False) -> Any:
    """The SB3 model in ``folder``'s ``model.zip``, loaded by Stable-Baselines3, which
    unpickles it: **that runs code from the file, so only for a folder from a source you
    trust**; ``trust_pickle=True`` says you do.

    Raises:
        ValueError: ``trust_pickle`` is not True.
        ModelError: a missing, corrupt or foreign model file.
        ImportError: no Stable-Baselines3 (with the install hint).
    """
    if trust_pickle is not True:
        raise ValueError(f"loading {MODEL_FILE} runs code from it; pass trust_pickle=True only for a trusted source")
    path = folder / MODEL_FILE
    _check_zip(path)
    try:
        import stable_baselines3 as sb3
    except ImportError as exc:
        raise ImportError(install_hint(exc, "loading a learned balancer") or str(exc), name=exc.name) from None
    algorithm = getattr(sb3, settings.algo.upper())
    try:
        model = algorithm.load(path, device=device)
    except Exception as exc:  # SB3 raises whatever torch or pickle raise on a damaged file
        raise ModelError(f"{path}: cannot be loaded as {settings.algo.upper()} ({type(exc).__name__}: {exc})") from None
    check_spaces(model, path, settings.observation_history)
    return model


def check_spaces(model: Any, path: Union[str, os.PathLike], observation_history: int = 1) -> None:
    """Refuse an SB3 model whose spaces are not a Krang balancer's (``path`` names it): 4
    observations per step of its ``observation_history``, one action in ``[-1, 1]``.

    Raises:
        ModelError: observations other than ``(4 * observation_history,)``, or actions other
            than ``Box(-1, 1, (1,))``.
    """
    obs_shape = getattr(model.observation_space, "shape", None)
    act_space = model.action_space
    unit_box = (
        getattr(act_space, "shape", None) == (1,) and np.all(act_space.low == -1.0) and np.all(act_space.high == 1.0)
    )
    inputs = 4 * observation_history
    if obs_shape != (inputs,) or not unit_box:
        seen = "4 observations" if observation_history == 1 else f"{inputs} observations (4 per step of its history)"
        raise ModelError(
            f"{path}: a model for other spaces (observations {obs_shape}, actions {act_space}); "
            f"a Krang balancer with its krang.json sees {seen} and acts in Box(-1, 1, (1,))"
        )
