"""Accuracy of ``simulate``'s fixed-step RK4 against an adaptive high-order reference
(scipy's DOP853) of the same sampled-data closed loop, the exact application of an impulse
window off the control grid, and current saturation."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Callable

import numpy as np
import pytest

scipy_integrate = pytest.importorskip("scipy.integrate")

from krang_env import DEFAULT_CONTROL_PERIOD, KrangParams, linearize, lqr, simulate  # noqa: E402

# The accuracy the default substep must reach: 20 s of closed loop within 1e-6 rad
# of the reference everywhere. (Measured: ~1e-13 rad, the reference's own error level.)
PHI_TOL = 1e-6  # rad

# Reference integrator settings: DOP853 at these tolerances is accurate to ~1e-11 over a
# 2 ms period, far below PHI_TOL, so any disagreement above PHI_TOL is simulate's error.
REF_RTOL = 1e-10
REF_ATOL = 1e-12

MAX_CURRENT = 50.0  # A, the report's limit (section 4.3)
DURATION = 20.0  # s

# Currents are compared with what u = -K s gives on the recorded state; numpy's dot and the
# core's may round differently, by ulps of the terms (|K s| ~ 100 A).
CURRENT_ATOL = 1e-9  # A

REPORT_GAINS = np.array([-225.8715, -70.5301, 0.0, -7.8310])  # section 4.2, no position gain


def make_rhs(p: KrangParams, current: float, force: float) -> Callable[[float, Sequence[float]], list[float]]:
    """Eq. 19 (the listing's ``invPendulumOnCartFext.m``, ``m*I^2`` read as ``m*l^2``) with the
    current and force held: scalar math for speed, independent of ``krang_env.dynamics``."""
    m, M, b, inertia, g, l = p.body_mass, p.wheel_mass, p.viscous_friction, p.body_inertia, p.gravity, p.com_height
    kf, r, iw, im, eta = p.torque_per_amp, p.wheel_radius, p.wheel_inertia, p.rotor_inertia, p.gear_ratio
    wheel = (m + M) * r + iw / r + eta**2 * im / r
    body = m * l * l + inertia + eta**2 * im
    rotor = eta**2 * im

    def rhs(_t: float, x: Sequence[float]) -> list[float]:
        s, c = math.sin(x[0]), math.cos(x[0])
        coupling = m * l * c - rotor / r
        delta = wheel * body - r * coupling * coupling
        body_rhs = -kf * current + b * x[3] + force * l + m * g * l * s
        wheel_rhs = kf * current - b * x[3] + force * r * c + m * r * l * x[1] * x[1] * s
        phi_acc = (wheel * body_rhs - coupling * wheel_rhs) / delta
        x_acc = (-(m * r * l * c - rotor) * body_rhs + body * wheel_rhs) / delta
        return [x[1], phi_acc, x[3], x_acc]

    return rhs


def reference_trajectory(
    x0: Sequence[float],
    duration: float,
    gains: np.ndarray,
    *,
    period: float = DEFAULT_CONTROL_PERIOD,
    max_current: float | None = MAX_CURRENT,
    impulse: tuple[float, float, float] | None = None,
    split_impulse: bool = True,
    p: KrangParams | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The sampled-data loop by solve_ivp, period by period: u = clip(-K s(t_k)) held over
    [t_k, t_k + T) (zero-order hold); the force piecewise constant, each period split at the
    impulse window's edges (or, with ``split_impulse=False``, the force of the period's start
    held over the whole period: the wrong answer, to show the split matters)."""
    p = p or KrangParams()
    steps = math.ceil(duration / period - 1e-9)
    x = np.asarray(x0, dtype=float)
    states, currents = [x.copy()], []
    for k in range(steps):
        t0, t1 = k * period, (k + 1) * period
        u = float(-gains @ x)
        if max_current is not None:
            u = min(max(u, -max_current), max_current)
        currents.append(u)
        edges = [t0, t1]
        if impulse is not None and split_impulse:
            edges = sorted({t0, t1, *(t for t in (impulse[1], impulse[1] + impulse[2]) if t0 < t < t1)})
        for a, b in zip(edges[:-1], edges[1:]):
            probe = 0.5 * (a + b) if split_impulse else t0
            force = impulse[0] if impulse is not None and impulse[1] <= probe < impulse[1] + impulse[2] else 0.0
            sol = scipy_integrate.solve_ivp(
                make_rhs(p, u, force), (a, b), x, method="DOP853", rtol=REF_RTOL, atol=REF_ATOL
            )
            assert sol.success, sol.message
            x = sol.y[:, -1]
        states.append(x.copy())
    return np.array(states), np.array(currents)


@pytest.fixture(scope="module")
def lqr_gains() -> np.ndarray:
    k, _, _ = lqr(*linearize(), np.eye(4), 1)
    return k[0]


CASES = {
    "tilt 0.2 rad": ([0.2, 0.0, 0.0, 0.0], None),
    "2000 N impulse": ([0.0, 0.0, 0.0, 0.0], (2000.0, 0.0, 0.1)),
    "9000 N impulse (saturates)": ([0.0, 0.0, 0.0, 0.0], (9000.0, 0.0, 0.1)),
}


@pytest.mark.parametrize("case", list(CASES))
def test_rk4_with_default_substeps_matches_dop853(case: str, lqr_gains: np.ndarray) -> None:
    x0, impulse = CASES[case]
    sim = simulate(x0, DURATION, gains=lqr_gains, max_current=MAX_CURRENT, impulse=impulse)
    ref_states, ref_currents = reference_trajectory(x0, DURATION, lqr_gains, impulse=impulse)
    assert sim.states.shape == ref_states.shape
    phi_error = np.abs(sim.states[:, 0] - ref_states[:, 0]).max()
    state_error = np.abs(sim.states - ref_states).max(axis=0)
    print(f"{case}: max |phi error| {phi_error:.3e} rad; per component {state_error}")
    assert phi_error < PHI_TOL
    # The same currents were applied (the feedback saw the same states).
    np.testing.assert_allclose(sim.currents, ref_currents, rtol=0, atol=1e-6)
    assert np.abs(sim.currents).max() <= MAX_CURRENT
    if "saturates" in case:
        assert np.abs(sim.currents).max() == MAX_CURRENT


def test_impulse_off_the_control_grid_is_applied_over_exactly_its_window(lqr_gains: np.ndarray) -> None:
    period, force = 0.03, 2000.0
    impulse = (force, 0.0, 0.1)  # 0.1 s = 3 1/3 periods of 30 ms
    duration = 3.0
    sim = simulate([0.0, 0.0, 0.0, 0.0], duration, gains=lqr_gains, control_period=period, impulse=impulse)
    assert sim.forces.shape == (100,)
    np.testing.assert_allclose(sim.forces[:3], force, rtol=1e-12)
    # The 4th period [0.09, 0.12) holds the force for 10 of its 30 ms.
    assert sim.forces[3] == pytest.approx(force / 3, rel=1e-9)
    assert np.all(sim.forces[4:] == 0.0)
    ref, _ = reference_trajectory([0.0] * 4, duration, lqr_gains, period=period, impulse=impulse)
    error = np.abs(sim.states[:, 0] - ref[:, 0]).max()
    print(f"off-grid impulse: max |phi error| {error:.3e} rad")
    assert error < PHI_TOL
    # The test can tell: holding the force over the whole 4th period is far off.
    naive, _ = reference_trajectory([0.0] * 4, duration, lqr_gains, period=period, impulse=impulse, split_impulse=False)
    assert np.abs(naive[:, 0] - ref[:, 0]).max() > 100 * PHI_TOL


def test_impulse_window_inside_one_period() -> None:
    """A 1 ms kick in the middle of a 10 ms period, no control: the period's mean force is a
    tenth of the kick and the state matches the exactly split reference."""
    period, impulse = 0.01, (3000.0, 0.0525, 0.001)
    sim = simulate([0.0] * 4, 0.2, control_period=period, impulse=impulse, max_current=None)
    expected = np.zeros(20)
    expected[5] = 300.0
    np.testing.assert_allclose(sim.forces, expected, rtol=1e-9, atol=1e-9)
    ref, _ = reference_trajectory([0.0] * 4, 0.2, np.zeros(4), period=period, impulse=impulse, max_current=None)
    np.testing.assert_allclose(sim.states, ref, rtol=0, atol=PHI_TOL)


@pytest.fixture(scope="module")
def kicked() -> dict[str, object]:
    kick = (9000.0, 0.0, 0.1)
    return {
        "saturated": simulate([0.0] * 4, 5.0, gains=REPORT_GAINS, impulse=kick, max_current=MAX_CURRENT),
        "free": simulate([0.0] * 4, 5.0, gains=REPORT_GAINS, impulse=kick, max_current=None),
    }


def test_saturation_bounds_the_current_and_is_reached(kicked: dict) -> None:
    sim = kicked["saturated"]
    currents = np.abs(sim.currents)
    assert currents.max() <= MAX_CURRENT
    assert currents.max() == MAX_CURRENT, "a 9000 N kick must drive the current into the limit"
    assert np.count_nonzero(currents == MAX_CURRENT) >= 2
    # The applied current is the clipped feedback on the state at the start of each period.
    commanded = -(sim.states[:-1] @ REPORT_GAINS)
    np.testing.assert_allclose(sim.currents, np.clip(commanded, -MAX_CURRENT, MAX_CURRENT), rtol=0, atol=CURRENT_ATOL)
    assert np.abs(commanded).max() > MAX_CURRENT


def test_without_saturation_the_current_exceeds_the_limit(kicked: dict) -> None:
    sim = kicked["free"]
    peak = np.abs(sim.currents).max()
    print(f"unsaturated peak current after a 9000 N kick: {peak:.2f} A")
    assert peak > MAX_CURRENT
    np.testing.assert_allclose(sim.currents, -(sim.states[:-1] @ REPORT_GAINS), rtol=0, atol=CURRENT_ATOL)
    # Saturation lets the body lean further (section 4.3).
    assert np.abs(kicked["saturated"].states[:, 0]).max() > np.abs(sim.states[:, 0]).max()
