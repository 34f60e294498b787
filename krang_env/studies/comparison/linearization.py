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
        gains: ``K_eff`` (4,), with ``u ≈ -K_eff s`` (A per rad, rad/s, m, m/s); for a policy
            that sees its latest k observations, the gain on a state held over all of them,
            ``Σ_i K_i``.
        offset: the current at ``s = 0``, A (a bias the policy commands at upright).
        period: the period of the closed loop, s (the policy's decision period).
        eigenvalues: of ``A_d - B_d K_eff`` (4,), complex; the loop is stable when every
            modulus is below 1. With an observation history of k, of the loop over the state
            and its k − 1 delayed copies (4k), ``s_{t+1} = A_d s_t − B_d Σ_i K_i s_{t−i}``.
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
        """``ln(z) / period``, 1/s: the continuous-time rates the discrete poles stand for; a
        pole at 0 (a delayed copy of the state that nothing reads, in a history policy's
        loop) is a rate of −inf."""
        z = self.eigenvalues.astype(np.complex128)
        zero = z == 0
        with np.errstate(divide="ignore", invalid="ignore"):
            logs: NDArray[np.complex128] = np.log(np.where(zero, 1.0 + 0.0j, z)).astype(np.complex128) / self.period
        logs[zero] = complex(-np.inf, 0.0)
        return logs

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
    and its closed loop is formed at its decision period. A learned policy that sees its
    latest k observations (``settings.observation_history``) is differenced in each of them,
    through the history it keeps in ``predict``'s state (:class:`~krang_env.learned.LearnedPolicy`),
    and its loop carries the k − 1 delayed states.

    Raises:
        ValueError: a step that is not finite and > 0.
    """
    h = np.asarray(steps, dtype=np.float64)
    if h.shape != (4,) or not np.all(np.isfinite(h) & (h > 0)):
        raise ValueError(f"steps must be 4 finite values > 0, got {steps!r}")
    k = int(getattr(getattr(policy, "settings", None), "observation_history", 1))
    # Row 0 the origin, then for each observation of the history (age 0 the newest, at the
    # end), each component and each sign, that one step: rows 1 + 8 age + 2 j + (0 | 1).
    steps_in = np.zeros((k, 4, 2, k, 4))
    for age in range(k):
        for j in range(4):
            steps_in[age, j, :, k - 1 - age, j] = (h[j], -h[j])
    seen = np.concatenate([np.zeros((1, k, 4)), steps_in.reshape(8 * k, k, 4)]).astype(np.float32)
    n = seen.shape[0]
    if k == 1:
        actions, _ = policy.predict(seen[:, 0], state=None, episode_start=np.ones(n, dtype=bool), deterministic=True)
    else:
        # The state as predict keeps it, oldest first, one step behind: predict shifts it by
        # one observation and appends the one it is given.
        behind = np.roll(seen.reshape(n, 4 * k), 4, axis=1)
        actions, _ = policy.predict(
            seen[:, -1], state=behind, episode_start=np.zeros(n, dtype=bool), deterministic=True
        )
    u = np.asarray(actions, dtype=np.float64).reshape(n)
    if not np.all(np.isfinite(u)):
        raise ValueError("policy.predict returned non-finite actions")
    # The differences over the float32 steps actually applied, not the float64 ones asked for:
    # each step and its negation, 2 h_j apart.
    applied = h.astype(np.float32).astype(np.float64)
    pairs = u[1:].reshape(k, 4, 2)
    each = -(pairs[..., 0] - pairs[..., 1]) / (2.0 * applied)
    period = _decision_period(policy, control_period)
    A, B = linearize(params)
    Ad, Bd = discretize(A, B, period)
    # The loop over (s_t, s_{t-1}, ..., s_{t-k+1}): the plant's row, then the delays.
    loop = np.zeros((4 * k, 4 * k))
    loop[:4, :4] = Ad
    loop[:4] -= Bd @ each.reshape(1, 4 * k)
    loop[4:, :-4] = np.eye(4 * (k - 1))
    eigenvalues = np.linalg.eigvals(loop).astype(np.complex128)
    return Linearization(gains=each.sum(axis=0), offset=float(u[0]), period=period, eigenvalues=eigenvalues)
