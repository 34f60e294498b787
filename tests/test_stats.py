"""The stratified statistics against rliable (point estimates to rounding, intervals to the
Monte Carlo error), against the pooled interval they replace, and on bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from krang_env.studies.comparison.stats import (
    Estimate,
    _improvement,
    bootstrap_ci,
    performance_profile,
    probability_of_improvement,
    stratified_estimate,
)

rliable = pytest.importorskip("rliable")
scipy_stats = pytest.importorskip("scipy.stats")
from rliable import library, metrics  # noqa: E402

#: Point estimates agree to rounding: the same operations, summed in another order.
ROUNDING = 1e-12

#: Two percentile bootstraps of R replicates each estimate the 2.5 % and 97.5 % quantiles
#: with a standard error of sqrt(p (1 - p) / R) / f(q) ≈ 0.019 σ for a near-normal replicate
#: distribution (σ its spread, f its density at q; R = 20000): their difference has ≈ 0.027 σ,
#: i.e. ≈ 0.7 % of the interval's width (≈ 3.92 σ). 4 % of the width is about 6 standard
#: errors: a real disagreement (another resampling scheme) moves the ends by far more.
MC_SHARE = 0.04
REPS = 20000


def _data(seed: int, shape: tuple[int, int, int] = (5, 12, 20)) -> np.ndarray:
    return np.random.default_rng(seed).lognormal(size=shape)


@pytest.mark.parametrize("episodes", [1, 7])
def test_point_estimates_are_rliables(episodes):
    x, y = _data(1, (5, 12, episodes)), _data(2, (4, 12, episodes))
    cells_x, cells_y = x.mean(axis=-1), y.mean(axis=-1)
    assert stratified_estimate(x, "mean").value == pytest.approx(metrics.aggregate_mean(cells_x), rel=ROUNDING)
    assert stratified_estimate(x, "iqm").value == pytest.approx(metrics.aggregate_iqm(cells_x), rel=ROUNDING)
    assert probability_of_improvement(x, y).value == pytest.approx(
        metrics.probability_of_improvement(cells_x, cells_y), rel=ROUNDING
    )
    taus = np.linspace(0.0, 4.0, 41)
    profile = performance_profile(x, taus)
    np.testing.assert_array_equal(profile.fraction, library.score_distributions(cells_x, taus))
    assert profile.low is None and profile.high is None


def test_probability_of_improvement_counts_ties_half_as_rliable():
    rng = np.random.default_rng(3)
    x = rng.integers(0, 3, size=(5, 6, 1)).astype(float)
    y = rng.integers(0, 3, size=(3, 6, 1)).astype(float)
    y[:, 0] = x[:3, 0]  # a scenario of ties
    expected = metrics.probability_of_improvement(x[..., 0], y[..., 0])
    assert probability_of_improvement(x, y).value == pytest.approx(expected, rel=ROUNDING)
    assert probability_of_improvement(x, x).value == pytest.approx(0.5, rel=ROUNDING)


def _rliable_replicates(bootstrap, seed: int) -> list[np.ndarray]:
    """The resampled score arrays of rliable's bootstrap, stacked over replicates. Its
    ``conf_int`` would call the metric once per replicate in Python (SciPy's Mann-Whitney test
    per scenario: minutes for 20000); the metrics are rliable's, applied to the stack at once
    (the point-estimate tests above check ours equals rliable's on any data)."""
    np.random.seed(seed)  # rliable draws from NumPy's global generator
    draws = [data[0] for data in bootstrap.bootstrap(REPS)]
    return [np.stack([d[i] for d in draws]) for i in range(len(draws[0]))]


def _percentile(replicates: np.ndarray) -> np.ndarray:
    return np.percentile(replicates, [2.5, 97.5])  # arch's percentile interval


def _assert_agree(ours: Estimate, theirs: np.ndarray, slack: float = 0.0) -> None:
    width = theirs[1] - theirs[0]
    assert width > 0
    assert abs(ours.low - theirs[0]) <= MC_SHARE * width + slack
    assert abs(ours.high - theirs[1]) <= MC_SHARE * width + slack


def test_one_episode_per_cell_is_rliables_stratified_bootstrap():
    x = _data(4, (5, 12, 1))
    (stack,) = _rliable_replicates(library.StratifiedBootstrap(x[..., 0]), seed=5)
    flat = stack.reshape(REPS, -1)
    theirs = {
        "mean": _percentile(stack.mean(axis=1).mean(axis=1)),  # aggregate_mean per replicate
        "iqm": _percentile(scipy_stats.trim_mean(flat, 0.25, axis=1)),  # aggregate_iqm
    }
    for statistic, interval in theirs.items():
        ours = stratified_estimate(x, statistic, n_resamples=REPS, seed=6, members="per_scenario")
        _assert_agree(ours, interval)


def test_probability_of_improvement_interval_is_rliables():
    x, y = _data(7, (5, 4, 1)), _data(8, (5, 4, 1)) * 1.3
    a, b = _rliable_replicates(library.StratifiedIndependentBootstrap(x[..., 0], y[..., 0]), seed=9)
    theirs = _percentile(_improvement(a, b))
    ours = probability_of_improvement(x, y, n_resamples=REPS, seed=10, members="per_scenario")
    # The statistic lives on a lattice of step 1 / (25 * 4 * 2): allow one step beyond.
    _assert_agree(ours, theirs, slack=1.0 / 200.0)


def test_copied_episodes_collapse_the_pooled_interval_but_not_the_stratified_one():
    # Every episode of a (member, scenario) a copy of one outcome: 1200 pooled values that
    # hold 60 distinct ones.
    rng = np.random.default_rng(11)
    outcome = rng.normal(1.0, 0.3, size=(5, 12))
    data = np.repeat(outcome[..., None], 20, axis=-1)
    low, high = bootstrap_ci(data, lambda a, axis=-1: np.mean(a, axis=axis))
    ours = stratified_estimate(data, "mean")
    assert ours.high - ours.low > 3.0 * (high - low)
    # The copies add nothing: the mean's bootstrap spread is the spread of the members' means
    # over the scenarios, sd / sqrt(M) with the plug-in sd.
    member_means = outcome.mean(axis=1)
    sd = member_means.std() / math.sqrt(member_means.size)
    assert ours.high - ours.low == pytest.approx(2 * 1.959964 * sd, rel=0.15)


def test_joint_member_draws_keep_a_weak_seed_weak_everywhere():
    # Member offsets shared by every scenario (a weak training seed is weak on all of them):
    # drawing members per scenario averages the offset away, drawing them jointly does not.
    rng = np.random.default_rng(12)
    data = rng.normal(0.0, 0.05, size=(5, 12, 20)) + rng.normal(0.0, 1.0, size=(5, 1, 1))
    joint = stratified_estimate(data, "mean")
    per_scenario = stratified_estimate(data, "mean", members="per_scenario")
    assert joint.high - joint.low > 2.0 * (per_scenario.high - per_scenario.low)


def test_one_member_resamples_episodes_within_scenarios_only():
    data = _data(13, (1, 12, 20))
    joint = stratified_estimate(data, "iqm")
    assert joint == stratified_estimate(data, "iqm", members="per_scenario")
    assert joint.low < joint.high
    assert joint.over == "95 % stratified bootstrap over 12 scenarios × 20 episodes"
    # A scenario whose episodes are all equal contributes no spread.
    flat = np.ones((1, 12, 20))
    assert stratified_estimate(flat).format() == "1.00 [1.00, 1.00]"


@pytest.mark.parametrize("statistic", ["mean", "iqm"])
def test_interval_contains_the_estimate_and_is_deterministic(statistic):
    for seed in range(5):
        data = _data(20 + seed)
        e = stratified_estimate(data, statistic)
        assert e.low <= e.value <= e.high and e.runs == data.size
        assert e == stratified_estimate(data, statistic)
        assert (e.low, e.high) != (stratified_estimate(data, statistic, seed=1).low, e.high)
    p = probability_of_improvement(_data(30), _data(31))
    assert p.low <= p.value <= p.high and p == probability_of_improvement(_data(30), _data(31))
    profile = performance_profile(_data(32), [0.5, 1.0, 2.0], confidence=0.9)
    assert np.all(profile.low <= profile.fraction) and np.all(profile.fraction <= profile.high)
    assert profile.over.startswith("90 % stratified bootstrap over 5 training seeds × 12 scenarios")


def test_uncounted_episodes_and_cells_drop_out():
    data = _data(40)
    data[:, :, ::3] = np.nan  # episodes not counted
    data[2, 5] = np.nan  # a cell with none counted
    counted = ~np.isnan(data)
    with np.errstate(invalid="ignore"):
        cells = np.where(counted, data, 0.0).sum(axis=-1) / counted.sum(axis=-1)
    kept = cells[~np.isnan(cells)]
    e = stratified_estimate(data, "iqm")
    assert e.value == pytest.approx(metrics.aggregate_iqm(kept), rel=ROUNDING)
    assert e.runs == np.count_nonzero(~np.isnan(data)) and e.low <= e.value <= e.high
    assert not math.isnan(e.low) and not math.isnan(e.high)
    mean = stratified_estimate(data, "mean")
    per_scenario = [np.nanmean(cells[:, s]) for s in range(cells.shape[1])]
    assert mean.value == pytest.approx(np.mean(per_scenario), rel=ROUNDING)
    nothing = stratified_estimate(np.full((2, 3, 4), np.nan))
    assert nothing.runs == 0 and math.isnan(nothing.value) and nothing.format() == "–"


def test_bad_input_names_the_argument():
    good = _data(50, (2, 3, 4))
    for bad in (np.ones((3, 4)), np.ones((2, 3, 4, 1))):
        with pytest.raises(ValueError, match="data must have shape"):
            stratified_estimate(bad)
    with pytest.raises(ValueError, match="data must have at least one"):
        stratified_estimate(np.ones((0, 3, 4)))
    with pytest.raises(ValueError, match="data must be finite"):
        stratified_estimate(np.full((2, 3, 4), np.inf))
    with pytest.raises(TypeError, match="data must be a numeric array"):
        stratified_estimate([["a"]])
    for confidence in (0.0, 1.0, 1.5, -0.1):
        with pytest.raises(ValueError, match="confidence must be in"):
            stratified_estimate(good, confidence=confidence)
        with pytest.raises(ValueError, match="confidence must be in"):
            probability_of_improvement(good, good, confidence=confidence)
        with pytest.raises(ValueError, match="confidence must be in"):
            performance_profile(good, [1.0], confidence=confidence)
    with pytest.raises(ValueError, match="n_resamples must be"):
        stratified_estimate(good, n_resamples=0)
    with pytest.raises(ValueError, match="members must be"):
        stratified_estimate(good, members="pooled")
    with pytest.raises(ValueError, match="statistic must be"):
        stratified_estimate(good, "median")
    with pytest.raises(ValueError, match="y must have shape"):
        probability_of_improvement(good, np.ones(3))
    with pytest.raises(ValueError, match="same number of scenarios"):
        probability_of_improvement(good, np.ones((2, 4, 4)))
    with pytest.raises(ValueError, match="taus must be"):
        performance_profile(good, [[1.0]])
