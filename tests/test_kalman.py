"""KalmanFilter (section 4.9.1, eq. 28): defaults, noise reduction on a constant-rate signal,
convergence of the covariance to the steady state of the filter Riccati equation, the
predict/update/step/reset semantics, and argument validation."""

from __future__ import annotations

import numpy as np
import pytest

scipy_linalg = pytest.importorskip("scipy.linalg")

from krang_env import DEFAULT_CONTROL_PERIOD, KalmanFilter  # noqa: E402

# Eq. 28's noise covariances, the filter's defaults.
DEFAULT_Q = 1e-3 * np.eye(2)
DEFAULT_R = np.eye(2)

# With Q = 1e-3 I, R = I the steady-state gain averages over tens of samples: the modelled
# posterior std is ~0.18 of the measurement std, and on a truly constant-rate signal the
# actual error is ~0.13 of it. 0.3 is a loose bound any working filter clears and a
# pass-through (ratio 1) or a diverging filter does not.
NOISE_REDUCTION = 0.3

# Samples skipped before the error statistics: the covariance converges in a few hundred
# steps (see below), the estimate with it.
BURN_IN = 2_000

# Steps after which the covariance has converged: the Riccati recursion contracts
# geometrically, to ~1e-14 relative after 1000 steps at these settings.
STEADY_STATE_STEPS = 3_000

# The iterated covariance against scipy's DARE solution: both at rounding level, the
# iteration past its own rounding floor; 1e-10 relative is far below the 3% by which the
# prior and the posterior differ.
STEADY_STATE_RTOL = 1e-10

# One step computed by hand in float64 the same way: agreement to a few ulps.
HAND_TOL = 1e-14


def rel_err(got: np.ndarray, want: np.ndarray) -> float:
    return float(np.linalg.norm(got - want) / np.linalg.norm(want))


