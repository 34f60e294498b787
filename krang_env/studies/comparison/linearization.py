"""Any policy's linearisation at upright: the effective gain and the closed loop it makes.

A learned balancer is a nonlinear map from observation to current; near upright it acts as
some linear feedback ``u ≈ -K_eff s``. Finding ``K_eff`` by central differences of ``predict``
and the eigenvalues of the discrete closed loop ``A_d - B_d K_eff`` (the exact zero-order-hold
model at the policy's decision period) puts a learned policy on the same axes as an LQR design:
how fast it brings each mode back and whether it stabilises at all. The differences are taken
about ``s = 0`` with a step small enough to stay far below the current limit and large enough
to be resolved in the float32 observations that policies see.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Optional

import numpy as np
from numpy.typing import NDArray

from krang_env._core import DEFAULT_CONTROL_PERIOD, KrangParams, discretize, linearize

__all__ = ["FD_STEPS", "Linearization", "linearize_policy"]

#: Central-difference steps per state component (rad, rad/s, m, m/s): a few thousand times
#: float32's resolution at 1, and for LQR (Q = I) a current of at most ~0.2 A.
FD_STEPS = (1e-3, 1e-3, 1e-3, 1e-3)


@dataclass(frozen=True)
class Linearization:
    """A policy's effective linear feedback at upright.

    Attributes:
        gains: ``K_eff`` (4,), with ``u ≈ -K_eff s`` (A per rad, rad/s, m, m/s).
        offset: the current at ``s = 0``, A (a bias the policy commands at upright).
        period: the period of the closed loop, s (the policy's decision period).
        eigenvalues: of ``A_d - B_d K_eff`` (4,), complex; the loop is stable when every
            modulus is below 1.
    """

    gains: NDArray[np.float64]
    offset: float
    period: float
    eigenvalues: NDArray[np.complex128]

    @property
    def stable(self) -> bool:
        """Every closed-loop eigenvalue inside the unit circle."""
        return bool(np.all(np.abs(self.eigenvalues) < 1.0))

    @property
    def continuous_eigenvalues(self) -> NDArray[np.complex128]:
        """``ln(z) / period``, 1/s: the continuous-time rates the discrete poles stand for."""
        logs: NDArray[np.complex128] = np.log(self.eigenvalues.astype(np.complex128))
        return logs / self.period

    @property
    def slowest_rate(self) -> float:
        """The largest real part of :attr:`continuous_eigenvalues`, 1/s (negative: stable)."""
        return float(np.max(self.continuous_eigenvalues.real))


def _decision_period(policy: Any, control_period: float) -> float:
    settings = getattr(policy, "settings", None)
    period = getattr(settings, "decision_period", None)
    if period is not None:
        return float(period)
    repeat = getattr(policy, "action_repeat", None)
    return control_period * int(repeat) if repeat else control_period


def linearize_policy(
    policy: Any,
    *,
    params: Optional[KrangParams] = None,
    control_period: float = DEFAULT_CONTROL_PERIOD,
    steps: tuple[float, float, float, float] = FD_STEPS,
) -> Linearization:
    """``policy``'s effective gain at upright by central differences of its ``predict``, and
    the closed loop with the plant ``params`` (nominal by default).

    Each observation is a fresh decision (``episode_start`` true), so a policy that holds its
    action over several periods is linearised as the map it applies at each of its decisions,
    and its closed loop is formed at its decision period.

    Raises:
        ValueError: a step that is not finite and > 0.
    """
    h = np.asarray(steps, dtype=np.float64)
    if h.shape != (4,) or not np.all(np.isfinite(h) & (h > 0)):
        raise ValueError(f"steps must be 4 finite values > 0, got {steps!r}")
    obs = np.zeros((9, 4))
    for j in range(4):
        obs[1 + 2 * j, j] = h[j]
        obs[2 + 2 * j, j] = -h[j]
    actions, _ = policy.predict(
        obs.astype(np.float32), state=None, episode_start=np.ones(9, dtype=bool), deterministic=True
    )
    u = np.asarray(actions, dtype=np.float64).reshape(9)
    if not np.all(np.isfinite(u)):
        raise ValueError("policy.predict returned non-finite actions")
    # The differences over the float32 steps actually applied, not the float64 ones asked for.
    applied = obs.astype(np.float32).astype(np.float64)
    gains = np.array(
        [-(u[1 + 2 * j] - u[2 + 2 * j]) / (applied[1 + 2 * j, j] - applied[2 + 2 * j, j]) for j in range(4)]
    )
    period = _decision_period(policy, control_period)
    A, B = linearize(params)
    Ad, Bd = discretize(A, B, period)
    eigenvalues = np.linalg.eigvals(Ad - Bd @ gains.reshape(1, 4))
    return Linearization(gains=gains, offset=float(u[0]), period=period, eigenvalues=eigenvalues)
