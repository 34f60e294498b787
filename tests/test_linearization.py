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


def _history_policy(weights):
    """A learned policy that sees its latest ``len(weights)`` observations (oldest first)
    through one linear layer: u = 50 A · Σ_i s_{t-i} · weights[k-1-i], no normalisation."""
    import dataclasses

    from krang_env.learned import LearnedPolicy, NumpyActor, read_settings, shipped_model_path

    k = len(weights)
    w = np.concatenate([np.asarray(block, dtype=np.float64) for block in weights]).astype(np.float32).reshape(4 * k, 1)
    # The shipped TD3's settings (50 A per unit action) without its normalisation.
    shipped = read_settings(shipped_model_path("td3"))
    assert shipped.action_scale == 50.0
    settings = dataclasses.replace(shipped, obs_mean=None, obs_var=None, observation_history=k)
    return LearnedPolicy(None, settings, actor=NumpyActor([("linear", w, np.zeros(1, dtype=np.float32))]))


def test_a_history_policy_acting_on_its_newest_observation_is_that_gain():
    K = LQRPolicy().gains
    lin = linearize_policy(_history_policy([np.zeros(4), np.zeros(4), -K / 50.0]))
    np.testing.assert_allclose(lin.gains, K, rtol=1e-4)
    A, B = krang_env.linearize()
    Ad, Bd = krang_env.discretize(A, B, 0.002)
    _, _, E = krang_env.dlqr(Ad, Bd, np.eye(4), 1.0)
    # The LQR's poles, and one pole at 0 per delayed copy of the state that nothing reads.
    assert lin.eigenvalues.shape == (12,)
    np.testing.assert_allclose(_sorted(lin.eigenvalues), _sorted(np.concatenate([E, np.zeros(8)])), atol=1e-4)


def test_a_history_policy_acting_on_its_oldest_observation_closes_a_delayed_loop():
    # u_t = -K s_{t-2}: the loop s_{t+1} = A_d s_t - B_d K s_{t-2}, whose poles solve
    # det(z^3 I - z^2 A_d + B_d K) = 0.
    K = LQRPolicy().gains
    lin = linearize_policy(_history_policy([-K / 50.0, np.zeros(4), np.zeros(4)]))
    np.testing.assert_allclose(lin.gains, K, rtol=1e-4)
    A, B = krang_env.linearize()
    Ad, Bd = krang_env.discretize(A, B, 0.002)
    BK = np.asarray(Bd).reshape(4, 1) @ np.asarray(lin.gains).reshape(1, 4)
    for z in lin.eigenvalues:
        m = z**3 * np.eye(4) - z**2 * Ad + BK
        assert abs(np.linalg.det(m)) < 1e-6 * max(1.0, abs(z) ** 12), z
    # Two periods (4 ms) of delay on the LQR's gain leave it stable (it holds 207 ms).
    assert lin.eigenvalues.shape == (12,) and lin.stable


def test_a_pole_at_zero_is_an_infinitely_fast_rate_without_a_warning():
    import warnings

    K = LQRPolicy().gains
    lin = linearize_policy(_history_policy([np.zeros(4), -K / 50.0]))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rates = lin.continuous_eigenvalues
    assert np.count_nonzero(np.isneginf(rates.real)) == np.count_nonzero(lin.eigenvalues == 0) > 0
    lqr = linearize_policy(LQRPolicy())
    assert np.isfinite(lin.slowest_rate) and lin.slowest_rate == pytest.approx(lqr.slowest_rate)
