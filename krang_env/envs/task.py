"""The task arguments shared by every Krang environment, turned into the native task config.

The single env, the vector env and the SB3 VecEnv take the same keyword arguments (listed in
:class:`krang_env.envs.KrangBalanceEnv`'s docstring) and build the same
:class:`krang_env._core.TaskConfig` from them here, so that they pose the same task.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Optional

import numpy as np
from gymnasium import spaces

from krang_env._core import UNSATURATED_ACTION_LIMIT as _core_limit
from krang_env._core import Batch, TaskConfig

#: Action bound (A) when saturation is disabled: twice the ~100 A the report's 9000 N kick
#: calls for without a limit (section 4.2), so the learner is never boxed in by the space. The
#: core clips commands beyond it, as Gymnasium's convention for out-of-space actions asks.
UNSATURATED_ACTION_LIMIT: float = _core_limit

#: The task arguments every Krang env takes (``max_episode_steps`` is the envs' own argument
#: or the registration's): the core's constructor keywords.
TASK_ARGUMENTS: tuple[str, ...] = tuple(name for name in TaskConfig.argument_names() if name != "max_episode_steps")


def build_task_config(owner: str, task: Mapping[str, Any], max_episode_steps: Optional[int] = None) -> TaskConfig:
    """The native task config of the keyword arguments ``task`` of the env class ``owner``.

    ``max_episode_steps=-1`` means no limit, as in ``gymnasium.make``. An unknown keyword is a
    TypeError that names the class and lists the valid task arguments; every value is checked
    by the core (``ValueError`` naming the argument and its valid range, ``TypeError`` for a
    wrong type).
    """
    unknown = sorted(set(task) - set(TASK_ARGUMENTS))
    if unknown:
        raise TypeError(
            f"{owner} got unexpected keyword argument(s) {', '.join(map(repr, unknown))}; "
            f"valid task arguments: {', '.join(sorted(TASK_ARGUMENTS))}"
        )
    if isinstance(max_episode_steps, (int, np.integer)) and max_episode_steps == -1:
        # Gymnasium's spelling of "no limit" (``gymnasium.make(id, max_episode_steps=-1)``).
        max_episode_steps = None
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


def fresh_gymnasium_seeds(n: int) -> np.ndarray:
    """``n`` Gymnasium seeds (uint64) drawn from fresh entropy: what a batch env seeds an env
    with where it is given no seed, as ``np_random(None)`` would, so that the seed it reports
    reproduces the env."""
    return np.random.default_rng().integers(0, 2**63, size=n, dtype=np.uint64)


def check_options(options: Optional[Mapping[str, Any]], num_envs: int) -> dict[str, Any]:
    """Check ``reset(options=...)`` before anything changes; returns native reset kwargs.

    Keys: ``initial_state`` (4,) or, for a vector env, (num_envs, 4); ``impulse``
    ``(force_N, start_s, duration_s)`` or None for no kick; ``params`` a KrangParams. The
    values are checked by the core, as the reset itself checks them.
    """
    known = {"initial_state", "impulse", "params", "reset_mask"}
    options = dict(options or {})
    unknown = set(options) - known
    if unknown:
        raise ValueError(f"unknown reset options {sorted(unknown)}; valid: {sorted(known)}")
    kwargs: dict[str, Any] = {key: options[key] for key in ("initial_state", "params") if options.get(key) is not None}
    if "impulse" in options:
        kwargs["impulse"] = options["impulse"]
        kwargs["fix_impulse"] = True
    Batch.check_reset(num_envs, **kwargs)
    return kwargs
