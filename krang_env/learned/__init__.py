"""Learned balancers: Stable-Baselines3 or RLlib models that carry the settings they were
trained on.

A trained balancer is a folder written by ``baselines/train_sb3.py`` or
``baselines/train_rllib.py``; loading it reads two files, neither of them a pickle:

* ``krang.json``: everything needed to run it on the task, so that loading it can never apply
  the wrong scaling or decision period: the algorithm, the env id and keyword arguments it was
  trained on (``action_repeat`` among them), the observation statistics of its
  ``VecNormalize`` (or RLlib's ``MeanStdFilter``), the current that an action of 1 stands
  for, and a record of the training run (seed, steps, wall time, hyperparameters);
* ``actor.npz``: the deterministic actor as NumPy layers (:class:`NumpyActor`), read with
  ``allow_pickle=False``, so that loading it needs neither torch nor Ray nor SB3 and runs no
  code from the folder.

An SB3 folder also holds ``model.zip`` and ``vecnormalize.pkl``, kept to resume training. Both
are pickles (SB3 decodes the ``data`` entry of ``model.zip`` with cloudpickle): **loading them
runs code, so load them only from a source you trust**, as PyTorch and SB3 warn for their own
files. :func:`load` reads them only when asked with ``trust_pickle=True``, for a folder that
has no ``actor.npz`` (written before the actor was exported);
:func:`krang_env.integrations.sb3.export.export_actor` (``baselines/export_actors.py``) writes the missing
``actor.npz`` of a folder you trust once.

A shipped name (``"ppo"``, ``"sac"``, ``"td3"``, in any case) always means the model shipped
inside the package; a folder of that name is loaded when given as a path (``"./ppo"``).

::

    from krang_env.learned import load

    policy = load("sac")                      # a model shipped inside the package
    policy = load("runs/sac_s0")              # or a training run's folder (a path: "./sac" for
                                              # a local folder of a shipped name)
    actions, state = policy.predict(obs, state=state, episode_start=starts)

:class:`LearnedPolicy` follows the contract of :func:`krang_env.evaluate` and of
:class:`~krang_env.control.policies.LQRPolicy`: it is called once per control period of the task with
raw observations ``(N, 4)`` and returns currents ``(N, 1)`` in A. A model trained with
``action_repeat = k`` decides every k-th call and holds its current in between, carrying the
held currents and the countdown in SB3's recurrent ``state`` slot; pass ``state`` and
``episode_start`` back in, as SB3's ``evaluate_policy`` does.

Loading a folder needs nothing but NumPy; only ``load(..., trust_pickle=True)`` of a folder
without ``actor.npz`` needs Stable-Baselines3 (``pip install "krang-env[sb3]"``).
"""

from __future__ import annotations

import math
import os
import warnings
import zipfile
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Optional, Union

import numpy as np
from numpy.typing import ArrayLike, NDArray

from krang_env.extras import install_hint

if TYPE_CHECKING:
    from krang_env.learned.residual import ResidualPolicy
from krang_env.learned.model_files import (
    MAX_ACTOR_BYTES,
    MAX_SETTINGS_BYTES,
    actor_layers,
    finite_number,
    integer,
    parse_json,
    read_regular_file,
)

__all__ = [
    "ACTOR_FILE",
    "LIBRARIES",
    "MODEL_FILE",
    "SETTINGS_FILE",
    "SHIPPED_MODELS",
    "HeldPolicy",
    "HoldingPolicy",
    "LearnedPolicy",
    "ModelError",
    "NumpyActor",
    "Settings",
    "balancer_folder",
    "check_spaces",
    "hold_actions",
    "load",
    "load_sb3_model",
    "read_settings",
    "shipped_model_path",
    "torch_layer",
]

#: The SB3 model in a trained balancer's folder.
MODEL_FILE = "model.zip"

#: The settings in a trained balancer's folder.
SETTINGS_FILE = "krang.json"

