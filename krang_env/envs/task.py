"""The task arguments shared by every Krang environment, turned into the native task config.

The single env, the vector env and the SB3 VecEnv take the same keyword arguments (listed in
:class:`krang_env.envs.KrangBalanceEnv`'s docstring) and build the same
:class:`krang_env._core.TaskConfig` from them here, so that they pose the same task.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, Optional

import numpy as np
from gymnasium import spaces

from krang_env._core import KrangParams, TaskConfig

#: Action bound (A) when saturation is disabled: twice the ~100 A the report's 9000 N kick
#: calls for without a limit (section 4.2), so the learner is never boxed in by the space.
UNSATURATED_ACTION_LIMIT = 200.0

#: The task arguments every Krang env takes (``max_episode_steps`` is the envs' own argument
#: or the registration's): the core's constructor keywords.
TASK_ARGUMENTS: tuple[str, ...] = tuple(name for name in TaskConfig.argument_names() if name != "max_episode_steps")


def build_task_config(owner: str, task: Mapping[str, Any], max_episode_steps: Optional[int] = None) -> TaskConfig:
    """The native task config of the keyword arguments ``task`` of the env class ``owner``.

    An unknown keyword is a TypeError that names the class and lists the valid task
    arguments; every value is checked by the core (``ValueError`` naming the argument and
    its valid range, ``TypeError`` for a wrong type).
    """
    unknown = sorted(set(task) - set(TASK_ARGUMENTS))
    if unknown:
        raise TypeError(
            f"{owner} got unexpected keyword argument(s) {', '.join(map(repr, unknown))}; "
            f"valid task arguments: {', '.join(sorted(TASK_ARGUMENTS))}"
        )
    return TaskConfig(max_episode_steps=max_episode_steps, **task)


def make_task_config(**task: Any) -> TaskConfig:
    """The native task config of the env's task arguments (and ``max_episode_steps``)."""
    return TaskConfig(**task)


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
