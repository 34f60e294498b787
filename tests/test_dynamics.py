"""The plant: ``dynamics`` against an independent implementation of eq. 19, ``linearize``
against finite differences and the report's section-3.3 matrix, and ``energy`` (conservation,
dissipation and the power balance)."""

from __future__ import annotations

import numpy as np
import pytest

from krang_env import KrangParams, dynamics, energy, linearize, simulate

# Eq. 19 evaluated two ways in float64 (different but equivalent groupings): the results
# agree to a few ulps of the largest term; 1e-12 relative to that scale leaves a wide margin
# while any wrong term (a sign, a missing factor) is O(1) off.
EQ19_RTOL = 1e-12

# Central differences with step h: truncation ~h^2 |f'''| ~ 1e-11 and rounding
# ~eps |f| / h ~ 1e-9 here, so 1e-7 (relative to max(1, |entry|)) separates a correct
# Jacobian from a wrong one (errors of order 1e-2 and up) with room to spare.
FD_STEP = 1e-6
FD_TOL = 1e-7

# The section-3.3 matrix computed from the same parameters by a different grouping of the
# same arithmetic: agreement to rounding.
LINEAR_RTOL = 1e-13

# RK4 with 1 ms substeps conserves energy over 20 s of full swings to ~1e-11 relative
# (truncation error ~h^4); 1e-8 leaves three orders of margin and still fails for any
# integrator or right-hand side that does not conserve energy (a low-order method, a wrong
# term in eq. 19 or in the energy).
ENERGY_DRIFT_RTOL = 1e-8

# The power balance dE/dt = (K_f u - tau_f)(xdot/r - phidot) + F (xdot cos phi + l phidot),
# evaluated at one state: exact up to rounding of the terms (relative to their magnitude).
POWER_RTOL = 1e-12

# The trapezoid rule over 2 ms samples integrates the friction power to ~1e-6 relative;
# 1e-3 of the energy lost is far above that and far below a missing or doubled friction term.
FRICTION_WORK_RTOL = 1e-3

DURATION = 20.0  # s


def listing_params(p: KrangParams) -> tuple[float, ...]:
    """The globals of the report's listing, ``m b g M l I TorquePerAmp Iw Im eta r``."""
    return (
        p.body_mass,
        p.viscous_friction,
        p.gravity,
        p.wheel_mass,
        p.com_height,
        p.body_inertia,
        p.torque_per_amp,
        p.wheel_inertia,
        p.rotor_inertia,
        p.gear_ratio,
        p.wheel_radius,
    )


def eq19_reference(x: np.ndarray, u: float, fext: float, p: KrangParams) -> tuple[np.ndarray, float]:
    """``invPendulumOnCartFext.m`` of section 4 in numpy, with ``m*I^2`` read as ``m*l^2``
    (the typo in ``del``), viscous friction ``b x4`` only. Returns the derivative and the
    magnitude of its largest term (the scale rounding errors refer to)."""
    m, b, g, M, l, I, tpa, Iw, Im, eta, r = listing_params(p)
    x1, x2, _, x4 = x
    wheel = (m + M) * r + Iw / r + eta**2 * Im / r
    body = m * l**2 + I + eta**2 * Im
    delta = wheel * body - r * (m * l * np.cos(x1) - eta**2 * Im / r) ** 2
    body_rhs = -tpa * u + b * x4 + fext * l + m * g * l * np.sin(x1)
    wheel_rhs = tpa * u - b * x4 + fext * r * np.cos(x1) + m * r * l * x2**2 * np.sin(x1)
    phi_acc_terms = np.array([wheel * body_rhs, -(m * l * np.cos(x1) - eta**2 * Im / r) * wheel_rhs]) / delta
    x_acc_terms = np.array([-(m * r * l * np.cos(x1) - eta**2 * Im) * body_rhs, body * wheel_rhs]) / delta
    xdot = np.array([x2, phi_acc_terms.sum(), x4, x_acc_terms.sum()])
    scale = max(np.abs(phi_acc_terms).max(), np.abs(x_acc_terms).max(), abs(x2), abs(x4), 1.0)
    return xdot, scale


def random_params(rng: np.random.Generator) -> KrangParams:
    """Defaults with every physical field scaled by a factor in [0.5, 1.5] (Coulomb off)."""
    base = KrangParams()
    changes = {
        name: getattr(base, name) * rng.uniform(0.5, 1.5)
        for name in KrangParams.fields
        if name not in ("coulomb_kinetic", "coulomb_static")
    }
    return KrangParams(**changes)


def random_case(rng: np.random.Generator) -> tuple[np.ndarray, float, float]:
    state = rng.uniform([-np.pi, -6.0, -10.0, -4.0], [np.pi, 6.0, 10.0, 4.0])
    return state, float(rng.uniform(-80.0, 80.0)), float(rng.uniform(-9000.0, 9000.0))