#: The NumPy actor in the folder of a balancer exported from RLlib.
ACTOR_FILE = "actor.npz"

#: The libraries a balancer may come from (``krang.json``'s ``library``; ``sb3`` when absent).
LIBRARIES = ("sb3", "rllib")

#: Version of the ``krang.json`` layout; a newer one is refused rather than misread.
SETTINGS_VERSION = 1

#: The balancers that ship inside the package (``krang_env/models/<name>/``), each training
#: seed 0 of its family, at the task's own 2 ms: PPO, SAC and TD3 trained on
#: ``KrangBalance-v0``, and ``sac_residual``, a SAC correction of at most 5 A on the tuned
#: linear reference, trained on ``KrangBalanceRobust-v0``.
SHIPPED_MODELS = ("ppo", "sac", "td3", "sac_residual")

_ALGORITHMS = ("ppo", "sac", "td3")


class ModelError(ValueError):
    """A trained balancer cannot be used: a missing or corrupt file, settings of another
    version, a model for other spaces, or an unknown name. The message names the file or
    name."""


@dataclass(frozen=True)
class Settings:
    """What a trained balancer needs to act on the task (the contents of ``krang.json``).

    Attributes:
        algo: ``"ppo"``, ``"sac"`` or ``"td3"``.
        env_id: the registered id it was trained on.
        env_kwargs: the task keywords it was trained with (on top of the id's own).
        action_repeat: control periods each decision is held for (1: every period).
        action_scale: the current an action of 1 stands for, A.
        obs_mean, obs_var: the observation statistics of the training ``VecNormalize``, (4,);
            ``None`` when observations were not normalised.
        clip_obs, epsilon: ``VecNormalize``'s clip and epsilon.
        training: the record of the training run (free-form, for people).
        library: ``"sb3"`` (``model.zip``) or ``"rllib"`` (``actor.npz``, exported from an
            RLlib checkpoint).
        residual: ``None``, or the reference the model's actions correct
            (:mod:`krang_env.learned.residual`): ``{"reference": "lqr" | "tuned"}``; the current is
            then the reference's plus ``action_scale`` times the action.
    """

    algo: str
    env_id: str
    env_kwargs: dict[str, Any]
    action_repeat: int
    action_scale: float
    obs_mean: Optional[tuple[float, ...]]
    obs_var: Optional[tuple[float, ...]]
    clip_obs: float
    epsilon: float
    training: dict[str, Any]
    library: str = "sb3"
    residual: Optional[dict[str, Any]] = None

    @property
    def family(self) -> str:
        """How tables call the design: ``"PPO"`` for an SB3 model, ``"RLlib PPO"`` for RLlib's,
        ``"SAC + LQR (tuned)"`` for a residual SAC on the tuned reference, with ``", smoothed"``
        where training charged changes of the current (``train_sb3.py --smoothness``)."""
        family = self.algo.upper() if self.library == "sb3" else f"RLlib {self.algo.upper()}"
        if self.residual is not None:
            family += f" + {_REFERENCE_LABELS[self.residual['reference']]}"
        if self.training.get("smoothness"):
            family += ", smoothed"
        return family

    def to_json(self) -> dict[str, Any]:
        """The ``krang.json`` document (``library`` only when it is not the default ``sb3``)."""
        library = {} if self.library == "sb3" else {"library": self.library}
        residual = {} if self.residual is None else {"residual": dict(self.residual)}
        return {
            "version": SETTINGS_VERSION,
            **library,
            **residual,
            "algo": self.algo,
            "env_id": self.env_id,
            "env_kwargs": self.env_kwargs,
            "action_repeat": self.action_repeat,
            "action_scale": self.action_scale,
            "observation_normalization": None
            if self.obs_mean is None
            else {
                "mean": list(self.obs_mean),
                "var": list(self.obs_var or ()),
                "clip_obs": self.clip_obs,
                "epsilon": self.epsilon,
            },
            "training": self.training,
        }

    @classmethod
    def from_json(cls, document: Any, source: str) -> Settings:
        """Parse a ``krang.json`` document, checking every field (type, range, finiteness,
        and the task it names through the task's own checks); ``source`` names it in errors.

        Raises:
            ModelError: naming ``source`` and the field.
        """
        try:
            return cls._parse(document)
        except (KeyError, TypeError, ValueError) as exc:
            detail = f"missing key {exc}" if isinstance(exc, KeyError) else str(exc)
            raise ModelError(f"{source}: not a valid trained-balancer settings file ({detail})") from None

    @classmethod
    def _parse(cls, document: Any) -> Settings:
        from krang_env.envs.registration import VARIANTS
        from krang_env.envs.task import action_limit, build_task_config

        if not isinstance(document, dict):
            raise TypeError("not a JSON object")
        unknown = sorted(set(document) - set(_SETTINGS_KEYS))
        if unknown:
            raise ValueError(f"unknown keys {', '.join(map(repr, unknown))}; valid: {', '.join(_SETTINGS_KEYS)}")
        version = document.get("version")
        if not isinstance(version, int) or isinstance(version, bool) or version != SETTINGS_VERSION:
            raise ValueError(f"settings version {version!r}, this krang-env reads version {SETTINGS_VERSION}")
        library = document.get("library", "sb3")
        if library not in LIBRARIES:
            raise ValueError(f"library {library!r} is none of {', '.join(LIBRARIES)}")
        algo = document["algo"]
        if not isinstance(algo, str) or algo.lower() not in _ALGORITHMS:
            raise ValueError(f"algo {algo!r} is none of {', '.join(_ALGORITHMS)}")
        env_id = document["env_id"]
        if not isinstance(env_id, str) or env_id not in VARIANTS:
            raise ValueError(f"env_id {env_id!r} is not a Krang id ({', '.join(VARIANTS)})")
        kwargs = document.get("env_kwargs")
        kwargs = {} if kwargs is None else kwargs
        if not isinstance(kwargs, dict):
            raise ValueError("env_kwargs must be a JSON object")
        try:
            task = build_task_config(f"{SETTINGS_FILE} env_kwargs", {**VARIANTS[env_id][0], **kwargs})
        except (TypeError, ValueError) as exc:
            raise ValueError(f"env_kwargs: {exc}") from None
        repeat = integer("action_repeat", document["action_repeat"], 1)
        if repeat != task.action_repeat:
            raise ValueError(
                f"action_repeat {repeat} is not the {task.action_repeat} of its task ({env_id} with its env_kwargs)"
            )
        limit = action_limit(task)
        scale = document["action_scale"]
        if isinstance(scale, (int, float)) and not isinstance(scale, bool) and not (math.isfinite(scale) and scale > 0):
            raise ValueError(f"action_scale must be a current > 0 A, got {scale!r}")
        scale = finite_number("action_scale", scale, 0.0, limit, low_open=True, unit=" A (the task's action bound)")
        norm = document.get("observation_normalization")
        mean = var = None
        clip_obs, epsilon = 10.0, 1e-8
        if norm is not None:
            mean, var, clip_obs, epsilon = _normalization(norm)
        training = document.get("training")
        training = {} if training is None else training
        if not isinstance(training, dict):
            raise ValueError("training must be a JSON object")
        residual = document.get("residual")
        if residual is not None:
            if not isinstance(residual, dict) or set(residual) != {"reference"}:
                raise ValueError('residual must be null or {"reference": NAME}')
            if residual["reference"] not in _REFERENCE_LABELS:
                raise ValueError(
                    f"residual reference {residual['reference']!r} is none of {', '.join(_REFERENCE_LABELS)}"
                )
        return cls(
            algo=algo.lower(),
            env_id=env_id,
            env_kwargs=dict(kwargs),
            action_repeat=repeat,
            action_scale=scale,
            obs_mean=mean,
            obs_var=var,
            clip_obs=clip_obs,
            epsilon=epsilon,
            training=dict(training),
            library=library,
            residual=None if residual is None else dict(residual),
        )

    @property
    def control_period(self) -> float:
        """The task's control period the model was trained on, s (the env's own default
        unless ``env_kwargs`` set one)."""
        from krang_env._core import DEFAULT_CONTROL_PERIOD

        return float(self.env_kwargs.get("control_period", DEFAULT_CONTROL_PERIOD))

    @property
    def decision_period(self) -> float:
        """Time between two decisions, s: ``action_repeat`` control periods."""
        return self.action_repeat * self.control_period