def steady_state(ts: float, q: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(prior, posterior) steady-state covariances. The filter Riccati equation is the control
    DARE of the dual pair (A^T, C^T); its solution is the prior P-; the posterior is
    P- - P- C^T (C P- C^T + R)^-1 C P-."""
    a = np.array([[1.0, ts], [0.0, 1.0]])
    c = np.eye(2)
    prior = scipy_linalg.solve_discrete_are(a.T, c.T, q, r)
    posterior = prior - prior @ c.T @ np.linalg.solve(c @ prior @ c.T + r, c @ prior)
    return prior, posterior


def test_defaults() -> None:
    kf = KalmanFilter()
    assert kf.sample_time == 0.002 == DEFAULT_CONTROL_PERIOD
    np.testing.assert_array_equal(kf.estimate, np.zeros(2))
    np.testing.assert_array_equal(kf.covariance, np.eye(2))  # P0 = I
    assert kf.estimate.shape == (2,) and kf.covariance.shape == (2, 2)
    assert "0.002" in repr(kf)


def test_first_step_by_hand_uses_eq28_defaults() -> None:
    """From x = 0, P = I: P- = A A^T + Q, gain G = P- (P- + R)^-1, estimate G z,
    posterior (I - G) P-. Pins Q = 1e-3 I and R = I."""
    kf = KalmanFilter()
    a = np.array([[1.0, 0.002], [0.0, 1.0]])
    prior = a @ a.T + DEFAULT_Q
    gain = prior @ np.linalg.inv(prior + DEFAULT_R)
    z = np.array([0.7, -1.3])
    np.testing.assert_allclose(kf.step(z), gain @ z, rtol=0, atol=HAND_TOL)
    np.testing.assert_allclose(kf.covariance, (np.eye(2) - gain) @ prior, rtol=0, atol=HAND_TOL)


def test_filter_reduces_noise_on_a_constant_rate_signal() -> None:
    rng = np.random.default_rng(2024)
    ts, rate, phi0, n = 0.002, 0.5, 0.1, 10_000
    kf = KalmanFilter(ts)
    t = np.arange(1, n + 1) * ts
    truth = np.column_stack([phi0 + rate * t, np.full(n, rate)])
    noise = rng.standard_normal((n, 2))  # std 1 on both phi (rad) and phidot (rad/s)
    estimates = np.array([kf.step(z) for z in truth + noise])
    assert estimates.shape == (n, 2)
    error_rms = np.sqrt(np.mean((estimates[BURN_IN:] - truth[BURN_IN:]) ** 2, axis=0))
    noise_rms = np.sqrt(np.mean(noise[BURN_IN:] ** 2, axis=0))
    print(f"filtered error rms {error_rms}, raw noise rms {noise_rms}")
    assert np.all(error_rms < NOISE_REDUCTION * noise_rms)
    # The filter tracks the ramp: no lag-induced bias beyond the noise floor.
    bias = np.abs(np.mean(estimates[BURN_IN:] - truth[BURN_IN:], axis=0))
    assert np.all(bias < 0.1)


@pytest.mark.parametrize(
    "ts,q,r",
    [
        (0.002, DEFAULT_Q, DEFAULT_R),
        (0.01, np.diag([1e-2, 2e-3]), np.array([[0.5, 0.1], [0.1, 2.0]])),
    ],
    ids=["eq28-defaults", "custom"],
)
def test_covariance_converges_to_the_dare_steady_state(ts: float, q: np.ndarray, r: np.ndarray) -> None:
    kf = KalmanFilter(ts, q, r)
    for _ in range(STEADY_STATE_STEPS):
        kf.step([0.0, 0.0])
    prior, posterior = steady_state(ts, q, r)
    assert rel_err(prior, posterior) > 1e4 * STEADY_STATE_RTOL  # the two are distinguishable
    # After step() (predict then update) the filter exposes the posterior covariance...
    assert rel_err(kf.covariance, posterior) < STEADY_STATE_RTOL
    # ... after predict() alone, the prior.
    kf.predict()
    assert rel_err(kf.covariance, prior) < STEADY_STATE_RTOL
    kf.update([0.0, 0.0])
    assert rel_err(kf.covariance, posterior) < STEADY_STATE_RTOL
    np.testing.assert_array_equal(kf.covariance, kf.covariance.T)


def test_step_is_predict_then_update_and_estimate_follows() -> None:
    rng = np.random.default_rng(3)
    a_filter, b_filter = KalmanFilter(0.005), KalmanFilter(0.005)
    for _ in range(50):
        z = rng.standard_normal(2)
        x = a_filter.step(z)
        b_filter.predict()
        b_filter.update(z)
        np.testing.assert_array_equal(x, b_filter.estimate)
        np.testing.assert_array_equal(a_filter.estimate, b_filter.estimate)
        np.testing.assert_array_equal(a_filter.covariance, b_filter.covariance)
    # predict() propagates the estimate by the constant-rate model.
    before = b_filter.estimate
    b_filter.predict()
    np.testing.assert_allclose(b_filter.estimate, [before[0] + 0.005 * before[1], before[1]], rtol=1e-15)


def test_reset_restores_the_initial_covariance_and_sets_the_estimate() -> None:
    kf = KalmanFilter()
    for z in ([1.0, 2.0], [0.5, -1.0]):
        kf.step(z)
    kf.reset()
    np.testing.assert_array_equal(kf.estimate, np.zeros(2))
    np.testing.assert_array_equal(kf.covariance, np.eye(2))
    kf.reset([0.3, -0.2])
    np.testing.assert_array_equal(kf.estimate, [0.3, -0.2])
    np.testing.assert_array_equal(kf.covariance, np.eye(2))
    # A reset filter behaves as a new one started there.
    fresh = KalmanFilter()
    fresh.reset([0.3, -0.2])
    np.testing.assert_array_equal(kf.step([0.4, 0.0]), fresh.step([0.4, 0.0]))


def error_text(info: pytest.ExceptionInfo[BaseException]) -> str:
    """The message plus any notes (PyO3 notes which argument failed to convert)."""
    return " ".join([str(info.value), *getattr(info.value, "__notes__", [])])


@pytest.mark.parametrize("ts", [0.0, -0.002, np.nan, np.inf])
def test_invalid_sample_time(ts: float) -> None:
    with pytest.raises(ValueError, match="sample_time"):
        KalmanFilter(ts)


BAD_COVARIANCES = {
    "asymmetric": [[1.0, 0.5], [0.0, 1.0]],
    "indefinite": [[1.0, 2.0], [2.0, 1.0]],
    "negative": [[-1e-3, 0.0], [0.0, -1e-3]],
    "nan": [[np.nan, 0.0], [0.0, 1.0]],
    "wrong shape": np.eye(3),
    "vector": [1.0, 1.0],
}


@pytest.mark.parametrize("case", list(BAD_COVARIANCES))
@pytest.mark.parametrize("name", ["process_noise", "measurement_noise"])
def test_invalid_noise_covariances(name: str, case: str) -> None:
    with pytest.raises(ValueError) as info:
        KalmanFilter(**{name: BAD_COVARIANCES[case]})
    assert name in error_text(info)


def test_singular_noise_is_allowed_for_process_only() -> None:
    singular = [[1.0, 0.0], [0.0, 0.0]]
    KalmanFilter(process_noise=singular)  # positive semidefinite is enough for Q
    with pytest.raises(ValueError, match="measurement_noise"):
        KalmanFilter(measurement_noise=singular)  # R must be positive definite


@pytest.mark.parametrize("bad", [[1.0], [1.0, 2.0, 3.0], [[1.0, 2.0], [3.0, 4.0]], [np.nan, 0.0], [0.0, np.inf]])
def test_invalid_measurements_and_initial_estimates(bad) -> None:
    kf = KalmanFilter()
    for method, name in ((kf.step, "z"), (kf.update, "z"), (kf.reset, "x0")):
        with pytest.raises(ValueError) as info:
            method(bad)
        assert f"{name} " in error_text(info), error_text(info)
    # A rejected call leaves the filter untouched.
    np.testing.assert_array_equal(kf.estimate, np.zeros(2))
    np.testing.assert_array_equal(kf.covariance, np.eye(2))