@pytest.mark.parametrize("seed", range(4))
def test_dynamics_matches_eq19_with_default_params(seed: int) -> None:
    rng = np.random.default_rng(seed)
    p = KrangParams()
    for _ in range(50):
        state, u, force = random_case(rng)
        expected, scale = eq19_reference(state, u, force, p)
        got = dynamics(state, u, force)
        assert got.shape == (4,) and got.dtype == np.float64
        np.testing.assert_allclose(got, expected, rtol=0, atol=EQ19_RTOL * scale)
        # params=None, the explicit defaults and a (1, 4) state mean the same.
        np.testing.assert_array_equal(dynamics(state, u, force, p), got)
        np.testing.assert_array_equal(dynamics(state.reshape(1, 4), u, force=force), got)


@pytest.mark.parametrize("seed", range(4))
def test_dynamics_matches_eq19_with_random_params(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    for _ in range(25):
        p = random_params(rng)
        state, u, force = random_case(rng)
        expected, scale = eq19_reference(state, u, force, p)
        np.testing.assert_allclose(dynamics(state, u, force, p), expected, rtol=0, atol=EQ19_RTOL * scale)


def test_dynamics_signs_and_equilibrium() -> None:
    np.testing.assert_array_equal(dynamics([0.0, 0.0, 0.0, 0.0], 0.0), np.zeros(4))
    # Gravity tips a forward-leaning body further forward.
    assert dynamics([0.1, 0.0, 0.0, 0.0], 0.0)[1] > 0
    # A positive current drives the wheel toward +x and pushes the body back.
    d = dynamics([0.0, 0.0, 0.0, 0.0], 10.0)
    assert d[3] > 0 and d[1] < 0
    # Hanging straight down (phi = pi) is an equilibrium too.
    np.testing.assert_allclose(dynamics([np.pi, 0.0, 0.0, 0.0], 0.0), np.zeros(4), atol=1e-12)
    # Default force is 0.
    np.testing.assert_array_equal(dynamics([0.3, 0.1, 0.0, 0.2], 5.0), dynamics([0.3, 0.1, 0.0, 0.2], 5.0, 0.0))


@pytest.mark.parametrize(
    "params",
    [KrangParams(), KrangParams(viscous_friction=2.5, body_mass=100.0, com_height=0.4)],
    ids=["defaults", "modified"],
)
def test_linearize_matches_central_differences(params: KrangParams) -> None:
    a, b = linearize(params)
    assert a.shape == (4, 4) and b.shape == (4, 1)
    rest = np.zeros(4)
    fd_a = np.empty((4, 4))
    for j in range(4):
        step = np.zeros(4)
        step[j] = FD_STEP
        fd_a[:, j] = (dynamics(rest + step, 0.0, 0.0, params) - dynamics(rest - step, 0.0, 0.0, params)) / (2 * FD_STEP)
    fd_b = (dynamics(rest, FD_STEP, 0.0, params) - dynamics(rest, -FD_STEP, 0.0, params)) / (2 * FD_STEP)
    np.testing.assert_array_less(np.abs(fd_a - a), FD_TOL * np.maximum(1.0, np.abs(a)))
    np.testing.assert_array_less(np.abs(fd_b - b[:, 0]), FD_TOL * np.maximum(1.0, np.abs(b[:, 0])))


def section_3_3_matrices(p: KrangParams) -> tuple[np.ndarray, np.ndarray, float]:
    """The state-space form of section 3.3, divided by E = AD - BC once."""
    m, b, g, M, l, I, kf, Iw, Im, eta, r = listing_params(p)
    A_ = m * l**2 + I + eta**2 * Im
    B_ = m * l - eta**2 * Im / r
    C_ = m * r * l - eta**2 * Im
    D_ = (m + M) * r + Iw / r + eta**2 * Im / r
    E = A_ * D_ - B_ * C_
    a = np.array(
        [
            [0.0, 1.0, 0.0, 0.0],
            [D_ * m * g * l / E, 0.0, 0.0, (B_ + D_) * b / E],
            [0.0, 0.0, 0.0, 1.0],
            [-C_ * m * g * l / E, 0.0, 0.0, -(A_ + C_) * b / E],
        ]
    )
    bu = np.array([[0.0], [-(B_ + D_) / E], [0.0], [(A_ + C_) / E]]) * kf
    return a, bu, E


@pytest.mark.parametrize(
    "params",
    [KrangParams(), KrangParams(body_inertia=20.0, com_height=0.35, gear_ratio=20.0)],
    ids=["defaults", "modified"],
)
def test_linearize_is_the_section_3_3_matrix_divided_by_E_once(params: KrangParams) -> None:
    a, b = linearize(params)
    a_ref, b_ref, e = section_3_3_matrices(params)
    np.testing.assert_allclose(a, a_ref, rtol=LINEAR_RTOL, atol=0)
    np.testing.assert_allclose(b, b_ref, rtol=LINEAR_RTOL, atol=0)
    # The report's printed extra factor 1/(AD - BC) would be far off (E is about 11 here),
    # and would also scale the kinematic rows' ones.
    assert abs(e - 1.0) > 1.0
    assert a[0, 1] == 1.0 and a[2, 3] == 1.0


def energy_reference(s: np.ndarray, p: KrangParams) -> float:
    m, _, g, M, l, I, _, Iw, Im, eta, r = listing_params(p)
    phi, w, _, v = s
    return (
        0.5 * (M + m) * v**2
        + m * l * v * w * np.cos(phi)
        + 0.5 * (m * l**2 + I) * w**2
        + 0.5 * Iw * (v / r) ** 2
        + 0.5 * eta**2 * Im * (v / r - w) ** 2
        + m * g * l * np.cos(phi)
    )


def energy_gradient(s: np.ndarray, p: KrangParams) -> np.ndarray:
    m, _, g, M, l, I, _, Iw, Im, eta, r = listing_params(p)
    phi, w, _, v = s
    rotor = eta**2 * Im * (v / r - w)
    return np.array(
        [
            -m * l * v * w * np.sin(phi) - m * g * l * np.sin(phi),
            m * l * v * np.cos(phi) + (m * l**2 + I) * w - rotor,
            0.0,
            (M + m) * v + m * l * w * np.cos(phi) + Iw * v / r**2 + rotor / r,
        ]
    )


def test_energy_matches_independent_formula() -> None:
    rng = np.random.default_rng(7)
    for _ in range(50):
        p = random_params(rng)
        state, _, _ = random_case(rng)
        assert energy(state, p) == pytest.approx(energy_reference(state, p), rel=1e-13)
    # At rest upright the energy is the potential m g l.
    p = KrangParams()
    assert energy([0.0, 0.0, 5.0, 0.0]) == pytest.approx(p.body_mass * p.gravity * p.com_height, rel=1e-15)


def test_power_balance_at_random_states() -> None:
    """dE/dt along ``dynamics`` equals the power of the motor, the friction torque and the
    external force: checks eq. 19 and ``energy`` against each other at every state."""
    rng = np.random.default_rng(11)
    for _ in range(100):
        p = random_params(rng)
        s, u, force = random_case(rng)
        phi, w, _, v = s
        terms = energy_gradient(s, p) * dynamics(s, u, force, p)
        tau_f = p.viscous_friction * v
        power = (p.torque_per_amp * u - tau_f) * (v / p.wheel_radius - w) + force * (v * np.cos(phi) + p.com_height * w)
        assert abs(terms.sum() - power) <= POWER_RTOL * (np.abs(terms).sum() + abs(power))


def test_energy_is_conserved_without_friction_over_full_swings() -> None:
    p = KrangParams(viscous_friction=0.0)
    sim = simulate([0.0, 0.1, 0.0, 0.0], DURATION, max_current=None, params=p)
    assert not sim.diverged and sim.states.shape == (round(DURATION / 0.002) + 1, 4)
    assert np.all(sim.currents == 0.0)
    phi = sim.states[:, 0]
    assert np.cos(phi).min() < -0.99, "the body must swing through the bottom"
    e = np.array([energy(s, p) for s in sim.states])
    drift = np.abs(e - e[0]).max() / abs(e[0])
    print(f"relative energy drift over {DURATION} s without friction: {drift:.3e}")
    assert drift < ENERGY_DRIFT_RTOL


def test_energy_decreases_with_viscous_friction() -> None:
    p = KrangParams()  # b = 0.8
    sim = simulate([0.0, 0.1, 0.0, 0.0], DURATION, max_current=None, params=p)
    e = np.array([energy(s, p) for s in sim.states])
    loss = e[0] - e[-1]
    assert loss > 1e-3 * abs(e[0]), f"energy lost {loss} J"
    frictionless = simulate([0.0, 0.1, 0.0, 0.0], DURATION, max_current=None, params=p.replace(viscous_friction=0.0))
    drift = abs(energy(frictionless.states[-1], p) - e[0])
    assert loss > 1e4 * drift
    # The loss is the work of the friction torque b xdot on the wheel-body rotation
    # (eq. 13/16 apply it between body and wheel): dE/dt = -b xdot (xdot / r - phidot).
    phidot, xdot = sim.states[:, 1], sim.states[:, 3]
    power = -p.viscous_friction * xdot * (xdot / p.wheel_radius - phidot)
    work = np.sum(0.5 * (power[1:] + power[:-1]) * np.diff(sim.t))
    assert abs((e[-1] - e[0]) - work) < FRICTION_WORK_RTOL * loss
    # More friction dissipates more.
    heavy = simulate([0.0, 0.1, 0.0, 0.0], DURATION, max_current=None, params=p.replace(viscous_friction=8.0))
    assert energy(heavy.states[-1], p) < e[-1]
