"""The task arguments shared by every Krang environment, turned into the native task config.

The single env, the vector env and the SB3 VecEnv take the same keyword arguments (listed in
:class:`krang_env.envs.KrangBalanceEnv`'s docstring) and build the same
:class:`krang_env._core.TaskConfig` from them here, so that they pose the same task.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Mapping, Sequence
from typing import Any, Optional

import numpy as np
from gymnasium import spaces

from krang_env._core import DEFAULT_INITIAL_TILT, DEFAULT_PHI_LIMIT, KrangParams, TaskConfig

#: Action bound (A) when saturation is disabled: twice the ~100 A the report's 9000 N kick
#: calls for without a limit (section 4.2), so the learner is never boxed in by the space.
UNSATURATED_ACTION_LIMIT = 200.0

#: The report's kicks: 0.1 s long (section 4.2).
DEFAULT_KICK_DURATION = 0.1

Range = tuple[float, float]


def _pair(name: str, value: Any) -> Range:
    try:
        low, high = (float(v) for v in value)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a (low, high) pair of numbers, got {value!r}") from None
    return low, high


def _real(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name} must be a real number, got {value!r}")
    return float(value)


def build_task_config(owner: str, task: Mapping[str, Any], max_episode_steps: Optional[int] = None) -> TaskConfig:
    """:func:`make_task_config` for the env class ``owner``: an unknown keyword is a TypeError
    that names the class and lists the valid task arguments."""
    valid = set(inspect.signature(make_task_config).parameters) - {"max_episode_steps"}
    unknown = sorted(set(task) - valid)
    if unknown:
        raise TypeError(
            f"{owner} got unexpected keyword argument(s) {', '.join(map(repr, unknown))}; "
            f"valid task arguments: {', '.join(sorted(valid))}"
        )
    return make_task_config(max_episode_steps=max_episode_steps, **task)


def _four(name: str, value: Any) -> list[float]:
    array = np.asarray(value, dtype=np.float64)
    if array.shape != (4,):
        raise ValueError(
            f"{name} must hold 4 values, one per component of [phi, phidot, x, xdot], "
            f"got shape {array.shape}"
        )
    return array.tolist()


def make_task_config(
    *,
    params: Optional[KrangParams] = None,
    control_period: float = 0.002,
    max_current: Optional[float] = 50.0,
    phi_limit: float = DEFAULT_PHI_LIMIT,
    x_limit: Optional[float] = None,
    initial_state_range: Sequence[float] = (DEFAULT_INITIAL_TILT, 0.0, 0.0, 0.0),
    noise_std: Sequence[float] = (0.0, 0.0, 0.0, 0.0),
    phi_bias: float = 0.0,
    kick_probability: float = 1.0,
    kick_magnitude: Range = (0.0, 2000.0),
    kick_start: Range = (1.0, 8.0),
    kick_duration: float = DEFAULT_KICK_DURATION,
    param_ranges: Optional[Mapping[str, Range]] = None,
    max_substep: float = 0.001,
    max_episode_steps: Optional[int] = None,
    action_repeat: int = 1,
    reward_state_weights: Sequence[float] = (1.0, 1.0, 1.0, 1.0),
    reward_current_weight: float = 1.0,
    reward_cost_scale: float = 2500.0,
) -> TaskConfig:
    """Validate the task arguments and build the native config (errors name the argument)."""
    if params is not None and not isinstance(params, KrangParams):
        raise TypeError(f"params must be a KrangParams or None, got {type(params).__name__}")
    if param_ranges is not None and not isinstance(param_ranges, Mapping):
        raise TypeError("param_ranges must map KrangParams field names to (low, high) factors")
    # The kick is always handed over, even at probability 0, so that its arguments are
    # validated whatever the probability.
    kick = {
        "probability": _real("kick_probability", kick_probability),
        "magnitude": _pair("kick_magnitude", kick_magnitude),
        "start": _pair("kick_start", kick_start),
        "duration": _real("kick_duration", kick_duration),
        "random_sign": True,
    }
    ranges = {str(k): _pair(f"param_ranges[{k!r}]", v) for k, v in (param_ranges or {}).items()}
    for field, (low, high) in ranges.items():
        # Checked here so that the message names this argument (the native config calls it
        # "randomization").
        if field not in KrangParams.fields:
            raise ValueError(
                f"param_ranges: unknown KrangParams field {field!r}; valid fields: {', '.join(KrangParams.fields)}"
            )
        if not (math.isfinite(low) and math.isfinite(high) and 0.0 < low <= high):
            raise ValueError(
                f"param_ranges[{field!r}] must be a factor range 0 < low <= high, got ({low}, {high})"
            )
    if max_episode_steps is not None and (
        not isinstance(max_episode_steps, (int, np.integer)) or isinstance(max_episode_steps, bool)
    ):
        raise TypeError(f"max_episode_steps must be an int >= 1 or None, got {max_episode_steps!r}")
    return TaskConfig(
        params=params,
        control_period=_real("control_period", control_period),
        max_substep=_real("max_substep", max_substep),
        max_current=None if max_current is None else _real("max_current", max_current),
        phi_limit=_real("phi_limit", phi_limit),
        x_limit=None if x_limit is None else _real("x_limit", x_limit),
        max_episode_steps=max_episode_steps,
        initial_state_range=_four("initial_state_range", initial_state_range),
        noise_std=_four("noise_std", noise_std),
        phi_bias=_real("phi_bias", phi_bias),
        kick=kick,
        randomization=ranges,
        action_repeat=action_repeat,
        reward_state_weights=_four("reward_state_weights", reward_state_weights),
        reward_current_weight=reward_current_weight,
        reward_cost_scale=reward_cost_scale,
    )


def action_limit(config: TaskConfig) -> float:
    """The bound of the action Box, A: the current limit, or a wide bound without one."""
    return UNSATURATED_ACTION_LIMIT if config.max_current is None else config.max_current


def single_spaces(config: TaskConfig) -> tuple[spaces.Box, spaces.Box]:
    """Observation and action spaces of one env.

    The observation is unbounded: it carries Gaussian measurement noise, and the terminal
    observation lies past ``phi_limit``.
    """
    inf = np.float32(np.inf)
    observation = spaces.Box(-inf, inf, shape=(4,), dtype=np.float32)
    limit = np.float32(action_limit(config))
    action = spaces.Box(-limit, limit, shape=(1,), dtype=np.float32)
    return observation, action


def native_seed(rng: np.random.Generator) -> int:
    """A 64-bit seed for the native generator, drawn from a Gymnasium ``np_random``."""
    return int(rng.integers(0, 2**64, dtype=np.uint64))


def check_options(options: Optional[Mapping[str, Any]], num_envs: int) -> dict[str, Any]:
    """Validate ``reset(options=...)`` before anything changes; returns native reset kwargs.

    Keys: ``initial_state`` (4,) or, for a vector env, (num_envs, 4); ``impulse``
    ``(force_N, start_s, duration_s)`` or None for no kick; ``params`` a KrangParams.
    """
    known = {"initial_state", "impulse", "params", "reset_mask"}
    options = dict(options or {})
    unknown = set(options) - known
    if unknown:
        raise ValueError(f"unknown reset options {sorted(unknown)}; valid: {sorted(known)}")
    kwargs: dict[str, Any] = {}
    if options.get("initial_state") is not None:
        state = np.asarray(options["initial_state"], dtype=np.float64)
        if state.shape not in ((4,), (num_envs, 4)) or not np.all(np.isfinite(state)):
            raise ValueError(
                f"options['initial_state'] must be 4 finite numbers [phi, phidot, x, xdot]"
                f"{' or shape (%d, 4)' % num_envs if num_envs > 1 else ''}, got {options['initial_state']!r}"
            )
        kwargs["initial_state"] = state
    if "impulse" in options:
        impulse = options["impulse"]
        if impulse is not None:
            try:
                force, start, duration = (float(v) for v in impulse)
            except (TypeError, ValueError):
                raise ValueError(
                    "options['impulse'] must be (force_N, start_s, duration_s) or None"
                ) from None
            if not all(math.isfinite(v) for v in (force, start, duration)) or duration < 0:
                raise ValueError("options['impulse'] must be finite with duration >= 0 s")
            kwargs["impulse"] = (force, start, duration)
        kwargs["fix_impulse"] = True
    if options.get("params") is not None:
        if not isinstance(options["params"], KrangParams):
            raise TypeError("options['params'] must be a KrangParams")
        kwargs["params"] = options["params"]
    return kwargs
