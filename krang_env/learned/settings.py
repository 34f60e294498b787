"""The files of a trained balancer's folder and its ``krang.json`` settings: their names, the
:class:`Settings` they hold and how each field is checked, and :class:`ModelError`, the one
error a model that cannot be used raises.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Optional

from krang_env.learned.model_files import (
    finite_number,
    integer,
)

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

#: Most observations a model may see at once (``observation_history``): 64, or 128 ms at the
#: 2 ms period, against the body's fall time constant of 1 / 3.27 s⁻¹ = 0.31 s; a longer
#: memory is a filter's or a recurrent policy's job.
MAX_OBSERVATION_HISTORY = 64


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
        obs_mean, obs_var: the observation statistics of the training ``VecNormalize``, (4,)
            (``(4 * observation_history,)`` with a history); ``None`` when observations were not
            normalised.
        clip_obs, epsilon: ``VecNormalize``'s clip and epsilon.
        training: the record of the training run (free-form, for people).
        library: ``"sb3"`` (``model.zip``) or ``"rllib"`` (``actor.npz``, exported from an
            RLlib checkpoint).
        residual: ``None``, or the reference the model's actions correct
            (:mod:`krang_env.learned.residual`): ``{"reference": "lqr" | "tuned"}``; the current is
            then the reference's plus ``action_scale`` times the action.
        observation_history: how many of the latest observations the model sees, oldest
            first, as one vector of ``4 * observation_history``, normalised as a whole (SB3's
            ``VecFrameStack`` under ``VecNormalize``; zeros before an episode's first); 1: the
            latest alone. Only for models deciding every period (``action_repeat`` 1).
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
    observation_history: int = 1

    @property
    def family(self) -> str:
        """How tables call the design: ``"PPO"`` for an SB3 model, ``"RLlib PPO"`` for RLlib's,
        ``"SAC + LQR (tuned)"`` for a residual SAC on the tuned reference, with ``", smoothed"``
        where training charged squared changes of the current (``train_sb3.py --smoothness``),
        ``", smoothed (absolute)"`` where it charged their size (``--smoothness-norm absolute``),
        and ``", history 8"`` for a model that sees its 8 latest observations."""
        family = self.algo.upper() if self.library == "sb3" else f"RLlib {self.algo.upper()}"
        if self.residual is not None:
            family += f" + {_REFERENCE_LABELS[self.residual['reference']]}"
        if self.training.get("smoothness"):
            family += ", smoothed" + self.smoothness_norm_label
        if self.observation_history > 1:
            family += f", history {self.observation_history}"
        return family

    @property
    def smoothness_norm_label(self) -> str:
        """``" (absolute)"`` for a run whose smoothness term charged the change's size
        (``--smoothness-norm absolute``), ``""`` for the squared default: how the family and
        the training table tell the two apart."""
        return " (absolute)" if self.training.get("smoothness_norm") == "absolute" else ""

    def to_json(self) -> dict[str, Any]:
        """The ``krang.json`` document (``library`` only when it is not the default ``sb3``,
        ``observation_history`` only when it is not 1)."""
        library = {} if self.library == "sb3" else {"library": self.library}
        residual = {} if self.residual is None else {"residual": dict(self.residual)}
        history = {} if self.observation_history == 1 else {"observation_history": self.observation_history}
        return {
            "version": SETTINGS_VERSION,
            **library,
            **residual,
            **history,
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
        history = integer("observation_history", document.get("observation_history", 1), 1, MAX_OBSERVATION_HISTORY)
        if history > 1 and library != "sb3":
            raise ValueError(f"observation_history {history} is for SB3 models only (library {library!r})")
        if history > 1 and repeat > 1:
            raise ValueError(
                f"observation_history {history} needs a model deciding every period, not every {repeat} (action_repeat)"
            )
        norm = document.get("observation_normalization")
        mean = var = None
        clip_obs, epsilon = 10.0, 1e-8
        if norm is not None:
            mean, var, clip_obs, epsilon = _normalization(norm, 4 * history)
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
            observation_history=history,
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


#: The keys of a ``krang.json`` (``library``, ``env_kwargs``, ``observation_normalization``,
#: ``training``, ``residual`` and ``observation_history`` may be left out).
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
    "observation_history",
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


def _normalization(norm: Any, inputs: int) -> tuple[tuple[float, ...], tuple[float, ...], float, float]:
    """The checked ``observation_normalization`` of a ``krang.json`` whose model sees
    ``inputs`` observations (4 per step of its history)."""
    field = "observation_normalization"
    if not isinstance(norm, dict):
        raise ValueError(f"{field} must be a JSON object or null")
    unknown = sorted(set(norm) - {"mean", "var", "clip_obs", "epsilon"})
    if unknown:
        raise ValueError(f"{field}: unknown keys {', '.join(map(repr, unknown))}")
    stats = []
    for key in ("mean", "var"):
        values = norm[key]
        if not isinstance(values, list) or len(values) != inputs:
            raise ValueError(f"observation statistics must hold {inputs} values each (4 per observation)")
        low = 0.0 if key == "var" else -math.inf
        stats.append(tuple(finite_number(f"{field}.{key}[{i}]", v, low, math.inf) for i, v in enumerate(values)))
    mean, var = stats
    clip_obs = finite_number(f"{field}.clip_obs", norm["clip_obs"], *_CLIP_OBS_RANGE)
    epsilon = finite_number(f"{field}.epsilon", norm["epsilon"], 0.0, _EPSILON_MAX)
    if any(v + epsilon <= 0.0 for v in var):
        raise ValueError(f"{field}: a variance of 0 needs an epsilon > 0 (the normalisation divides by it)")
    return mean, var, clip_obs, epsilon