#: The keys of a ``krang.json`` (``library``, ``env_kwargs``, ``observation_normalization``
#: and ``training`` may be left out).
_SETTINGS_KEYS = (
    "version",
    "library",
    "algo",
    "env_id",
    "env_kwargs",
    "action_repeat",
    "action_scale",
    "observation_normalization",
    "training",
    "residual",
)

#: The references a residual model may stand on (:data:`krang_env.learned.residual.REFERENCES`), by
#: the name its settings record, with their table labels.
_REFERENCE_LABELS = {"lqr": "LQR (Q = I)", "tuned": "LQR (tuned)"}

#: Bounds of the observation normalisation: a clip below one standard deviation, or an
#: epsilon that outweighs the variances it guards, is no setting a model was trained with
#: (VecNormalize's defaults are 10 and 1e-8, RLlib's MeanStdFilter's 10 and 0), and either
#: makes the observations the model sees nearly constant.
_CLIP_OBS_RANGE = (1.0, 1e3)
_EPSILON_MAX = 1e-3


def _normalization(norm: Any) -> tuple[tuple[float, ...], tuple[float, ...], float, float]:
    """The checked ``observation_normalization`` of a ``krang.json``."""
    field = "observation_normalization"
    if not isinstance(norm, dict):
        raise ValueError(f"{field} must be a JSON object or null")
    unknown = sorted(set(norm) - {"mean", "var", "clip_obs", "epsilon"})
    if unknown:
        raise ValueError(f"{field}: unknown keys {', '.join(map(repr, unknown))}")
    stats = []
    for key in ("mean", "var"):
        values = norm[key]
        if not isinstance(values, list) or len(values) != 4:
            raise ValueError("observation statistics must hold 4 values each")
        low = 0.0 if key == "var" else -math.inf
        stats.append(tuple(finite_number(f"{field}.{key}[{i}]", v, low, math.inf) for i, v in enumerate(values)))
    mean, var = stats
    clip_obs = finite_number(f"{field}.clip_obs", norm["clip_obs"], *_CLIP_OBS_RANGE)
    epsilon = finite_number(f"{field}.epsilon", norm["epsilon"], 0.0, _EPSILON_MAX)
    if any(v + epsilon <= 0.0 for v in var):
        raise ValueError(f"{field}: a variance of 0 needs an epsilon > 0 (the normalisation divides by it)")
    return mean, var, clip_obs, epsilon


