"""The one boundary search (krang_env.multisection): it finds known thresholds to the resolution
it states, and its two callers, the robustness measures and the report's region of attraction,
find exactly what the two searches it replaced found."""

from __future__ import annotations

import numpy as np
import pytest

from krang_env.control.policies import LQRPolicy
from krang_env.multisection import multisection
from krang_env.studies.comparison import robustness


def replaced_robustness_search(try_values, high: float, resolution: float, points: int) -> float:
    """The search ``krang_env.studies.comparison.robustness`` had of its own, kept as the reference."""
    low = 0.0
    while high - low > resolution:
        grid = np.linspace(low, high, points + 1)[1:]
        ok = try_values(grid)
        if ok.all():
            return float(grid[-1])
        first = int(np.argmax(~ok))
        high = float(grid[first])
        low = float(grid[first - 1]) if first > 0 else low
    return low


def replaced_reproduce_search(ok, lo, hi, points: int = 15, rounds: int = 4):
    """The search ``krang_env.studies.reproduce.common`` had of its own, kept as the reference."""
    lo = np.array(lo, dtype=float, ndmin=1)
    hi = np.array(hi, dtype=float, ndmin=1)
    fractions = np.arange(1, points + 1) / (points + 1)
    for _ in range(rounds):
        cand = lo[:, None] + (hi - lo)[:, None] * fractions[None, :]
        inside = np.asarray(ok(cand), dtype=bool).reshape(cand.shape)
        for c in range(len(lo)):
            bad = np.nonzero(~inside[c])[0]
            first_bad = bad[0] if len(bad) else points
            new_lo = cand[c, first_bad - 1] if first_bad > 0 else lo[c]
            new_hi = cand[c, first_bad] if first_bad < points else hi[c]
            lo[c], hi[c] = new_lo, new_hi
    return lo, hi


@pytest.mark.parametrize("include_hi", [False, True])
def test_a_known_threshold_is_bracketed_to_the_stated_resolution(include_hi):
    threshold, resolution = 0.6180339887, 1.5e-4
    calls = []

    def ok(cand):
        calls.append(cand.shape)
        return cand < threshold

    lo, hi = multisection(ok, 0.0, 1.0, 9, None, resolution=resolution, include_hi=include_hi)
    assert isinstance(lo, float) and isinstance(hi, float)
    assert lo < threshold <= hi and hi - lo <= resolution
    # A bracket shrinks by points + 1 a round (points with the top included): no round too many.
    shrink = 9 if include_hi else 10
    assert len(calls) == int(np.ceil(np.log(1.0 / resolution) / np.log(shrink)))
    assert calls[0] == (9,)


def test_rounds_and_resolution_each_stop_the_search():
    def ok(cand):
        return cand < np.array([0.2, 0.7])[:, None]

    lo, hi = multisection(ok, [0.0, 0.0], [1.0, 1.0], points=3, rounds=2)
    assert np.allclose(hi - lo, 1.0 / 16)
    lo, hi = multisection(ok, [0.0, 0.0], [1.0, 1.0], points=3, rounds=50, resolution=0.01)
    assert np.all(hi - lo <= 0.01) and np.all(hi - lo > 0.01 / 4)


def test_a_problem_inside_everywhere_ends_at_hi_only_when_hi_is_tried():
    always = lambda c: np.ones_like(c, dtype=bool)  # noqa: E731
    assert multisection(always, 0.0, 3.0, 5, 3, include_hi=True) == (3.0, 3.0)
    lo, hi = multisection(always, 0.0, 3.0, 5, 3)
    assert hi == 3.0 and lo == pytest.approx(3.0 - 3.0 / 6**3)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"points": 0}, "points"),
        ({"points": True}, "points"),
        ({"rounds": -1}, "rounds"),
        ({"resolution": 0.0}, "resolution"),
        ({"resolution": float("nan")}, "resolution"),
        ({"rounds": None}, "rounds or resolution"),
        ({"hi": [1.0, 2.0]}, "lo and hi"),
    ],
)
def test_bad_arguments_are_refused(kwargs, name):
    arguments = {"lo": 0.0, "hi": 1.0, **kwargs}
    with pytest.raises(ValueError, match=name):
        multisection(lambda c: c < 0.5, **arguments)


