"""``simulate``: output shapes and timing, gains formats, the uncontrolled body of section 4.1,
the report's kicked closed loop of section 4.2, divergence, and argument validation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from krang_env import DEFAULT_CONTROL_PERIOD, KrangParams, Simulation, linearize, lqr, simulate

# The report's gains with the position gain zeroed (section 4.2).
REPORT_GAINS = [-225.8715, -70.5301, 0.0, -7.8310]
KICKS = [500.0, 2000.0, 3000.0, 9000.0]  # N, for 0.1 s from rest (sections 4.2 and 4.3)

# "Recovered" after 20 s: the closed loop's slow mode (about -0.15 1/s) still holds ~0.2% of
# the peak tilt then; 1% of the peak (and 2 mrad, about 0.1 deg) is settled by any reading
# while a loop that is not stabilising is far outside it.
SETTLED_FRACTION = 0.01
SETTLED_PHI = 2e-3  # rad
SETTLED_RATE = 1e-3  # rad/s

# Section 4.2, observation 4: peaks grow in proportion to the force. Without saturation the
# peak tilt per newton varies by under 1% from 500 N to 9000 N (mild nonlinearity at 0.33 rad).
PROPORTIONALITY_RTOL = 0.02

TIME_ATOL = 1e-12  # s; times are k * T_s, computed the same way on both sides


def test_output_shapes_and_types() -> None:
    sim = simulate([0.0, 0.05, 0.0, 0.0], 1.0, gains=REPORT_GAINS)
    assert isinstance(sim, Simulation)
    n = 500
    assert sim.t.shape == (n + 1,) and sim.states.shape == (n + 1, 4)
    assert sim.currents.shape == (n,) and sim.forces.shape == (n,)
    for array in (sim.t, sim.states, sim.currents, sim.forces):
        assert array.dtype == np.float64
    assert sim.diverged is False
    np.testing.assert_array_equal(sim.states[0], [0.0, 0.05, 0.0, 0.0])
    assert np.all(sim.forces == 0.0)
    assert "steps=500" in repr(sim)


@pytest.mark.parametrize("period", [DEFAULT_CONTROL_PERIOD, 0.005, 0.03])
def test_times_are_spaced_by_the_control_period(period: float) -> None:
    duration = 0.6
    sim = simulate([0.0, 0.0, 0.0, 0.0], duration, gains=REPORT_GAINS, control_period=period)
    n = round(duration / period)
    assert sim.t.shape == (n + 1,)
    np.testing.assert_allclose(np.diff(sim.t), period, rtol=0, atol=TIME_ATOL)
    np.testing.assert_allclose(sim.t, np.arange(n + 1) * period, rtol=0, atol=TIME_ATOL)
    assert sim.t[0] == 0.0


def test_duration_rounds_up_to_whole_periods() -> None:
    assert simulate([0.0] * 4, 0.0101, control_period=0.01).currents.shape == (2,)
    assert simulate([0.0] * 4, 0.02, control_period=0.01).currents.shape == (2,)
    empty = simulate([0.1, 0.0, 0.0, 0.0], 0.0)
    assert empty.t.shape == (1,) and empty.states.shape == (1, 4) and empty.currents.shape == (0,)


def test_gains_as_vector_and_row_give_identical_results() -> None:
    k, _, _ = lqr(*linearize(), np.eye(4), 1)
    assert k.shape == (1, 4)
    x0 = [0.1, -0.2, 0.3, 0.05]
    row = simulate(x0, 2.0, gains=k, impulse=(800.0, 0.5, 0.1))
    flat = simulate(x0, 2.0, gains=k[0], impulse=(800.0, 0.5, 0.1))
    listed = simulate(x0, 2.0, gains=list(k[0]), impulse=(800.0, 0.5, 0.1))
    for sim in (flat, listed):
        np.testing.assert_array_equal(sim.states, row.states)
        np.testing.assert_array_equal(sim.currents, row.currents)
        np.testing.assert_array_equal(sim.forces, row.forces)
    # The state may be given as (1, 4) too.
    np.testing.assert_array_equal(simulate(np.array([x0]), 2.0, gains=k).states, simulate(x0, 2.0, gains=k).states)


def test_feedback_is_minus_k_times_the_state() -> None:
    k = np.array(REPORT_GAINS)
    sim = simulate([0.05, 0.0, 0.0, 0.0], 2.0, gains=k, max_current=None)
    np.testing.assert_allclose(sim.currents, -(sim.states[:-1] @ k), rtol=1e-12, atol=1e-12)
    # The gains stabilise: the sign convention is u = -K s, not u = K s.
    assert abs(sim.states[-1, 0]) < 0.05 * 0.2


def test_uncontrolled_body_swings_through_full_turns_and_never_stops() -> None:
    duration = 19.0  # the listing's tf
    sim = simulate([0.0, 0.1, 0.0, 0.0], duration)  # no gains: u = 0 (section 4.1)
    n = round(duration / DEFAULT_CONTROL_PERIOD)
    assert sim.currents.shape == (n,) and np.all(sim.currents == 0.0)
    assert sim.t[-1] == pytest.approx(duration) and not sim.diverged
    phi = sim.states[:, 0]
    assert np.abs(phi).max() > math.pi, "the body must swing past the bottom (phi = pi)"
    assert np.cos(phi).min() < -0.99
    # The body falls forward (phidot0 > 0), and the wheel moves in reaction.
    assert phi[1] > 0 and np.abs(sim.states[:, 2]).max() > 0.01
    # Without friction it goes over the top again: full turns, phi well beyond 2 pi.
    free = simulate([0.0, 0.1, 0.0, 0.0], duration, params=KrangParams(viscous_friction=0.0))
    assert np.abs(free.states[:, 0]).max() > 4 * math.pi
    assert np.all(np.isfinite(free.states)) and not free.diverged


@pytest.fixture(scope="module")
def kicked() -> dict[tuple[float, bool], Simulation]:
    return {
        (force, saturated): simulate(
            [0.0, 0.0, 0.0, 0.0],
            20.0,
            gains=REPORT_GAINS,
            impulse=(force, 0.0, 0.1),
            max_current=50.0 if saturated else None,
        )
        for force in KICKS
        for saturated in (False, True)
    }


@pytest.mark.parametrize("saturated", [False, True], ids=["unsaturated (4.2)", "saturated (4.3)"])
@pytest.mark.parametrize("force", KICKS)
def test_report_gains_recover_from_kicks(kicked: dict, force: float, saturated: bool) -> None:
    sim = kicked[(force, saturated)]
    phi = sim.states[:, 0]
    peak = np.abs(phi).max()
    final = sim.states[-1]
    assert abs(final[0]) < min(SETTLED_PHI, SETTLED_FRACTION * peak), final
    assert abs(final[1]) < SETTLED_RATE, final
    # Observation 3: phi, phidot and xdot return to zero, while the wheel ends displaced in
    # the direction of the (positive) force.
    assert abs(final[3]) < SETTLED_FRACTION * np.abs(sim.states[:, 3]).max(), final
    assert final[2] > 0
    # The kick covers exactly the first 50 periods of 2 ms.
    np.testing.assert_allclose(sim.forces[:50], force, rtol=1e-12)
    assert np.all(sim.forces[50:] == 0.0)
    if saturated:
        assert np.abs(sim.currents).max() <= 50.0


@pytest.mark.parametrize("saturated", [False, True], ids=["unsaturated (4.2)", "saturated (4.3)"])
def test_peak_tilt_grows_with_the_force(kicked: dict, saturated: bool) -> None:
    peaks = np.array([np.abs(kicked[(f, saturated)].states[:, 0]).max() for f in KICKS])
    print(f"peak |phi| (rad) for {KICKS} N, {'saturated' if saturated else 'unsaturated'}: {peaks}")
    assert np.all(np.diff(peaks) > 0)
    if not saturated:
        per_newton = peaks / np.array(KICKS)
        np.testing.assert_allclose(per_newton, per_newton[0], rtol=PROPORTIONALITY_RTOL)
        peak_currents = np.array([np.abs(kicked[(f, False)].currents).max() for f in KICKS])
        assert np.all(np.diff(peak_currents) > 0)


def test_divergence_is_reported_and_arrays_stay_finite() -> None:
    # Positive feedback without a current limit: the state overflows within a few periods.
    sim = simulate([0.1, 0.0, 0.0, 0.0], 10.0, gains=[1e8, 0.0, 0.0, 0.0], max_current=None)
    assert sim.diverged
    assert sim.t.shape[0] < 5001
    assert sim.states.shape == (sim.t.shape[0], 4) and sim.currents.shape == (sim.t.shape[0] - 1,)
    assert np.all(np.isfinite(sim.states)) and np.all(np.isfinite(sim.currents))
    assert "diverged=True" in repr(sim)


def error_text(info: pytest.ExceptionInfo[BaseException]) -> str:
    """The message plus any notes (PyO3 notes which argument failed to convert)."""
    return " ".join([str(info.value), *getattr(info.value, "__notes__", [])])


GOOD = {"initial_state": [0.0, 0.0, 0.0, 0.0], "duration": 1.0}

INVALID = {
    "NaN state": ("initial_state", {"initial_state": [math.nan, 0.0, 0.0, 0.0]}),
    "inf state": ("initial_state", {"initial_state": [0.0, 0.0, math.inf, 0.0]}),
    "3-element state": ("initial_state", {"initial_state": [0.0, 0.0, 0.0]}),
    "(2, 4) state": ("initial_state", {"initial_state": np.zeros((2, 4))}),
    "(4, 1) state": ("initial_state", {"initial_state": np.zeros((4, 1))}),
    "text state": ("initial_state", {"initial_state": "abcd"}),
    "negative duration": ("duration", {"duration": -1.0}),
    "NaN duration": ("duration", {"duration": math.nan}),
    "inf duration": ("duration", {"duration": math.inf}),
    "impulse of 2": ("impulse", {"impulse": (100.0, 0.0)}),
    "impulse of 4": ("impulse", {"impulse": (100.0, 0.0, 0.1, 0.0)}),
    "impulse negative duration": ("impulse", {"impulse": (100.0, 0.0, -0.1)}),
    "impulse NaN force": ("impulse", {"impulse": (math.nan, 0.0, 0.1)}),
    "impulse inf start": ("impulse", {"impulse": (100.0, math.inf, 0.1)}),
    "impulse not a tuple": ("impulse", {"impulse": "kick"}),
    "impulse text entry": ("impulse", {"impulse": (100.0, "now", 0.1)}),
    "zero control_period": ("control_period", {"control_period": 0.0}),
    "negative control_period": ("control_period", {"control_period": -0.002}),
    "NaN control_period": ("control_period", {"control_period": math.nan}),
    "zero max_current": ("max_current", {"max_current": 0.0}),
    "negative max_current": ("max_current", {"max_current": -50.0}),
    "NaN max_current": ("max_current", {"max_current": math.nan}),
    "3 gains": ("gains", {"gains": [1.0, 2.0, 3.0]}),
    "(4, 1) gains": ("gains", {"gains": np.zeros((4, 1))}),
    "(2, 4) gains": ("gains", {"gains": np.zeros((2, 4))}),
    "NaN gains": ("gains", {"gains": [math.nan, 0.0, 0.0, 0.0]}),
    "zero max_substep": ("max_substep", {"max_substep": 0.0}),
    "params not KrangParams": ("params", {"params": {"body_mass": 100.0}}),
}


@pytest.mark.parametrize("case", list(INVALID))
def test_invalid_arguments_raise_naming_the_argument(case: str) -> None:
    name, changes = INVALID[case]
    args = {**GOOD, **changes}
    with pytest.raises((ValueError, TypeError)) as info:
        simulate(args.pop("initial_state"), args.pop("duration"), **args)
    assert name in error_text(info), error_text(info)
