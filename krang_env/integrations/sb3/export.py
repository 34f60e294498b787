"""The deterministic actor of a Stable-Baselines3 model as NumPy layers (``actor.npz``), so
that loading a trained balancer reads no pickle and needs neither SB3 nor torch.

SB3 saves a model as a zip whose ``data`` entry holds cloudpickled objects, and
``VecNormalize.save`` writes a pickle: loading either runs whatever the file says, so they are
code, to load only from a source you trust. :func:`export_actor` loads them once, on explicit
request, for a folder you trust, and writes the ``actor.npz`` that
:func:`krang_env.learned.load` reads instead; ``baselines/train_sb3.py`` writes it at the end
of training through :func:`actor_of`.
"""

from __future__ import annotations

import os
import pickle
from pathlib import Path
from typing import Any, Union

import numpy as np

from krang_env.learned import (
    ACTOR_FILE,
    MODEL_FILE,
    ModelError,
    NumpyActor,
    Settings,
    load_sb3_model,
    read_settings,
)

__all__ = ["ACTOR_TOLERANCE", "VECNORMALIZE_FILE", "actor_of", "export_actor", "max_action_difference"]

#: The ``VecNormalize`` pickle beside an SB3 model (for resuming training).
VECNORMALIZE_FILE = "vecnormalize.pkl"

#: Largest difference allowed between the NumPy actor's action and SB3's deterministic
#: ``predict`` (both in [-1, 1]; 2.5 mA at 50 A): the same float32 layers, summed in another
#: order, differ by float32 roundings that grow with the hidden activations, up to 1.4e-5 for
#: the shipped TD3 over the whole clip range; a wrong layer or a missing activation differs by
#: orders of magnitude more.
ACTOR_TOLERANCE = 5e-5


def max_action_difference(model: Any, actor: NumpyActor, settings: Settings, samples: int = 20_000) -> float:
    """The largest ``|actor(obs) - model.predict(obs, deterministic=True)|`` over ``samples``
    random normalised observations (spread over the whole clip range, seeded; of
    ``4 * observation_history`` values each)."""
    rng = np.random.default_rng(0)
    clip = settings.clip_obs if settings.obs_mean is not None else 10.0
    size = (samples, 4 * settings.observation_history)
    seen = np.clip(rng.normal(0.0, clip / 3.0, size=size), -clip, clip).astype(np.float32)
    expected, _ = model.predict(seen, deterministic=True)
    got = actor(seen)
    return float(np.max(np.abs(got.astype(np.float64) - np.asarray(expected, dtype=np.float64).reshape(-1, 1))))


def actor_of(model: Any, settings: Settings, source: Union[str, os.PathLike] = "the model") -> NumpyActor:
    """The NumPy actor of an SB3 model, checked against its ``predict``.

    Raises:
        ModelError: a policy the NumPy actor cannot translate (layers or feature extractors
            other than an MLP's), or one it translates wrongly (``source`` names it).
    """
    actor = NumpyActor.from_model(model)
    if actor is None:
        raise ModelError(f"{source}: a policy the NumPy actor cannot translate (an MLP policy is needed)")
    worst = max_action_difference(model, actor, settings)
    if not worst <= ACTOR_TOLERANCE:
        raise ModelError(f"{source}: the NumPy actor differs from SB3's predict by {worst:.3g}")
    return actor


def _check_statistics(path: Path, settings: Settings) -> None:
    """The ``VecNormalize`` pickle's statistics are the ones ``krang.json`` carries."""
    with open(path, "rb") as f:
        vecnormalize = pickle.load(f)  # noqa: S301 - export_actor runs only for a trusted folder
    if not getattr(vecnormalize, "norm_obs", False):
        same = settings.obs_mean is None
    else:
        rms = vecnormalize.obs_rms
        same = (
            settings.obs_mean is not None
            and settings.obs_var is not None
            and np.array_equal(np.asarray(rms.mean, dtype=np.float64), settings.obs_mean)
            and np.array_equal(np.asarray(rms.var, dtype=np.float64), settings.obs_var)
            and float(vecnormalize.clip_obs) == settings.clip_obs
            and float(vecnormalize.epsilon) == settings.epsilon
        )
    if not same:
        raise ModelError(f"{path}: its observation statistics are not the ones its krang.json carries")


def export_actor(folder: Union[str, os.PathLike], *, trust_pickle: bool = False, device: str = "cpu") -> float:
    """Write ``actor.npz`` into a trained balancer's folder from its ``model.zip``.

    This loads ``model.zip`` (and checks ``vecnormalize.pkl``, if any, against the statistics
    in ``krang.json``) through SB3, which unpickles them: **that runs code from the files, so
    export only a folder from a source you trust**; ``trust_pickle=True`` says you do.

    Returns:
        The largest difference between the written actor's actions and SB3's deterministic
        ``predict`` on random normalised observations (at most :data:`ACTOR_TOLERANCE`).

    Raises:
        ValueError: ``trust_pickle`` is not True.
        ModelError: a missing or foreign model, statistics that differ from ``krang.json``'s,
            or a policy the actor cannot translate.
    """
    if trust_pickle is not True:
        raise ValueError(
            "export_actor unpickles model.zip and vecnormalize.pkl, which runs code from them; "
            "pass trust_pickle=True only for a folder from a source you trust"
        )
    out = Path(os.fspath(folder))
    settings = read_settings(out)
    if settings.library != "sb3":
        raise ModelError(f"{out}: an {settings.library} export; it has its {ACTOR_FILE} already")
    model = load_sb3_model(out, settings, device=device, trust_pickle=True)
    if (out / VECNORMALIZE_FILE).is_file():
        _check_statistics(out / VECNORMALIZE_FILE, settings)
    actor = actor_of(model, settings, out / MODEL_FILE)
    actor.save(out / ACTOR_FILE)
    # What was written is what loads: read it back and compare it with SB3 once more.
    written = NumpyActor.read(out / ACTOR_FILE, settings.observation_history)
    return max_action_difference(model, written, settings)
