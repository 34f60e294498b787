"""The deterministic actor as NumPy layers (``actor.npz``), read with ``allow_pickle=False``:
it runs without torch, Ray or SB3 and runs no code from the folder.
"""

from __future__ import annotations

import os
import zipfile
from typing import Any, Optional, Union

import numpy as np
from numpy.typing import NDArray

from krang_env.learned.model_files import (
    MAX_ACTOR_BYTES,
    actor_layers,
    read_regular_file,
)
from krang_env.learned.settings import ModelError

#: One layer of an actor: ``("linear", W, b)``, ``("tanh",)``, ``("relu",)`` or
#: ``("clip", low, high)``.
Layer = tuple[Any, ...]


def torch_layer(module: Any) -> Optional[Layer]:
    """The NumPy layer of a torch leaf module (float32 weights, ``W`` transposed to act on
    rows): a :data:`Layer`, ``()`` for one that passes its input on (``Identity``), ``None``
    for one the NumPy actor cannot run."""
    import torch.nn as nn

    if isinstance(module, nn.Linear):
        weight = module.weight.detach().cpu().numpy().astype(np.float32).T.copy()
        bias = module.bias.detach().cpu().numpy().astype(np.float32).copy()
        return ("linear", weight, bias)
    if isinstance(module, nn.Tanh):
        return ("tanh",)
    if isinstance(module, nn.ReLU):
        return ("relu",)
    if isinstance(module, nn.Hardtanh):
        return ("clip", float(module.min_val), float(module.max_val))
    if isinstance(module, nn.Identity):
        return ()
    return None


class NumpyActor:
    """The deterministic action of an SB3 ``MlpPolicy`` (PPO, SAC, TD3), as NumPy layers.

    SB3's ``predict`` costs a fraction of a millisecond per call in torch overhead, which at
    one call per 2 ms control period dominates an evaluation; the same float32 layers in NumPy
    cost microseconds. The result equals ``model.predict(obs, deterministic=True)`` to float32
    rounding (tested to 5e-5 over the whole clip range). :meth:`from_model` returns ``None`` for a policy it cannot
    translate (other layers or feature extractors), and the caller keeps SB3's ``predict``.
    """

    def __init__(self, layers: list[Layer]):
        self.layers = layers

    @classmethod
    def from_model(cls, model: Any) -> Optional[NumpyActor]:
        """The actor of ``model``, or ``None``."""
        try:
            import torch.nn as nn
            from stable_baselines3.common.torch_layers import FlattenExtractor
        except ImportError:
            return None
        policy = getattr(model, "policy", None)
        actor = getattr(policy, "actor", None)
        if actor is not None and hasattr(actor, "latent_pi"):  # SAC: squashed Gaussian
            extractor, modules, squash = actor.features_extractor, [actor.latent_pi, actor.mu], True
        elif actor is not None and hasattr(actor, "mu"):  # TD3: the net ends in tanh
            extractor, modules, squash = actor.features_extractor, [actor.mu], False
        elif policy is not None and hasattr(policy, "mlp_extractor"):  # PPO: Gaussian mean, clipped
            extractor, modules, squash = (
                policy.pi_features_extractor,
                [policy.mlp_extractor.policy_net, policy.action_net],
                False,
            )
        else:
            return None
        if type(extractor) is not FlattenExtractor:
            return None
        layers: list[Layer] = []

        def walk(module: Any) -> bool:
            if isinstance(module, nn.Sequential):
                return all(walk(m) for m in module)
            layer = torch_layer(module)
            if layer is None:
                return False
            if layer:
                layers.append(layer)
            return True

        if not all(walk(m) for m in modules):
            return None
        if squash:
            layers.append(("tanh",))
        return cls(layers)

    def save(self, path: Union[str, os.PathLike]) -> None:
        """Write the layers to an ``.npz`` file (``kinds``, then ``w<i>``/``b<i>`` for a linear
        layer ``i`` and ``low<i>``/``high<i>`` for a clip), readable by :meth:`read`; written
        under a temporary name and renamed, so a failed write leaves no partial file."""
        arrays: dict[str, Any] = {"kinds": np.array([layer[0] for layer in self.layers])}
        for i, (kind, *args) in enumerate(self.layers):
            if kind == "linear":
                arrays[f"w{i}"], arrays[f"b{i}"] = args
            elif kind == "clip":
                arrays[f"low{i}"], arrays[f"high{i}"] = np.float32(args[0]), np.float32(args[1])
        from krang_env.outputs import atomic_file

        with atomic_file(path, "wb") as f:
            np.savez(f, **arrays)

    @classmethod
    def read(cls, path: Union[str, os.PathLike], observation_history: int = 1) -> NumpyActor:
        """The actor :meth:`save` wrote, for observations of ``observation_history`` steps of
        4 (:attr:`~krang_env.learned.Settings.observation_history`).

        Raises:
            ModelError: a missing, unreadable or inconsistent file (named in the message).
        """
        try:
            layers = actor_layers(read_regular_file(path, MAX_ACTOR_BYTES), 4 * observation_history)
        except FileNotFoundError:
            raise ModelError(f"{path}: no such actor file") from None
        except (OSError, KeyError, ValueError, zipfile.BadZipFile, EOFError) as exc:
            raise ModelError(f"{path}: not a valid actor file ({exc})") from None
        actor = cls(layers)
        # Finite weights can still overflow float32 on the way; probe the corners of the
        # normalised range (a clip of up to 1e3) and the origin, the same in every step of a
        # history.
        corners = np.array(np.meshgrid(*[[-1e3, 0.0, 1e3]] * 4)).reshape(4, -1).T.astype(np.float32)
        corners = np.tile(corners, (1, observation_history))
        with np.errstate(all="ignore"):
            out = actor.forward(corners)
        if not np.all(np.isfinite(out)):
            raise ModelError(f"{path}: not a valid actor file (its actions are not finite for some observations)")
        return actor

    def __call__(self, observation: NDArray[np.float32]) -> NDArray[np.float32]:
        """Actions in ``[-1, 1]`` for normalised observations ``(N, 4)`` (``(N, 4 k)`` for a
        history of ``k``)."""
        return np.clip(self.forward(observation), np.float32(-1.0), np.float32(1.0))

    def forward(self, observation: NDArray[np.float32]) -> NDArray[np.float32]:
        """The layers' output for normalised observations ``(N, 4)`` (``(N, 4 k)`` for a
        history of ``k``), before the clip to ``[-1, 1]`` (which would hide an overflow to
        infinity)."""
        x = np.asarray(observation, dtype=np.float32)
        for kind, *args in self.layers:
            if kind == "linear":
                x = x @ args[0] + args[1]
            elif kind == "tanh":
                x = np.tanh(x)
            elif kind == "relu":
                x = np.maximum(x, np.float32(0.0))
            else:
                x = np.clip(x, np.float32(args[0]), np.float32(args[1]))
        return x
