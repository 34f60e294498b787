"""Decisions held over control periods: a model trained with ``action_repeat = k`` decides every
k-th call and holds its current in between, the countdown carried in SB3's ``state`` slot.
"""

from __future__ import annotations

import warnings
from typing import Any, Callable, Optional

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: What a holding policy carries between calls in SB3's ``state`` slot: the held currents
#: ``(N, 1)`` and each env's countdown to its next decision.
HoldState = tuple[NDArray[np.float32], NDArray[np.int64]]


def observation_batch(observation: ArrayLike) -> tuple[NDArray[np.float64], bool]:
    """``observation`` as a batch ``(N, 4)`` of float64, and whether it was one ``(4,)``.

    Raises:
        ValueError: any other shape.
    """
    obs = np.asarray(observation, dtype=np.float64)
    single = obs.ndim == 1
    obs = obs.reshape(1, -1) if single else obs
    if obs.ndim != 2 or obs.shape[1] != 4:
        raise ValueError(f"observation must have shape (N, 4) or (4,), got {np.shape(observation)}")
    return obs, single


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
    obs, single = observation_batch(observation)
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