def shipped_model_path(name: str) -> Path:
    """The folder of a model shipped inside the package (one of :data:`SHIPPED_MODELS`, in
    any case)."""
    key = name.lower() if isinstance(name, str) else name
    if key not in SHIPPED_MODELS:
        raise ModelError(f"unknown shipped model {name!r}; shipped: {', '.join(SHIPPED_MODELS)}")
    return Path(str(resources.files("krang_env") / "models" / key))


def _is_bare_name(spec: Union[str, os.PathLike]) -> bool:
    """A string with no path separator: a name, not a path (``"ppo"``, not ``"./ppo"``)."""
    if not isinstance(spec, str):
        return False  # a Path object is a path
    separators = [os.sep] + ([os.altsep] if os.altsep else [])
    return not any(sep in spec for sep in separators)


def balancer_folder(name_or_path: Union[str, os.PathLike]) -> Optional[Path]:
    """The folder a spec names, or ``None``: a shipped model's name (a string without a path
    separator, in any case), a folder holding a ``krang.json``, or the ``model.zip``/
    ``krang.json`` inside one.

    A shipped name always means the shipped model, so that a folder of that name in the
    working directory (an untrusted checkout, say) cannot stand in for it; where such a path
    exists, a :class:`UserWarning` says that it is ignored and how to load it (``./ppo``).
    """
    text = os.fspath(name_or_path)
    if _is_bare_name(name_or_path) and text.lower() in SHIPPED_MODELS:
        local = Path(text)
        if local.exists() or local.is_symlink():
            kind = "folder" if local.is_dir() else "file"
            warnings.warn(
                f"{text!r} names the shipped {text.lower().upper()} model; the local {kind} {text!r} is ignored "
                f"(give it as a path, ./{text}, to load it)",
                UserWarning,
                stacklevel=4,  # the caller of load()
            )
        return shipped_model_path(text)
    path = Path(text)
    folder = path.parent if path.name in (MODEL_FILE, SETTINGS_FILE) else path
    return folder if (folder / SETTINGS_FILE).is_file() else None


