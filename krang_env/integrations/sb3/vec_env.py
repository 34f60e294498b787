"""KrangBalance as a Stable-Baselines3 ``VecEnv``: N envs held and stepped in one native batch
(the package docstring, :mod:`krang_env.integrations.sb3`, says why and how to use it)."""

# Why one long file: KrangVecEnv is one class that follows every part of SB3's VecEnv contract
# (DummyVecEnv's autoreset, infos, seeding, attributes), checked part by part against it in
# tests/test_sb3.py.

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Any, Literal, Optional, Union

import gymnasium
import numpy as np

from krang_env.extras import install_hint

try:
    from stable_baselines3.common.vec_env.base_vec_env import (
        VecEnv,
        VecEnvIndices,
        VecEnvObs,
        VecEnvStepReturn,
    )
except ImportError as error:  # pragma: no cover - exercised in a subprocess by the tests
    raise ImportError(install_hint(error, "krang_env.integrations.sb3"), name=error.name) from error

from krang_env._core import Batch, KrangParams
from krang_env.checks import check_seed
from krang_env.envs.batch_slot import slot_frame, slot_info
from krang_env.envs.registration import MAX_EPISODE_STEPS
from krang_env.envs.task import TASK_ARGUMENTS, build_task_config, check_options, fresh_gymnasium_seeds, single_spaces
from krang_env.envs.vector import default_num_threads
from krang_env.locking import Locked

__all__ = ["KrangVecEnv"]

#: The entry point every Krang id is registered with; other ids are refused.
_ENTRY_POINT = "krang_env.envs:KrangBalanceEnv"

#: What one env reports besides its observation (the native info arrays, in this order).
_INFO_KEYS = ("state", "current", "force", "time", "diverged")

#: Metadata of one env as seen through ``get_attr("metadata")`` (e.g. by ``VecVideoRecorder``).
_ENV_METADATA: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 50}


