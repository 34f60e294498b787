"""The Kalman observation filter that :class:`~krang_env.control.policies.LQGPolicy` and the
evaluation share: the estimate of ``[phi, phidot]`` of section 4.9.1 (eq. 28) on a batch of
observations."""

from __future__ import annotations

from typing import Any, Optional

import numpy as np
from numpy.typing import NDArray

from krang_env._core import (
    KalmanBank,
)
from krang_env.checks import real_array
from krang_env.locking import Locked

__all__ = ["KalmanObservationFilter"]


class KalmanObservationFilter(Locked):
    """The Kalman filter of section 4.9.1 (eq. 28) on a batch of observations: ``phi`` and
    ``phidot`` replaced by their estimates, ``x`` and ``xdot`` passed as measured.

    One filter per env, in a native :class:`krang_env._core.KalmanBank` (model
    ``A = [[1, T_s], [0, 1]]``, both components measured). Each call is one control period:
    the filters predict one ``T_s`` and take the new measurement. A filter restarts from its
    measurement (estimate = measurement, ``P = I``) where ``episode_start`` is true; the first
    call, and any call whose batch size differs from the previous one, starts a new bank with
    every filter starting from its measurement. :class:`LQGPolicy` and the evaluation harness
    (for scenarios with ``observation_filter="kalman"``) both filter through this class.

    Args:
        sample_time: the filters' ``T_s``, s (the env's control period).
        process_noise: ``Q`` of the filter, (2, 2); ``None``: ``1e-3 I`` (eq. 28).
        measurement_noise: ``R`` of the filter, (2, 2); ``None``: ``I`` (eq. 28).

    Attributes:
        estimates: the last ``[phi_hat, phidot_hat]`` per env, (N, 2), or ``None`` before the
            first call (and after :meth:`reset`).
    """

    def __init__(
        self,
        sample_time: float,
        process_noise: Optional[NDArray[np.float64]] = None,
        measurement_noise: Optional[NDArray[np.float64]] = None,
    ):
        self.sample_time = sample_time
        self.process_noise = process_noise
        self.measurement_noise = measurement_noise
        # Fail now, not at the first call, on a sample time or covariances the filter rejects.
        KalmanBank(1, sample_time, process_noise, measurement_noise)
        self._bank: Optional[KalmanBank] = None
        self.estimates: Optional[NDArray[np.float64]] = None
        # One call at a time: threads sharing a policy take turns with its filters.
        self._init_lock()

    def reset(self) -> None:
        """Forget the filters: the next call starts every filter from its measurement."""
        with self._lock:
            self._bank = None
            self.estimates = None

    def _starts(self, episode_start: Any, n: int, new_bank: bool) -> list[bool]:
        if new_bank:
            return [True] * n
        if episode_start is None:
            return [False] * n
        starts = real_array("episode_start", episode_start) != 0
        if starts.ndim == 0:
            starts = np.full(n, bool(starts))
        starts = starts.reshape(-1)
        if starts.shape != (n,):
            raise ValueError(
                f"episode_start must be a bool or hold one bool per env ({n}), got shape {np.shape(episode_start)}"
            )
        return [bool(s) for s in starts]

    def __call__(self, observations: NDArray[np.float64], episode_start: Any = None) -> NDArray[np.float64]:
        """The observations ``(N, 4)`` float64 with ``phi`` and ``phidot`` filtered (a new
        array). ``episode_start``: a bool or one bool per env (SB3 convention), ``None`` for
        "no new episode".

        Raises:
            ValueError: ``episode_start`` of the wrong length.
        """
        n = observations.shape[0]
        with self._lock:
            bank = self._bank
            new_bank = bank is None or len(bank) != n
            starts = self._starts(episode_start, n, new_bank)
            if bank is None or new_bank:
                bank = self._bank = KalmanBank(n, self.sample_time, self.process_noise, self.measurement_noise)
            self.estimates = estimates = bank.track(np.ascontiguousarray(observations[:, :2]), starts)
        filtered = observations.copy()
        filtered[:, :2] = estimates
        return filtered