def _folder(name_or_path: Union[str, os.PathLike]) -> Path:
    folder = balancer_folder(name_or_path)
    if folder is not None:
        return folder
    path = Path(os.fspath(name_or_path))
    if path.is_dir():
        return path  # read_settings names the missing krang.json
    raise ModelError(
        f"{os.fspath(name_or_path)!r} is neither a shipped model ({', '.join(SHIPPED_MODELS)}) "
        f"nor a folder holding {MODEL_FILE} and {SETTINGS_FILE}"
    )


def read_settings(name_or_path: Union[str, os.PathLike]) -> Settings:
    """The settings of a shipped model (by name) or of a trained balancer's folder; needs no
    Stable-Baselines3."""
    folder = _folder(name_or_path)
    path = folder / SETTINGS_FILE
    try:
        document = parse_json(read_regular_file(path, MAX_SETTINGS_BYTES))
    except FileNotFoundError:
        raise ModelError(
            f"{path}: no such settings file (a trained balancer's folder holds {SETTINGS_FILE} and {ACTOR_FILE})"
        ) from None
    except (OSError, ValueError) as exc:
        raise ModelError(f"{path}: unreadable settings file ({exc})") from None
    return Settings.from_json(document, str(path))


HoldState = tuple[NDArray[np.float32], NDArray[np.int64]]


def hold_actions(
    decide: Callable[[NDArray[np.float64]], NDArray[np.float32]],
    observation: ArrayLike,
    state: Optional[HoldState],
    episode_start: Optional[ArrayLike],
    repeat: int,
) -> tuple[NDArray[np.float32], HoldState]:
    """One control period of a controller that decides every ``repeat`` periods.

    ``decide`` maps observations ``(M, 4)`` to currents ``(M, 1)``; it is called for the envs
    whose hold has run out or that start an episode. ``state`` is ``(held currents (N, 1),
    periods left to hold (N,))`` as returned by the previous call (``None`` at first).
    Returns the currents ``(N, 1)`` (``(1,)`` for a single observation ``(4,)``) and the state.
    """
    obs = np.asarray(observation, dtype=np.float64)
    single = obs.ndim == 1
    obs = obs.reshape(1, -1) if single else obs
    if obs.ndim != 2 or obs.shape[1] != 4:
        raise ValueError(f"observation must have shape (N, 4) or (4,), got {np.shape(observation)}")
    n = obs.shape[0]
    if state is None:
        held = np.zeros((n, 1), dtype=np.float32)
        left = np.zeros(n, dtype=np.int64)
    else:
        held = np.array(state[0], dtype=np.float32).reshape(n, 1)
        left = np.array(state[1], dtype=np.int64).reshape(n)
    due = left <= 0
    if episode_start is not None:
        due |= np.asarray(episode_start, dtype=bool).reshape(n)
    if due.any():
        held[due] = decide(obs[due])
        left[due] = repeat
    left -= 1
    actions = held.copy()
    return (actions[0] if single else actions), (held, left)


