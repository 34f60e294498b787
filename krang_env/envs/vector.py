"""KrangBalance as a native Gymnasium vector env: N envs held and stepped in Rust."""

from __future__ import annotations

import copy
import os
from typing import Any, Optional, Union

import numpy as np
from gymnasium.vector import VectorEnv
from gymnasium.vector.utils import batch_space

from krang_env._core import MAX_NUM_THREADS, Batch
from krang_env.checks import check_seed
from krang_env.envs.batch_slot import slot_frame
from krang_env.envs.gymnasium_compat import AutoresetMode
from krang_env.envs.snapshot import check_snapshot, np_random_state, restore_np_random, snapshot
from krang_env.envs.task import build_task_config, check_options, fresh_gymnasium_seeds, single_spaces
from krang_env.locking import Locked

#: Envs per thread under the default thread count: below a few thousand envs a step is too
#: short for a second thread to pay for its hand-off.
ENVS_PER_THREAD = 4096

_INFO_KEYS = ("state", "current", "force", "time", "diverged")
_MASK_KEYS = tuple(f"_{key}" for key in _INFO_KEYS)


def default_num_threads(num_envs: int) -> int:
    """One thread per 4096 envs, at least one, at most the number of cores (and the core's
    ``MAX_NUM_THREADS``)."""
    return max(1, min(os.cpu_count() or 1, MAX_NUM_THREADS, num_envs // ENVS_PER_THREAD))


class KrangBalanceVectorEnv(Locked, VectorEnv):
    """N KrangBalance envs stepped by one Rust call (struct of arrays, GIL released).

    Takes `num_envs`, `render_mode`, `max_episode_steps` (truncation by the env's own step
    counter; `gymnasium.make_vec` passes the registration's 5000), `autoreset_mode` (all three
    Gymnasium modes; NEXT_STEP by default), `num_threads` (None: one thread per 4096 envs up to
    the core count; results do not depend on it) and the task arguments of
    :class:`krang_env.envs.KrangBalanceEnv` (`action_repeat`, `reward_state_weights`, ...
    included). `max_episode_steps` counts env steps (decisions), not control periods.

    `reset(seed=s)` seeds env i with s + i, `reset(seed=[s0, s1, ...])` env i with s_i: env i
    then follows exactly the trajectory of `KrangBalanceEnv` reset with that seed under the
    same actions; `np_random_seed` is the tuple of each env's seed (as `SyncVectorEnv`'s).
    `infos` is a dict of arrays (`state` (N, 4) float64, `current` (A), `force` (N), `time`
    (s), `diverged` (bool: the episode ended because the physics diverged), each with its
    `_key` mask); under SAME_STEP it also carries `final_obs` and `final_info` with their
    masks. Env i's per-episode draws read from the native batch: `batch.params(i)`,
    `batch.impulse(i)`, and its measurement errors `batch.noise_std(i)` and `batch.phi_bias(i)`
    (drawn at reset under `noise_std_range` / `phi_bias_range`).

    `copy` (Gymnasium's vector-env argument): True (default) returns new arrays from every
    `step`. False returns the same arrays every step — observations, rewards, terminations,
    truncations and the info arrays and their masks — which the next step overwrites (the
    masks are read-only): for loops that consume each step before the next, at no allocation
    cost. Either way the arrays are written once, never zero-filled first.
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
        copy: bool = True,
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
        self.copy = bool(copy)
        self._masks = {}
        # What the fresh `_key` masks copy, one all-true row per info key: a step's masks are
        # the rows of one copy (separate arrays in one allocation; a copy costs a fraction of
        # `np.ones`).
        self._all_envs = np.ones((len(_INFO_KEYS), self.num_envs), dtype=bool)
        if not self.copy:
            for key in _INFO_KEYS:
                mask = np.ones(self.num_envs, dtype=bool)
                mask.flags.writeable = False
                self._masks[key] = mask
        # The Gymnasium seed of each env's last seeding; None before any.
        self._env_seeds: Optional[np.ndarray] = None
        # Which envs have been reset at least once: stepping before all have is an error.
        self._reset_once = np.zeros(self.num_envs, dtype=bool)
        # `_reset_once.all()`, kept up to date by reset and set_state so that a step does not
        # reduce N flags.
        self._all_reset = False
        # One call at a time: a second thread waits for the first instead of finding the
        # native batch borrowed.
        self._init_lock()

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

    # Gymnasium's VectorEnv annotates one seed; its own SyncVectorEnv and AsyncVectorEnv
    # override it, as here, with one seed per env.
    @property
    def np_random_seed(self) -> tuple[int, ...]:  # type: ignore[override]
        """The Gymnasium seed each env was last seeded with, one per env (as
        ``SyncVectorEnv.np_random_seed``). Envs never seeded are seeded here with random seeds,
        as Gymnasium's ``Env.np_random_seed`` does, and the next ``reset(seed=None)`` keeps them;
        each seed reproduces its env."""
        seeds = self._env_seeds
        if seeds is None:
            seeds = self._apply_seeds(fresh_gymnasium_seeds(self.num_envs), None)
        return tuple(int(s) for s in seeds)

    def _gymnasium_seeds(self, seed: Union[int, list, None]) -> Optional[np.ndarray]:
        """Each env's Gymnasium seed for ``reset(seed=seed)``, or None when nothing is reseeded;
        checked before any change. ``None`` (or a ``None`` entry of a list) draws fresh entropy,
        as ``np_random(None)`` would, as a seed, so that ``np_random_seed`` reproduces the env."""
        n = self.num_envs
        if seed is None:
            if self._env_seeds is not None:
                return None
            return fresh_gymnasium_seeds(n)
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            check_seed(seed, n)
            return np.arange(n, dtype=np.uint64) + np.uint64(seed)
        if isinstance(seed, (list, tuple)) and len(seed) == n:
            for i, s in enumerate(seed):
                check_seed(s, name=f"seed[{i}]")
            fresh = fresh_gymnasium_seeds(n)
            return np.array([fresh[i] if s is None else int(s) for i, s in enumerate(seed)], dtype=np.uint64)
        raise ValueError(f"seed must be None, an int or a list of {n} ints, got {seed!r}")

    def _apply_seeds(self, seeds: np.ndarray, mask: Optional[np.ndarray]) -> np.ndarray:
        """Seeds the native generators of the masked envs (all when `mask` is None) from their
        Gymnasium seeds, in Rust; returns every env's Gymnasium seed after the change."""
        self._batch.seed_gymnasium(seeds, mask=mask)
        if self._env_seeds is None:
            self._env_seeds = np.zeros(self.num_envs, dtype=np.uint64)
        selected = slice(None) if mask is None else mask
        self._env_seeds[selected] = seeds[selected]
        return self._env_seeds

    def reset(self, *, seed: Union[int, list, None] = None, options: Optional[dict[str, Any]] = None):
        with self._lock:
            return self._reset(seed, options)

    def _reset(self, seed: Union[int, list, None], options: Optional[dict[str, Any]]):
        native = check_options(options, num_envs=self.num_envs)
        mask = None
        if options and options.get("reset_mask") is not None:
            mask = np.asarray(options["reset_mask"])
            if mask.dtype != np.bool_:
                raise TypeError(f"options['reset_mask'] must be a bool array, got dtype {mask.dtype}")
            if mask.shape != (self.num_envs,):
                raise ValueError(f"options['reset_mask'] must be a bool array of shape ({self.num_envs},)")
            if not mask.any():
                raise ValueError("options['reset_mask'] must select at least one env")
            native["mask"] = mask.tolist()
        seeds = self._gymnasium_seeds(seed)
        super().reset(seed=int(seed) if isinstance(seed, (int, np.integer)) else None)
        if seeds is not None:
            self._apply_seeds(seeds, mask)
        obs, info = self._batch.reset(**native)
        self._reset_once[slice(None) if mask is None else mask] = True
        self._all_reset = bool(self._reset_once.all())
        # As SyncVectorEnv: after a masked reset only the reset envs report an info.
        return obs, self._infos(info, mask)

    def step(self, actions):
        with self._lock:
            return self._step(actions)

    def _step(self, actions):
        if not self._all_reset:
            raise RuntimeError("call reset() before step(): some envs have never been reset")
        if np.ndim(actions) == 0 and actions is not None and not isinstance(actions, str):
            # As SyncVectorEnv, which cannot iterate over a scalar: a wrong type, not a bad value.
            raise TypeError(
                f"actions must be an array of shape ({self.num_envs},) or ({self.num_envs}, 1), "
                f"got the scalar {actions!r}"
            )
        obs, rewards, terminated, truncated, info, final = self._batch.step(actions, copy=self.copy)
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
        """The info dict of the native info arrays: each key with its own `_key` mask, a new
        array on every call (the persistent read-only masks under `copy=False`)."""
        masks: Union[list[np.ndarray], np.ndarray]
        if mask is not None:
            masks = [mask.copy() for _ in _INFO_KEYS]
        elif self._masks:
            masks = [self._masks[key] for key in _INFO_KEYS]
        else:
            masks = self._all_envs.copy()
        infos: dict[str, Any] = {}
        for key, mask_key, value, key_mask in zip(_INFO_KEYS, _MASK_KEYS, arrays, masks):
            if mask is not None:
                # The rows of the envs without an info hold zeros, as Gymnasium's vector envs
                # fill them, not the live values of envs that were not reset.
                value = np.where(mask.reshape((-1,) + (1,) * (np.ndim(value) - 1)), value, np.zeros_like(value))
            infos[key] = value
            infos[mask_key] = key_mask
        return infos

    def render(self):
        """A tuple with one RGB frame per env (like SyncVectorEnv), or None without a mode."""
        if self.render_mode is None:
            return None
        return tuple(slot_frame(self._batch, i) for i in range(self.num_envs))

    def close_extras(self, **kwargs: Any) -> None:
        """Nothing to release: the envs live in one Rust struct freed with this object."""

    def get_state(self) -> dict[str, Any]:
        """A snapshot of every env (plant, state, clock, kick, native random stream) and of
        ``np_random``: :meth:`set_state` puts it back, on this vector env or another of the same
        task and size, which then continues bit-identically. The dict pickles; its
        ``"version"`` names the format."""
        with self._lock:
            return snapshot(
                "KrangBalanceVectorEnv",
                self._batch,
                env_seeds=None if self._env_seeds is None else [int(s) for s in self._env_seeds],
                reset_once=self._reset_once.tolist(),
                np_random=np_random_state(self),
            )

    def set_state(self, state: dict[str, Any]) -> None:
        """Restores a snapshot of :meth:`get_state`.

        Raises:
            ValueError: a snapshot that is corrupt, of another version, of another kind of env
                or of another number of envs; nothing changes then.
        """
        with self._lock:
            env_seeds = state.get("env_seeds") if isinstance(state, dict) else None
            if env_seeds is not None and not (
                isinstance(env_seeds, list)
                and len(env_seeds) == self.num_envs
                and all(isinstance(s, int) and not isinstance(s, bool) and 0 <= s < 2**64 for s in env_seeds)
            ):
                raise ValueError(f"state['env_seeds'] must be None or a list of {self.num_envs} seeds in [0, 2**64)")
            flags = check_snapshot("KrangBalanceVectorEnv", state, self._batch, reset_once=self.num_envs)
            self._env_seeds = None if env_seeds is None else np.array(env_seeds, dtype=np.uint64)
            self._reset_once = np.array(flags["reset_once"], dtype=bool)
            self._all_reset = bool(self._reset_once.all())
            restore_np_random(self, state["np_random"])

    def __setstate__(self, state: dict[str, Any]) -> None:
        # The native batch pickles itself (config, size, snapshot); `Locked` leaves the lock out.
        super().__setstate__(state)
        # Unpickled arrays are writeable: the persistent masks of `copy=False` are read-only.
        for mask in self._masks.values():
            mask.flags.writeable = False

    def __copy__(self) -> KrangBalanceVectorEnv:
        # The native batch is the envs' state: a shallow copy sharing it would step the original.
        return copy.deepcopy(self)
