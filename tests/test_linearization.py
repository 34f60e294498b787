"""A policy's linearisation at upright (krang_env.studies.comparison.linearization) against the
designs whose gain and closed loop are known."""

from __future__ import annotations

import numpy as np
import pytest

import krang_env
from krang_env.control.policies import GainPolicy, LQRPolicy
from krang_env.learned import HeldPolicy
from krang_env.studies.comparison.linearization import linearize_policy


def _sorted(z):
    return np.sort_complex(np.asarray(z, dtype=np.complex128))


def test_an_lqr_policy_linearises_to_its_own_gain_and_closed_loop():
    policy = LQRPolicy()
    lin = linearize_policy(policy)
    np.testing.assert_allclose(lin.gains, policy.gains, rtol=1e-5)
    assert abs(lin.offset) < 1e-6 and lin.period == pytest.approx(0.002)
    A, B = krang_env.linearize()
    Ad, Bd = krang_env.discretize(A, B, 0.002)
    _, _, E = krang_env.dlqr(Ad, Bd, np.eye(4), 1.0)
    np.testing.assert_allclose(_sorted(lin.eigenvalues), _sorted(E), atol=1e-7)
    assert lin.stable and lin.slowest_rate < 0.0


def test_a_gain_without_the_tilt_loop_is_unstable():
    lin = linearize_policy(GainPolicy([0.0, 0.0, 0.0, 0.0]))
    np.testing.assert_array_equal(lin.gains, 0.0)
    # The open loop's unstable pole: e^(3.27 T) at T = 2 ms.
    assert not lin.stable
    assert lin.slowest_rate == pytest.approx(3.2718, abs=1e-3)


class _Affine:
    """u = -K s + c: a bias at upright."""

    def __init__(self, gains, offset):
        self.gains, self.offset = np.asarray(gains, dtype=np.float64), offset

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(observation, dtype=np.float64)
        return (self.offset - obs @ self.gains).astype(np.float32).reshape(-1, 1), state


def test_the_offset_and_the_gain_separate():
    K = LQRPolicy().gains
    lin = linearize_policy(_Affine(K, -3.0))
    assert lin.offset == pytest.approx(-3.0)
    np.testing.assert_allclose(lin.gains, K, rtol=1e-4)


def test_a_held_policy_closes_its_loop_at_its_decision_period():
    held = HeldPolicy(LQRPolicy(control_period=0.02), 10)
    lin = linearize_policy(held)
    assert lin.period == pytest.approx(0.02)
    A, B = krang_env.linearize()
    Ad, Bd = krang_env.discretize(A, B, 0.02)
    _, _, E = krang_env.dlqr(Ad, Bd, np.eye(4), 1.0)
    np.testing.assert_allclose(_sorted(lin.eigenvalues), _sorted(E), atol=1e-6)


@pytest.mark.parametrize("steps", [(0.0, 1e-3, 1e-3, 1e-3), (1e-3,) * 3, (np.nan, 1e-3, 1e-3, 1e-3)])
def test_bad_steps_are_refused(steps):
    with pytest.raises(ValueError, match="steps"):
        linearize_policy(LQRPolicy(), steps=steps)