class HoldingPolicy:
    """A batched SB3-style policy that decides every :attr:`action_repeat` control periods
    and holds its current in between; subclasses say how to decide (:meth:`decide`)."""

    #: These policies see the measured state; a scenario's Kalman filter may go in front.
    filters_observations = False

    @property
    def action_repeat(self) -> int:
        """Control periods each decision is held for."""
        return 1

    #: How warnings and tables call it.
    name: str = ""

    _warned_stateless = False

    def decide(self, observation: NDArray[np.float64]) -> NDArray[np.float32]:
        """A fresh decision for each row of ``observation`` (M, 4): currents (M, 1), A."""
        raise NotImplementedError

    def predict(
        self,
        observation: ArrayLike,
        state: Optional[HoldState] = None,
        episode_start: Optional[ArrayLike] = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], HoldState]:
        """Currents for a batch of raw observations, one call per control period.

        Args:
            observation: ``(N, 4)`` (or ``(4,)``) measured states.
            state: what the previous call returned: ``(held currents (N, 1), periods left to
                hold (N,))``; ``None`` on the first call.
            episode_start: ``(N,)`` bools; an env starting an episode decides afresh.
            deterministic: accepted for SB3's signature; these policies always act on their
                mean action (exploration noise belongs to training).

        Returns:
            ``(currents (N, 1) float32 A, state)``.
        """
        if state is None and episode_start is None and self.action_repeat > 1 and not self._warned_stateless:
            warnings.warn(
                f"{self.name} decides every {self.action_repeat} control periods; pass the returned state "
                "and episode_start back into predict() so that it holds its current in between",
                stacklevel=2,
            )
            self._warned_stateless = True
        return hold_actions(self.decide, observation, state, episode_start, self.action_repeat)


class HeldPolicy(HoldingPolicy):
    """Any batched SB3-style policy deciding every ``action_repeat`` control periods and
    holding its current in between (e.g. an LQR designed for a 20 ms period, run on the 2 ms
    task: ``HeldPolicy(LQRPolicy(control_period=0.02), 10)``).

    Pass ``state`` and ``episode_start`` back into :meth:`predict`, as SB3's
    ``evaluate_policy`` does.
    """

    def __init__(self, policy: Any, action_repeat: int, name: Optional[str] = None):
        if not isinstance(action_repeat, int) or isinstance(action_repeat, bool) or action_repeat < 1:
            raise ValueError(f"action_repeat must be an integer >= 1, got {action_repeat!r}")
        self.policy = policy
        self._action_repeat = action_repeat
        self.name = name or f"{policy!r} every {action_repeat} periods"

    @property
    def action_repeat(self) -> int:
        """Control periods each decision is held for."""
        return self._action_repeat

    def with_overrides(self, **overrides: Any) -> HeldPolicy:
        """The same hold around ``policy.with_overrides(**overrides)`` (for the scenarios that
        change an LQR-type policy); a policy without that method is kept as it is."""
        inner = getattr(self.policy, "with_overrides", None)
        return HeldPolicy(inner(**overrides), self.action_repeat, self.name) if callable(inner) else self

    def decide(self, observation: NDArray[np.float64]) -> NDArray[np.float32]:
        """The wrapped policy's currents for ``observation`` (M, 4)."""
        actions, _ = self.policy.predict(observation.astype(np.float32), deterministic=True)
        return np.asarray(actions, dtype=np.float32).reshape(-1, 1)

    def __repr__(self) -> str:
        return f"HeldPolicy({self.name})"


