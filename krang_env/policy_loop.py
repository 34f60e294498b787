"""The closed loop of a policy on a batch of envs: one ``predict`` call per control period for
every env at once, until every episode has ended. The evaluation harness and the robustness
searches both run their policies through it, so that a policy meets the same loop in both."""

from __future__ import annotations

from typing import Any, Callable, Optional, Protocol

import numpy as np
from numpy.typing import NDArray

__all__ = ["checked_actions", "run_policy"]


class VectorEnv(Protocol):
    """What the loop steps: a native vector env, or several stepped as one batch."""

    num_envs: int

    def step(self, actions: NDArray[np.float64]) -> tuple[Any, ...]: ...


def checked_actions(actions: Any, n: int) -> NDArray[np.float64]:
    """A policy's ``predict`` output as the ``(n, 1)`` currents to step ``n`` envs with.

    Raises:
        ValueError: not ``n`` actions, or a non-finite one.
    """
    a = np.asarray(actions, dtype=np.float64)
    if a.size != n:
        raise ValueError(f"policy.predict returned actions of shape {a.shape} for {n} observations; expected ({n}, 1)")
    a = a.reshape(n, 1)
    if not np.all(np.isfinite(a)):
        raise ValueError("policy.predict returned non-finite actions")
    return a


def run_policy(
    policy: Any,
    env: VectorEnv,
    obs: Any,
    steps: int,
    *,
    observation_filter: Optional[Callable[[NDArray[np.float64], NDArray[np.bool_]], NDArray[np.float64]]] = None,
    on_step: Optional[Callable[[NDArray[np.bool_], dict[str, Any]], None]] = None,
) -> NDArray[np.bool_]:
    """Runs ``policy`` on every env of ``env`` from the observations ``obs`` of its reset, for
    at most ``steps`` periods, and returns which episodes ended by termination (fell).

    The envs are not reset again (the env's autoreset is expected off): an env whose episode
    has ended keeps stepping with the others, and the policy sees zeros for it, so that its
    drift cannot reach the policy's state.

    Args:
        policy: anything with SB3's batched ``predict``; it gets float32 observations, its
            recurrent ``state`` back, ``episode_start`` true on the first call only, and
            ``deterministic=True``.
        env: the envs, stepped with the actions as float64 ``(N, 1)``.
        obs: the envs' first observations ``(N, 4)``.
        steps: the most periods.
        observation_filter: ``filter(observations float64, episode_start)`` applied to what
            the policy sees (e.g. :class:`krang_env.control.kalman.KalmanObservationFilter`).
        on_step: ``on_step(alive, info)`` after each step, ``alive`` marking the envs whose
            episode ran during it (the loop's own array: copy what is kept).

    Raises:
        ValueError: the policy's actions of the wrong size or not finite.
    """
    n = env.num_envs
    alive = np.ones(n, dtype=bool)
    fell = np.zeros(n, dtype=bool)
    episode_start = np.ones(n, dtype=bool)
    state = None
    for _ in range(steps):
        seen = np.array(obs, dtype=np.float32)
        seen[~alive] = 0.0
        if observation_filter is not None:
            seen = observation_filter(seen.astype(np.float64), episode_start).astype(np.float32)
        actions, state = policy.predict(seen, state=state, episode_start=episode_start, deterministic=True)
        obs, _, terminated, truncated, info = env.step(checked_actions(actions, n))
        if on_step is not None:
            on_step(alive, info)
        fell |= terminated & alive
        alive &= ~(terminated | truncated)
        episode_start = np.zeros(n, dtype=bool)
        if not alive.any():
            break
    return fell