@pytest.mark.parametrize("seed", range(40))
def test_the_robustness_callers_search_is_unchanged(seed):
    """A monotone threshold, and a predicate inside again above a failure (as the robustness
    measures meet near a boundary)."""
    rng = np.random.default_rng(seed)
    high = float(rng.uniform(0.1, 3e4))
    threshold = float(rng.uniform(0.0, 1.1)) * high
    hole = 0.97 * threshold

    def monotone(cand):
        return cand < threshold

    def with_hole(cand):
        return (cand < threshold) & ~((hole < cand) & (cand < hole * 1.01))

    for points, resolution in ((24, high / 1e3), (6, high / 50)):
        for predicate in (monotone, with_hole):
            old = replaced_robustness_search(predicate, high, resolution, points)
            new = multisection(predicate, 0.0, high, points, None, resolution=resolution, include_hi=True)[0]
            assert new == old  # bit for bit: the committed robustness tables regenerate exactly


@pytest.mark.parametrize("seed", range(40))
@pytest.mark.parametrize("points", [7, 15])
def test_the_reproduce_callers_search_is_unchanged(seed, points):
    """The report's studies use 7 and 15 points: with ``points + 1`` a power of two, the
    evenly spaced candidates are the same bits however they are computed."""
    lo = np.array([0.0, 0.002, 1.0])
    hi = np.array([6e4, 1.0, 1.0])  # the last bracket closed: one bracket of zero width
    thresholds = lo + np.random.default_rng(seed).uniform(0.0, 1.1, size=3) * (hi - lo)

    def monotone(cand):
        return cand < thresholds[:, None]

    for rounds in (2, 4):
        old = replaced_reproduce_search(monotone, lo, hi, points=points, rounds=rounds)
        new = multisection(monotone, lo, hi, points=points, rounds=rounds)
        assert np.array_equal(new[0], old[0]) and np.array_equal(new[1], old[1])


def test_largest_tilt_equals_the_replaced_search_on_a_small_case():
    policy, duration, resolution, points = LQRPolicy(), 1.0, 0.02, 6
    high = 0.5 * (1.0 - 1e-9)

    def both_signs(tilts):
        starts = [(s * t, 0.0, 0.0, 0.0) for s in (1.0, -1.0) for t in tilts]
        ok = robustness.survives(policy, initial_states=starts, duration=duration)
        return ok[: len(tilts)] & ok[len(tilts) :]

    old = replaced_robustness_search(both_signs, high, resolution, points)
    new = robustness.largest_tilt(policy, resolution=resolution, duration=duration, points=points)
    assert new == old and 0.0 < new < high


def test_the_region_of_attraction_equals_the_replaced_search_on_a_small_case(tmp_path, monkeypatch):
    pytest.importorskip("matplotlib")
    from krang_env.studies.reproduce import roa
    from krang_env.studies.reproduce.common import Context

    ctx = Context(out=str(tmp_path), quick=True, threads=1)
    lo, hi, top_ok = roa.roa_boundaries(ctx, roa.SETUPS[:2], 2.0, points=7, rounds=2)
    monkeypatch.setattr(roa, "multisection", replaced_reproduce_search)
    old_lo, old_hi, old_top_ok = roa.roa_boundaries(ctx, roa.SETUPS[:2], 2.0, points=7, rounds=2)
    assert np.array_equal(lo, old_lo) and np.array_equal(hi, old_hi) and np.array_equal(top_ok, old_top_ok)
    assert np.all((0.0 < lo) & (lo < hi) & (hi < roa.PHI_MAX))
