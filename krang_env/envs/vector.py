"""KrangBalance as a native Gymnasium vector env: N envs held and stepped in Rust."""

from __future__ import annotations

import os
from typing import Any, Optional, Union

import numpy as np
from gymnasium.vector import VectorEnv
from gymnasium.vector.utils import batch_space

from krang_env._core import Batch
from krang_env.envs.batch_slot import slot_frame, slot_seed
from krang_env.envs.task import build_task_config, check_options, single_spaces
from krang_env.gymnasium_compat import AutoresetMode

#: Envs per thread under the default thread count: below a few thousand envs a step is too
#: short for a second thread to pay for its hand-off.
ENVS_PER_THREAD = 4096

_INFO_KEYS = ("state", "current", "force", "time")


def default_num_threads(num_envs: int) -> int:
    """One thread per 4096 envs, at least one, at most the number of cores."""
    return max(1, min(os.cpu_count() or 1, num_envs // ENVS_PER_THREAD))


class KrangBalanceVectorEnv(VectorEnv):
    """N KrangBalance envs stepped by one Rust call (struct of arrays, GIL released).

    Takes `num_envs`, `render_mode`, `max_episode_steps` (truncation by the env's own step
    counter; `gymnasium.make_vec` passes the registration's 5000), `autoreset_mode` (all three
    Gymnasium modes; NEXT_STEP by default), `num_threads` (None: one thread per 4096 envs up to
    the core count; results do not depend on it) and the task arguments of
    :class:`krang_env.envs.KrangBalanceEnv` (`action_repeat`, `reward_state_weights`, ...
    included). `max_episode_steps` counts env steps (decisions), not control periods.

    `reset(seed=s)` seeds env i with s + i: env i then follows exactly the trajectory of
    `KrangBalanceEnv` reset with seed s + i under the same actions. `infos` is a dict of
    arrays (`state` (N, 4), `current`, `force`, `time`, each with its `_key` mask); under
    SAME_STEP it also carries `final_obs` and `final_info` with their masks.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int = 1,
        render_mode: Optional[str] = None,
        *,
        max_episode_steps: Optional[int] = None,
        autoreset_mode: Union[str, AutoresetMode] = AutoresetMode.NEXT_STEP,
        num_threads: Optional[int] = None,
        **task: Any,
    ):
        if not isinstance(num_envs, (int, np.integer)) or isinstance(num_envs, bool) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be 'rgb_array' or None, got {render_mode!r}")
        try:
            mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ValueError(
                f"autoreset_mode must be one of {[m.value for m in AutoresetMode]}, got {autoreset_mode!r}"
            ) from None
        threads = default_num_threads(int(num_envs)) if num_threads is None else num_threads
        self._config = build_task_config("KrangBalanceVectorEnv", task, max_episode_steps)
        self._batch = Batch(self._config, int(num_envs), autoreset=mode.value, num_threads=threads)
        self.num_envs = int(num_envs)
        self.render_mode = render_mode
        self.autoreset_mode = mode
        self.metadata = {**self.metadata, "autoreset_mode": mode}
        self.single_observation_space, self.single_action_space = single_spaces(self._config)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._all = np.ones(self.num_envs, dtype=bool)
        self._all.flags.writeable = False
        self._native_seeded = False

    @property
    def task_config(self):
        """The native task config shared by all envs."""
        return self._config

    @property
    def num_threads(self) -> int:
        """Threads a step uses."""
        return self._batch.num_threads

    @property
    def batch(self) -> Batch:
        """The native batch (for the SB3 adapter and the evaluation tools)."""
        return self._batch

    def _native_seeds(self, seed: Union[int, list, None], mask: Optional[np.ndarray]) -> list[tuple[int, int]]:
        """`(index, native seed)` for each env that `seed` reseeds (checked before any change)."""
        indices = range(self.num_envs) if mask is None else np.flatnonzero(mask).tolist()
        if seed is None:
            if self._native_seeded:
                return []
            seeds: list = [None] * self.num_envs
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            seeds = [int(seed) + i for i in range(self.num_envs)]
        elif isinstance(seed, (list, tuple)) and len(seed) == self.num_envs:
            seeds = list(seed)
        else:
            raise ValueError(f"seed must be None, an int or a list of {self.num_envs} ints, got {seed!r}")
        return [(i, slot_seed(seeds[i])) for i in indices]

    def reset(self, *, seed: Union[int, list, None] = None, options: Optional[dict[str, Any]] = None):
        native = check_options(options, num_envs=self.num_envs)
        mask = None
        if options and options.get("reset_mask") is not None:
            mask = np.asarray(options["reset_mask"])
            if mask.dtype != np.bool_ or mask.shape != (self.num_envs,):
                raise ValueError(f"options['reset_mask'] must be a bool array of shape ({self.num_envs},)")
            if not mask.any():
                raise ValueError("options['reset_mask'] must select at least one env")
            native["mask"] = mask.tolist()
        seeds = self._native_seeds(seed, mask)
        super().reset(seed=seed if isinstance(seed, (int, np.integer)) else None)
        if seeds:
            self._batch.seed(seeds)
            self._native_seeded = True
        obs, info = self._batch.reset(**native)
        # As SyncVectorEnv: after a masked reset only the reset envs report an info.
        return obs, self._infos(info, mask)

    def step(self, actions):
        obs, rewards, terminated, truncated, info, final = self._batch.step(actions)
        infos = self._infos(info)
        if final is not None:
            mask, final_obs, final_info = final
            objects = np.full(self.num_envs, None, dtype=object)
            for i in np.flatnonzero(mask):
                objects[i] = final_obs[i]
            infos["final_obs"], infos["_final_obs"] = objects, mask
            infos["final_info"], infos["_final_info"] = self._infos(final_info, mask), mask
        return obs, rewards, terminated, truncated, infos

    def _infos(self, arrays, mask: Optional[np.ndarray] = None) -> dict[str, Any]:
        mask = self._all if mask is None else mask
        infos: dict[str, Any] = {}
        for key, value in zip(_INFO_KEYS, arrays):
            infos[key] = value
            infos[f"_{key}"] = mask
        return infos

    def render(self):
        """A tuple with one RGB frame per env (like SyncVectorEnv), or None without a mode."""
        if self.render_mode is None:
            return None
        return tuple(slot_frame(self._batch, i) for i in range(self.num_envs))

    def close_extras(self, **kwargs: Any) -> None:
        """Nothing to release: the envs live in one Rust struct freed with this object."""
