"""The settling time of a trajectory: the one definition that the demo, the evaluation harness
and the report's studies share."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["SETTLING_COMPONENTS", "SETTLING_FRACTION", "settling_time"]

#: The band: a fraction of each component's own peak magnitude over the trajectory (2 %).
SETTLING_FRACTION = 0.02

#: The state components that must settle: phi, phidot and xdot (of ``[phi, phidot, x, xdot]``).
SETTLING_COMPONENTS = (0, 1, 3)


def settling_time(
    t: ArrayLike,
    states: ArrayLike,
    frac: float = SETTLING_FRACTION,
    components: Sequence[int] = SETTLING_COMPONENTS,
) -> float:
    """The 2 % settling time: the first sample time from which each of phi, phidot and xdot
    stays within 2 % of its own peak magnitude until the end of the trajectory.

    Why this definition: it is the control textbook's settling time; being relative to the
    peak, it is the same test for a 500 N and a 9000 N kick; and it asks the whole robot to
    come to rest, not only its tilt (after a kick the body is upright seconds before the wheels
    stop rolling: a 0.5° band on phi alone calls the 2000 N kick of section 4.2 settled at
    8.2 s, while xdot is still above 2 % of its peak until 13.4 s). ``x`` is left out: without
    position control it comes to rest away from 0, so it never returns near its peak's 2 %.

    Args:
        t: sample times, s, shape (T,), increasing.
        states: ``[phi, phidot, x, xdot]`` at those times, shape (T, 4) (the first sample, the
            initial state, counts).
        frac: the band as a fraction of each component's peak magnitude.
        components: the columns of ``states`` that must settle.

    Returns:
        The time, s; 0.0 if no component ever leaves its band (all of them stay 0);
        ``math.inf`` if one is still outside at the last sample (not settled within the
        trajectory); ``nan`` if the trajectory is not finite.
    """
    times = np.asarray(t, dtype=np.float64)
    values = np.asarray(states, dtype=np.float64)
    if times.ndim != 1 or times.size == 0:
        raise ValueError(f"t must be a non-empty 1-D array of sample times (s), got shape {times.shape}")
    if values.ndim != 2 or values.shape[0] != times.size:
        raise ValueError(f"states must have shape ({times.size}, 4), one row per sample time, got {values.shape}")
    if not 0.0 < frac < 1.0:
        raise ValueError(f"frac must be in (0, 1), got {frac!r}")
    if not np.all(np.isfinite(values)):
        return math.nan
    last_outside = -1
    for i in components:
        magnitude = np.abs(values[:, i])
        peak = magnitude.max()
        if peak == 0.0:
            continue
        outside = np.flatnonzero(magnitude > frac * peak)
        last_outside = max(last_outside, int(outside[-1]))
    if last_outside < 0:
        return 0.0
    if last_outside == len(times) - 1:
        return math.inf
    return float(times[last_outside + 1])