class KrangVecEnv(Locked, VecEnv):
    """N KrangBalance envs as one SB3 ``VecEnv``, stepped by one native call.

    Args:
        n_envs: number of envs N, >= 1.
        env_id: a registered Krang id (e.g. ``"KrangBalanceNoisy-v0"``, see
            ``krang_env.envs.registration.VARIANTS``) whose keyword arguments set the task; the
            ``task_kwargs`` given here override them. ``None``: the nominal task.
        max_episode_steps: truncation after this many steps; ``None`` (or ``-1``, as in
            ``gymnasium.make``): never truncate. It
            counts env steps (decisions): a 10 s episode is 5000 at the 2 ms control period
            and 500 at ``action_repeat=10``. Default: the registered limit of ``env_id``
            (10 s for every Krang id), else 5000.
        num_threads: threads a step may use; ``None``: one per 4096 envs, up to the core
            count. Results never depend on it.
        render_mode: ``"rgb_array"`` or ``None``.
        seed: if given, the seeds of the first reset (env i gets ``seed + i``), as
            :meth:`seed` would set them.
        **task_kwargs: the task arguments of :class:`krang_env.envs.KrangBalanceEnv`
            (``max_current`` in A, ``phi_limit`` in rad, ``noise_std``, ``kick_magnitude`` in
            N, ``kick_start`` in s, ``param_ranges``, ``action_repeat`` (control periods each
            step holds the current for; the reward is summed over them),
            ``reward_state_weights``, ``reward_current_weight``, ``reward_cost_scale``, ...).

    Spaces (per env, as SB3 expects): observation ``Box(-inf, inf, (4,), float32)``, the
    *measured* state ``[phi (rad), phidot (rad/s), x (m), xdot (m/s)]``; action
    ``Box(-50, 50, (1,), float32)``, the commanded motor current in A (clipped to
    ``max_current`` inside; ±200 A without a limit).

    Semantics (those of ``DummyVecEnv`` over ``gymnasium.make(env_id)`` envs):

    * :meth:`reset` returns the observations, float32 (N, 4), and fills :attr:`reset_infos`
      (one dict per env); seeds set by :meth:`seed` and options set by :meth:`set_options`
      are used once, at that reset. Env i seeded with ``s + i`` is bit-identical to
      ``gymnasium.make("KrangBalance-v0")`` reset with seed ``s + i``.
    * :meth:`step` returns ``(obs (N, 4) float32, rewards (N,) float32, dones (N,) bool,
      infos)`` with ``dones = terminated | truncated``. An env whose episode ends is reset in
      the same step: ``obs[i]`` is the new episode's first observation,
      ``infos[i]["terminal_observation"]`` (float32 (4,)) the last one of the episode that
      ended, and :attr:`reset_infos` ``[i]`` the new episode's info.
    * ``infos[i]`` holds ``state`` (the true state of the step, float64 (4,), SI units),
      ``current`` (the applied current, A), ``force`` (the mean external force over the step,
      N), ``time`` (time since the episode began, s), ``diverged`` (the episode ended because
      the physics diverged: reward 0, the last state within bounds reported) -- for an env
      that was just reset, those of the step that ended its episode, as ``DummyVecEnv``
      reports them -- and ``TimeLimit.truncated`` (truncated and not terminated).
    * Actions must have shape (N,) or (N, 1) and be finite; otherwise :meth:`step_async`
      raises ``ValueError`` and no env moves.

    Sub-envs: :meth:`get_attr`, :meth:`set_attr` and :meth:`env_method` act on one view per
    env, as ``DummyVecEnv``'s act on its envs. A view reads ``render_mode``, ``params`` (the
    true plant of the current episode, a ``KrangParams``), ``state`` (true state, float64
    (4,)), ``impulse`` (the episode's kick ``(force_N, start_s, duration_s)`` or ``None``),
    ``noise_std`` and ``phi_bias`` (the episode's measurement errors), ``last_info``,
    ``task_config`` (shared), ``max_episode_steps``, ``observation_space`` and
    ``action_space`` (of one env), ``metadata`` and ``spec`` from the batch; those are
    read-only, and so are the task's and the plant's names (the task is one config shared by
    the batch, fixed at construction: build a new ``KrangVecEnv`` to change it, or fix a
    plant, start or kick for the next reset with ``set_options({"params": ...,
    "initial_state": ..., "impulse": ...})``). Any other attribute set on a view is kept and
    read back, per env. ``render_mode`` is the batch's: ``set_attr("render_mode", ...)`` sets
    it (``None`` or ``"rgb_array"``) for all envs at once. A view's methods: ``render()``,
    ``reset(seed=, options=)`` (resets that env alone, with exactly that seed as
    ``Env.reset`` would, and returns its ``(obs, info)``), ``get_wrapper_attr``,
    ``has_wrapper_attr`` and ``set_wrapper_attr``. :meth:`env_is_wrapped` is all ``False``
    (no Gymnasium wrappers are involved).
    """

    # step() holds the lock across step_async and step_wait, which take it too.
    _reentrant_lock = True

    def __init__(
        self,
        n_envs: int = 1,
        env_id: Optional[str] = None,
        *,
        max_episode_steps: Union[int, None, Literal["registered"]] = "registered",
        num_threads: Optional[int] = None,
        render_mode: Optional[str] = None,
        seed: Optional[int] = None,
        **task_kwargs: Any,
    ):
        if not isinstance(n_envs, (int, np.integer)) or isinstance(n_envs, bool) or n_envs < 1:
            raise ValueError(f"n_envs must be an integer >= 1, got {n_envs!r}")
        if render_mode is not None and render_mode not in _ENV_METADATA["render_modes"]:
            raise ValueError(f"render_mode must be 'rgb_array' or None, got {render_mode!r}")
        n = int(n_envs)
        self.spec: Optional[gymnasium.envs.registration.EnvSpec] = None
        task: dict[str, Any] = {}
        if env_id is not None:
            self.spec = _krang_spec(env_id)
            task = {k: copy.deepcopy(v) for k, v in self.spec.kwargs.items() if k != "render_mode"}
        task.update(task_kwargs)
        if max_episode_steps == "registered":
            max_episode_steps = self.spec.max_episode_steps if self.spec is not None else MAX_EPISODE_STEPS
        threads = default_num_threads(n) if num_threads is None else num_threads
        self._config = build_task_config("KrangVecEnv", task, max_episode_steps)
        self._batch = Batch(self._config, n, autoreset="SameStep", num_threads=threads)
        self._render_mode = render_mode  # the batch's; SB3's VecEnv reads it through the views
        self._views = [_EnvView(self, i) for i in range(n)]
        self._native_seeded = np.zeros(n, dtype=bool)
        self._was_reset = False
        self._actions: Optional[np.ndarray] = None
        self._closed = False
        # One call at a time: a second thread waits for the first instead of finding the
        # native batch borrowed.
        self._init_lock()
        single_obs, single_act = single_spaces(self._config)
        super().__init__(n, single_obs, single_act)
        self.metadata = {**self.metadata, "render_fps": _ENV_METADATA["render_fps"]}
        if seed is not None:
            self.seed(seed)

    # ------------------------------------------------------------------------------------
    # Properties
    # ------------------------------------------------------------------------------------

    @property
    def task_config(self):
        """The native task config shared by all envs."""
        return self._config

    @property
    def batch(self) -> Batch:
        """The native batch (for evaluation tools)."""
        return self._batch

    @property
    def num_threads(self) -> int:
        """Threads a step uses."""
        return self._batch.num_threads

    # ------------------------------------------------------------------------------------
    # Reset and step
    # ------------------------------------------------------------------------------------

    def reset(self) -> VecEnvObs:
        """Resets every env (with the pending seeds and options, then forgets them).

        Returns:
            the observations, float32 (N, 4); :attr:`reset_infos` holds each env's info.
        """
        with self._lock:
            obs, infos = self._reset_envs(list(range(self.num_envs)), list(self._seeds), list(self._options))
        self.reset_infos = infos
        self._reset_seeds()
        self._reset_options()
        return obs

    def step(self, actions: np.ndarray) -> VecEnvStepReturn:
        """:meth:`step_async` then :meth:`step_wait`, as one call: threads sharing the env take
        turns, each stepping with its own actions."""
        with self._lock:
            return super().step(actions)

    def step_async(self, actions: np.ndarray) -> None:
        """Checks and stores the commanded currents (A), shape (N,) or (N, 1), finite.

        Raises:
            ValueError: wrong shape, not numbers, or not finite; nothing changes then.
        """
        self._actions = None
        with self._lock:
            self._actions = self._batch.check_actions(actions)

    def step_wait(self) -> VecEnvStepReturn:
        """Steps every env one control period with the actions of :meth:`step_async`."""
        with self._lock:
            return self._step_wait()

    def _step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() needs a successful step_async(actions) first")
        if not self._was_reset:
            raise RuntimeError("call reset() before step()")
        actions, self._actions = self._actions, None
        obs, rewards, terminated, truncated, info, final = self._batch.step(actions)
        dones = terminated | truncated
        state, current, force, time, diverged = info
        current, force, time, diverged = current.tolist(), force.tolist(), time.tolist(), diverged.tolist()
        time_limit = (truncated & ~terminated).tolist()
        infos: list[dict[str, Any]] = [
            {
                "state": state[i].copy(),
                "current": current[i],
                "force": force[i],
                "time": time[i],
                "diverged": diverged[i],
                "TimeLimit.truncated": time_limit[i],
            }
            for i in range(self.num_envs)
        ]
        if final is not None:
            mask, final_obs, final_info = final
            for i in np.flatnonzero(mask).tolist():
                # As DummyVecEnv: infos[i] is the ending step's, reset_infos[i] the new one's.
                self.reset_infos[i] = {key: infos[i][key] for key in _INFO_KEYS}
                infos[i].update(slot_info(final_info, i), terminal_observation=final_obs[i].copy())
        return obs, rewards.astype(np.float32), dones, infos

    def _reset_envs(
        self, indices: list[int], seeds: Sequence[Optional[int]], options: Sequence[Optional[dict]]
    ) -> tuple[np.ndarray, list[dict[str, Any]]]:
        """Resets the envs ``indices`` (seed and options per index); everything is checked
        before anything changes. Returns all envs' observations and the reset envs' infos."""
        native_options = []
        for opts in options:
            if opts and "reset_mask" in opts:
                raise ValueError("options['reset_mask'] is not supported by KrangVecEnv: reset() resets every env")
            native_options.append(check_options(opts, num_envs=1))
        n = self.num_envs
        # Env i is reseeded where it has a seed or was never seeded; the native generators
        # are seeded from the Gymnasium seeds in Rust, as the single env seeds its own (an
        # env never seeded and given no seed draws a fresh random Gymnasium seed).
        where = np.asarray(indices, dtype=np.intp)
        given = np.array([s is not None for s in seeds], dtype=bool)
        reseed = given | ~self._native_seeded[where]
        if reseed.any():
            values = fresh_gymnasium_seeds(len(where))
            values[given] = np.array([int(s) for s in seeds if s is not None], dtype=np.uint64)
            gymnasium_seeds = np.zeros(n, dtype=np.uint64)
            gymnasium_seeds[where[reseed]] = values[reseed]
            mask = np.zeros(n, dtype=bool)
            mask[where[reseed]] = True
            self._batch.seed_gymnasium(gymnasium_seeds, mask=mask)
            self._native_seeded |= mask
        if all(not o for o in native_options):
            reset_mask = None if len(indices) == n else _mask(n, indices)
            obs, info = self._batch.reset(mask=reset_mask)
            rows = {i: (obs, info) for i in indices}
        else:
            # Options may differ per env: one masked native reset per env (the generators are
            # per env, so the order does not matter).
            rows = {}
            for i, kwargs in zip(indices, native_options):
                rows[i] = self._batch.reset(mask=_mask(n, [i]), **kwargs)
            obs = rows[indices[-1]][0]
        infos = [slot_info(rows[i][1], i) for i in indices]
        self._was_reset = self._was_reset or len(indices) == n
        return obs, infos

    # ------------------------------------------------------------------------------------
    # Seeding, rendering, closing
    # ------------------------------------------------------------------------------------

    def seed(self, seed: Optional[int] = None) -> Sequence[Optional[int]]:
        """Sets the seeds of the next :meth:`reset`: env i gets ``seed + i`` (a random base
        seed when ``None``, as SB3 does). Returns the seeds."""
        check_seed(seed, self.num_envs)
        return super().seed(None if seed is None else int(seed))

    def get_images(self) -> Sequence[Optional[np.ndarray]]:
        """One RGB frame (H, W, 3) uint8 per env, or ``None`` per env without ``rgb_array``."""
        if self.render_mode != "rgb_array":
            import warnings

            warnings.warn(
                f"The render mode is {self.render_mode}, but this method assumes it is `rgb_array` to obtain images.",
                stacklevel=2,
            )
            return [None for _ in range(self.num_envs)]
        return [slot_frame(self._batch, i) for i in range(self.num_envs)]

    def render(self, mode: Optional[str] = None) -> Optional[np.ndarray]:
        """The envs' frames tiled into one RGB image (``VecEnv.render``); ``"human"`` shows it
        with OpenCV, as SB3 does."""
        return super().render(mode=mode)

    def close(self) -> None:
        """Nothing to release: the envs live in one native struct freed with this object."""
        self._closed = True

    def __copy__(self) -> KrangVecEnv:
        # The native batch is the envs' state: a shallow copy sharing it would step the original.
        return copy.deepcopy(self)

    # ------------------------------------------------------------------------------------
    # Attributes and methods of the "sub-envs"
    # ------------------------------------------------------------------------------------

    def _target_envs(self, indices: VecEnvIndices) -> list[_EnvView]:
        """The views of the envs ``indices`` targets (as ``DummyVecEnv._get_target_envs``)."""
        targets = [int(i) for i in self._get_indices(indices)]
        bad = [i for i in targets if not 0 <= i < self.num_envs]
        if bad:
            raise IndexError(f"env indices must be in 0..{self.num_envs - 1}, got {bad}")
        return [self._views[i] for i in targets]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """One value of ``attr_name`` per targeted env (see the class docstring).

        Raises:
            AttributeError: an attribute the envs do not have.
        """
        return [getattr(env, attr_name) for env in self._target_envs(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Sets ``attr_name`` to ``value`` on each targeted env (see the class docstring);
        ``render_mode`` is the batch's, set for all envs at once.

        Raises:
            AttributeError: a read-only attribute, or a name of the task or the plant.
            ValueError: ``render_mode`` for only some envs, or an unsupported mode.
        """
        targets = self._target_envs(indices)
        if attr_name == "render_mode":
            if len({env.index for env in targets}) != self.num_envs:
                raise ValueError("render_mode is shared by the batch: set it for all envs (indices=None)")
            self._set_render_mode(value)
            return
        for env in targets:
            setattr(env, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        """Calls ``method_name`` on each targeted env (see the class docstring); returns one
        result per env.

        Raises:
            AttributeError: a method the envs do not have.
        """
        results = []
        for env in self._target_envs(indices):
            method = getattr(env, method_name, None)
            if not callable(method):
                raise AttributeError(f"KrangVecEnv envs have no method {method_name!r}")
            results.append(method(*method_args, **method_kwargs))
        return results

    def env_is_wrapped(self, wrapper_class: type[gymnasium.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        """All ``False``: the envs are native, not Gymnasium envs with wrappers."""
        return [False for _ in self._target_envs(indices)]

    def _set_render_mode(self, value: Optional[str]) -> None:
        if value is not None and value not in _ENV_METADATA["render_modes"]:
            raise ValueError(f"render_mode must be 'rgb_array' or None, got {value!r}")
        self._render_mode = self.render_mode = value
        self.metadata = {**self.metadata, "render_modes": [] if value is None else ["human", "rgb_array"]}


class _EnvView:
    """Env ``index`` of a :class:`KrangVecEnv`, as ``get_attr``, ``set_attr`` and
    ``env_method`` see a sub-env: its attributes read from the native batch, its methods acting
    on that env alone. Attributes set on it that are neither its own nor the task's are kept,
    as on any Python env."""

    #: Names of the task and the plant: shared by the batch and fixed at construction.
    _FIXED = frozenset(KrangParams.fields) | frozenset(TASK_ARGUMENTS)

    def __init__(self, vec: KrangVecEnv, index: int):
        object.__setattr__(self, "_vec", vec)
        object.__setattr__(self, "index", index)

    @property
    def render_mode(self) -> Optional[str]:
        return self._vec._render_mode

    @property
    def params(self) -> KrangParams:
        """The true plant of the current episode."""
        return self._vec.batch.params(self.index)

    @property
    def state(self) -> np.ndarray:
        """The true state, float64 (4,)."""
        return self._vec.batch.state(self.index)

    @property
    def impulse(self) -> Optional[tuple[float, float, float]]:
        """The episode's kick ``(force_N, start_s, duration_s)``, or ``None``."""
        return self._vec.batch.impulse(self.index)

    @property
    def noise_std(self) -> np.ndarray:
        """The episode's measurement noise std per component, float64 (4,): the task's, or the
        one drawn from ``noise_std_range`` at reset."""
        return self._vec.batch.noise_std(self.index)

    @property
    def phi_bias(self) -> float:
        """The episode's bias on the measured phi, rad: the task's, or the one drawn from
        ``phi_bias_range`` at reset."""
        return self._vec.batch.phi_bias(self.index)

    @property
    def last_info(self) -> dict[str, Any]:
        return self._vec.batch.last_info(self.index)

    @property
    def task_config(self) -> Any:
        return self._vec.task_config

    @property
    def max_episode_steps(self) -> Optional[int]:
        return self._vec.task_config.max_episode_steps

    @property
    def observation_space(self) -> gymnasium.spaces.Box:
        return self._vec.observation_space

    @property
    def action_space(self) -> gymnasium.spaces.Box:
        return self._vec.action_space

    @property
    def metadata(self) -> dict[str, Any]:
        return copy.deepcopy(_ENV_METADATA)

    @property
    def spec(self) -> Optional[gymnasium.envs.registration.EnvSpec]:
        return self._vec.spec

    def render(self) -> Optional[np.ndarray]:
        """The env's frame, (H, W, 3) uint8, or ``None`` without ``rgb_array``."""
        return slot_frame(self._vec.batch, self.index) if self.render_mode == "rgb_array" else None

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Resets this env alone, with exactly this seed as ``Env.reset`` would; returns its
        ``(obs, info)`` and updates the VecEnv's ``reset_infos``."""
        check_seed(seed)
        with self._vec._lock:
            obs, (info,) = self._vec._reset_envs([self.index], [seed], [options])
        self._vec.reset_infos[self.index] = info
        return obs[self.index].copy(), info

    def get_wrapper_attr(self, name: str) -> Any:
        return getattr(self, name)

    def has_wrapper_attr(self, name: str) -> bool:
        return hasattr(self, name)

    def set_wrapper_attr(self, name: str, value: Any) -> None:
        if name == "render_mode":
            raise ValueError("render_mode is shared by the batch: set it with set_attr for all envs")
        setattr(self, name, value)

    def __getattr__(self, name: str) -> Any:
        # Only reached for names that are neither properties nor attributes set on the view.
        raise AttributeError(f"KrangVecEnv envs have no attribute {name!r}")

    def __setattr__(self, name: str, value: Any) -> None:
        if isinstance(getattr(type(self), name, None), property) or name == "index":
            raise AttributeError(
                f"{name!r} is read-only in KrangVecEnv: it is read from the native batch. Fix a "
                "plant, start or kick for the next reset with set_options({'params': ..., "
                "'initial_state': ..., 'impulse': ...})."
            )
        if name in self._FIXED:
            raise AttributeError(
                f"KrangVecEnv envs have no attribute {name!r} to set: the task and the plant are one "
                "config shared by the batch and fixed at construction. Build a new KrangVecEnv with "
                "other task arguments, or fix the next reset's plant with set_options({'params': "
                "KrangParams(...)})."
            )
        object.__setattr__(self, name, value)


def _mask(n: int, indices: Sequence[int]) -> list[bool]:
    mask = [False] * n
    for i in indices:
        mask[i] = True
    return mask


def _krang_spec(env_id: str) -> gymnasium.envs.registration.EnvSpec:
    try:
        spec = gymnasium.spec(env_id)
    except gymnasium.error.Error as error:
        from krang_env.envs.registration import VARIANTS

        raise ValueError(f"unknown env_id {env_id!r}; Krang ids: {sorted(VARIANTS)}") from error
    if spec.entry_point != _ENTRY_POINT:
        raise ValueError(f"env_id {env_id!r} is not a Krang environment (entry point {spec.entry_point!r})")
    return spec
