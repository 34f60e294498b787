"""The physical limit: ``kick_bound`` and ``tilt_bound`` against the closed form computed here
from scipy's eigenvectors and a force column found by differencing ``dynamics``, and against
simulation (the nonlinear plant recovers under bang-bang just below the bound; the linear
plant is lost just above it whatever the input)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
import scipy.signal

import krang_env
from krang_env import DEFAULT_CONTROL_PERIOD, KrangParams, kick_bound, simulate, tilt_bound

U_MAX = 50.0
KICK = 0.1

#: The bounds against the closed form from an independent eigen-decomposition: both are
#: accurate to ~1e-14; the force column by central differences (step 1e-3 N on a linear
#: function of F at rest) to ~1e-10.
CLOSED_FORM_RTOL = 1e-8


def force_column(params: KrangParams | None) -> np.ndarray:
    """``E = d(sdot)/dF`` at upright rest, by central differences of the nonlinear dynamics."""
    step = 1e-3
    plus = krang_env.dynamics(np.zeros(4), 0.0, step, params)
    minus = krang_env.dynamics(np.zeros(4), 0.0, -step, params)
    return (plus - minus) / (2 * step)


def unstable_mode(params: KrangParams | None = None):
    """``(lam, w, b, e)`` from scipy: the unstable eigenvalue, its left eigenvector, ``w^T B``
    and ``w^T E``."""
    A, B = krang_env.linearize(params)
    eigenvalues, left = scipy.linalg.eig(A, left=True, right=False)
    i = int(np.argmax(eigenvalues.real))
    lam, w = float(eigenvalues[i].real), left[:, i].real
    return lam, w, float(w @ B[:, 0]), float(w @ force_column(params))


def closed_form_kick(lam, b, e, duration=KICK, max_current=U_MAX):
    growth = np.exp(lam * duration)
    return abs(b) * max_current / abs(e) * growth / (growth - 1)


PLANTS = [None, KrangParams(body_mass=90.0), KrangParams(com_height=0.8, viscous_friction=2.0)]


@pytest.mark.parametrize("params", PLANTS, ids=["nominal", "light body", "tall body"])
def test_bounds_match_the_closed_form(params):
    lam, w, b, e = unstable_mode(params)
    for duration, limit in [(KICK, U_MAX), (0.02, 10.0), (1.0, 80.0)]:
        got = kick_bound(duration, max_current=limit, params=params)
        assert got == pytest.approx(closed_form_kick(lam, b, e, duration, limit), rel=CLOSED_FORM_RTOL)
    assert tilt_bound(params=params) == pytest.approx(abs(b) * U_MAX / (lam * abs(w[0])), rel=CLOSED_FORM_RTOL)


def test_nominal_figures():
    # The figures the comparison quotes: 22.24 kN for 0.1 s, 6.21 kN held, 27.7 degrees.
    assert kick_bound(KICK) == pytest.approx(22_240, abs=5)
    assert kick_bound(1e4) == pytest.approx(6_210, abs=5)
    assert np.degrees(tilt_bound()) == pytest.approx(27.7, abs=0.05)


def test_sampled_bound_lags_one_period_and_tends_to_the_continuous_one():
    lam = unstable_mode()[0]
    continuous = kick_bound(KICK)
    assert kick_bound(KICK, control_period=DEFAULT_CONTROL_PERIOD) == pytest.approx(
        continuous * np.exp(-lam * DEFAULT_CONTROL_PERIOD), rel=1e-13
    )
    gaps = [continuous - kick_bound(KICK, control_period=h) for h in (1e-2, 1e-3, 1e-4, 1e-5, 1e-6)]
    assert all(g > 0 for g in gaps) and gaps == sorted(gaps, reverse=True)
    assert gaps[-1] / continuous < 1e-5


@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda: kick_bound(0.0), "duration"),
        (lambda: kick_bound(-0.1), "duration"),
        (lambda: kick_bound(float("inf")), "duration"),
        (lambda: kick_bound(KICK, max_current=0.0), "max_current"),
        (lambda: kick_bound(KICK, max_current=float("nan")), "max_current"),
        (lambda: kick_bound(KICK, control_period=0.0), "control_period"),
        (lambda: kick_bound(KICK, control_period=5.0), "control_period"),
        (lambda: tilt_bound(max_current=-1.0), "max_current"),
    ],
)
def test_bad_values_raise_value_error_naming_the_argument(call, name):
    with pytest.raises(ValueError, match=name):
        call()


def test_bad_types_raise_type_error():
    with pytest.raises(TypeError, match="duration"):
        kick_bound("0.1")
    with pytest.raises(TypeError, match="max_current"):
        tilt_bound(max_current=True)
    with pytest.raises(TypeError):
        tilt_bound(params={"body_mass": 1.0})


def test_without_gravity_every_kick_is_recoverable():
    params = KrangParams(gravity=0.0)
    assert kick_bound(KICK, params=params) == np.inf
    assert tilt_bound(params=params) == np.inf


def best_linear_response(force: float, periods: int) -> np.ndarray:
    """``z / strip`` per period of the linear plant sampled at 2 ms against a kick of ``force``
    over the first 0.1 s from rest, under the best input there is: none over the first period
    (chosen at rest), then ``-u_max sign(b) sign(z)``."""
    lam, w, b, e = unstable_mode()
    A, B = krang_env.linearize()
    inputs = np.column_stack([B[:, 0], force_column(None)])
    Ad, Bd, *_ = scipy.signal.cont2discrete((A, inputs, np.eye(4), np.zeros((4, 2))), DEFAULT_CONTROL_PERIOD)
    strip = abs(b) * U_MAX / lam
    s = np.zeros(4)
    zs = []
    for k in range(periods):
        z = w @ s
        u = 0.0 if k == 0 else -U_MAX * np.sign(b) * np.sign(z)
        f = force if k < round(KICK / DEFAULT_CONTROL_PERIOD) else 0.0
        s = Ad @ s + Bd @ np.array([u, f])
        zs.append(w @ s / strip)
    return np.array(zs)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_the_linear_plant_is_lost_just_above_the_sampled_bound(sign):
    bound = kick_bound(KICK, control_period=DEFAULT_CONTROL_PERIOD)
    above = best_linear_response(sign * 1.001 * bound, 3000)
    # Out of the strip for good: |z| grows monotonically from the kick's end on.
    after = np.abs(above[50:])
    assert np.all(after > 1.0) and np.all(np.diff(after) > 0) and after[-1] > 10
    below = best_linear_response(sign * 0.999 * bound, 3000)
    assert np.abs(below[50:]).max() < 1.0 and abs(below[-1]) < 0.01


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_the_nonlinear_plant_recovers_just_below_the_bound_under_bang_bang(sign):
    # 0.97 of the sampled bound: the body tilts to ~18 degrees there, where sin and cos are
    # 1.5-5 % off their linearisation; bang-bang keeps the nonlinear plant up to ~0.99 of it.
    lam, w, b, _ = unstable_mode()
    strip = abs(b) * U_MAX / lam
    # u = -clip(c sign(b) z): -u_max sign(b z) wherever |z| exceeds 1e-9 of the strip.
    gains = 1e9 * U_MAX / strip * np.sign(b) * w
    bound = kick_bound(KICK, control_period=DEFAULT_CONTROL_PERIOD)
    run = simulate(np.zeros(4), 3.0, gains=gains, impulse=(sign * 0.97 * bound, 0.0, KICK))
    assert np.abs(run.states[:, 0]).max() < krang_env._core.DEFAULT_PHI_LIMIT
    # The mode is back at 0 up to the chatter of full current switched once a period.
    assert abs(run.states[-1] @ w) < 2 * lam * DEFAULT_CONTROL_PERIOD * strip
    # Not a trivially small kick: LQR (Q = I) falls from it.
    lqr_gains = krang_env.LQRPolicy().gains
    fallen = simulate(np.zeros(4), 3.0, gains=lqr_gains, impulse=(sign * 0.97 * bound, 0.0, KICK))
    assert np.abs(fallen.states[:, 0]).max() > krang_env._core.DEFAULT_PHI_LIMIT