#: ``("linear", W, b)``, ``("tanh",)``, ``("relu",)`` or ``("clip", low, high)``.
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
    def read(cls, path: Union[str, os.PathLike]) -> NumpyActor:
        """The actor :meth:`save` wrote.

        Raises:
            ModelError: a missing, unreadable or inconsistent file (named in the message).
        """
        try:
            layers = actor_layers(read_regular_file(path, MAX_ACTOR_BYTES))
        except FileNotFoundError:
            raise ModelError(f"{path}: no such actor file") from None
        except (OSError, KeyError, ValueError, zipfile.BadZipFile, EOFError) as exc:
            raise ModelError(f"{path}: not a valid actor file ({exc})") from None
        actor = cls(layers)
        # Finite weights can still overflow float32 on the way; probe the corners of the
        # normalised range (a clip of up to 1e3) and the origin.
        corners = np.array(np.meshgrid(*[[-1e3, 0.0, 1e3]] * 4)).reshape(4, -1).T.astype(np.float32)
        with np.errstate(all="ignore"):
            out = actor.forward(corners)
        if not np.all(np.isfinite(out)):
            raise ModelError(f"{path}: not a valid actor file (its actions are not finite for some observations)")
        return actor

    def __call__(self, observation: NDArray[np.float32]) -> NDArray[np.float32]:
        """Actions in ``[-1, 1]`` for normalised observations ``(N, 4)``."""
        return np.clip(self.forward(observation), np.float32(-1.0), np.float32(1.0))

    def forward(self, observation: NDArray[np.float32]) -> NDArray[np.float32]:
        """The layers' output for normalised observations ``(N, 4)``, before the clip to
        ``[-1, 1]`` (which would hide an overflow to infinity)."""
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
        """The observation as the model saw it in training (``VecNormalize.normalize_obs``)."""
        obs = np.asarray(observation, dtype=np.float64)
        if self._mean is None or self._std is None:
            return obs.astype(np.float32)
        clip = self.settings.clip_obs
        return np.clip((obs - self._mean) / self._std, -clip, clip).astype(np.float32)

    def decide(self, observation: ArrayLike) -> NDArray[np.float32]:
        """A fresh decision for each row of ``observation`` (N, 4): currents (N, 1), A."""
        seen = self.normalize(observation)
        actions = self._actor(seen) if self._actor is not None else self.model.predict(seen, deterministic=True)[0]
        unit = np.clip(np.asarray(actions, dtype=np.float64).reshape(-1, 1), -1.0, 1.0)
        return (unit * self.settings.action_scale).astype(np.float32)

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
    folder = _folder(name_or_path)
    settings = read_settings(folder)
    shipped = folder.parent == shipped_model_path(SHIPPED_MODELS[0]).parent
    default_label = settings.family if shipped else f"{settings.family} ({folder.name})"
    if (folder / ACTOR_FILE).exists() or settings.library == "rllib":
        actor = NumpyActor.read(folder / ACTOR_FILE)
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
    check_spaces(model, path)
    return model


def check_spaces(model: Any, path: Union[str, os.PathLike]) -> None:
    """Refuse an SB3 model whose spaces are not a Krang balancer's (``path`` names it).

    Raises:
        ModelError: observations other than (4,), or actions other than ``Box(-1, 1, (1,))``.
    """
    obs_shape = getattr(model.observation_space, "shape", None)
    act_space = model.action_space
    unit_box = (
        getattr(act_space, "shape", None) == (1,) and np.all(act_space.low == -1.0) and np.all(act_space.high == 1.0)
    )
    if obs_shape != (4,) or not unit_box:
        raise ModelError(
            f"{path}: a model for other spaces (observations {obs_shape}, actions {act_space}); "
            "a Krang balancer sees 4 observations and acts in Box(-1, 1, (1,))"
        )
