"""Aggregate statistics with confidence intervals, in the manner of the rliable library.

A controller family's data is an array of shape ``(members, scenarios, episodes)``: members
are the training seeds of a learned design (a designed controller has one), scenarios the
strata of a group, episodes the independent seeded episodes of one member on one scenario.
NaN marks an episode that is not counted (for instance the cost of an episode that fell).

Point estimates are rliable's (Agarwal et al., "Deep Reinforcement Learning at the Edge of
the Statistical Precipice", NeurIPS 2021), applied to the ``(members, scenarios)`` matrix of
per-cell episode means: the mean (rliable's ``aggregate_mean``: the mean over scenarios of
the mean over members), the interquartile mean (``aggregate_iqm``: the 25 % trimmed mean of
the flattened matrix, robust to the few episodes a controller barely survives), the
probability of improvement and the performance profile.

Intervals are percentile intervals of a seeds-first, scenario-stratified bootstrap. A
replicate resamples the members with replacement, then, within each chosen member and each
scenario, that scenario's episodes with replacement. Scenarios are strata: none is ever
resampled away, so an interval says how the result would move with other training seeds and
other episodes of the same scenarios, not with other scenarios. By default (``members=
"joint"``) one draw of members serves every scenario, because a member is one trained policy
that plays all of them: a weak seed is weak everywhere, and drawing it per scenario would
average that away. ``members="per_scenario"`` draws members afresh in each scenario, as
rliable's ``StratifiedBootstrap`` does (it assumes every task's runs are separate trainings);
with one episode per cell that is exactly rliable's bootstrap. A family with one member only
resamples episodes within scenarios.

NaN: a cell's mean is over its counted episodes; a cell with none counted drops out of the
aggregate (of its scenario's mean over members, and a scenario with no counted cell out of
the mean over scenarios; of the flattened matrix for the IQM and the profile; of its
scenario's comparison for the probability of improvement). Episodes that are not counted are
resampled like any other, so the number counted varies between replicates; a replicate with
nothing counted is left out of the percentiles, and an estimate with nothing counted is NaN.

Resampling uses a fixed seed so that a table is reproducible. NumPy only: the comparison
runs wherever the package does (the tests check it against rliable itself).

:func:`estimate` and :func:`bootstrap_ci` are the older pooled interval, which resamples all
of a family's episodes as if independent; they remain for tables built from pooled runs.
"""

# Why one long file: the statistics of one data layout, (members, scenarios, episodes), in
# rliable's manner: the aggregates and the bootstrap that resamples them belong together.

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Literal, Optional

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "Estimate",
    "Profile",
    "bootstrap_ci",
    "estimate",
    "iqm",
    "performance_profile",
    "probability_of_improvement",
    "stratified_estimate",
]

#: Bootstrap resamples per interval.
N_RESAMPLES = 2000

#: Seed of the resampling generator.
BOOTSTRAP_SEED = 0

#: Default coverage of an interval.
CONFIDENCE = 0.95

#: Draws held in memory at once (×8 bytes per array): replicates are drawn in chunks of this
#: size so that memory stays bounded for large data.
_CHUNK_DRAWS = 1 << 16

#: Most entries (×8 bytes) of the tables of episode-tuple sums the bootstrap draws from.
_TABLE_ENTRIES = 1 << 16

Members = Literal["joint", "per_scenario"]
_MEMBERS = ("joint", "per_scenario")


@dataclass(frozen=True)
class Estimate:
    """A point estimate with its interval, the number of counted runs behind it and what the
    interval is over (e.g. ``"95 % stratified bootstrap over 5 training seeds × 12 scenarios
    × 20 episodes"``; empty where not stated)."""

    value: float
    low: float
    high: float
    runs: int
    over: str = ""

    def format(self, spec: str = ".2f") -> str:
        """``value [low, high]``, or ``–`` for no runs."""
        if self.runs == 0 or math.isnan(self.value):
            return "–"
        return f"{self.value:{spec}} [{self.low:{spec}}, {self.high:{spec}}]"


@dataclass(frozen=True)
class Profile:
    """A performance profile: at each threshold ``taus[i]``, the fraction of (member,
    scenario) scores above it, with its interval (``None`` where none was asked for)."""

    taus: NDArray[np.float64]
    fraction: NDArray[np.float64]
    low: Optional[NDArray[np.float64]]
    high: Optional[NDArray[np.float64]]
    over: str = ""


# --- Stratified statistics -------------------------------------------------------------------


def stratified_estimate(
    data: ArrayLike,
    statistic: str = "mean",
    confidence: float = CONFIDENCE,
    n_resamples: int = N_RESAMPLES,
    seed: int = BOOTSTRAP_SEED,
    members: Members = "joint",
) -> Estimate:
    """The ``"mean"`` or ``"iqm"`` of ``data`` (shape ``(members, scenarios, episodes)``, NaN
    = not counted) over its matrix of cell means, with the stratified bootstrap interval of
    the module docstring; NaN with ``runs = 0`` where nothing is counted."""
    aggregates = {"mean": _aggregate_mean, "iqm": _aggregate_iqm}
    if statistic not in aggregates:
        raise ValueError(f"statistic must be 'mean' or 'iqm', got {statistic!r}")
    x = _check_data(data, "data")
    _check_bootstrap(confidence, n_resamples, members)
    aggregate = aggregates[statistic]
    runs = int(np.count_nonzero(~np.isnan(x)))
    over = _describe(x.shape, confidence, members)
    if runs == 0:
        return Estimate(math.nan, math.nan, math.nan, 0, over)
    value = float(aggregate(_cell_means(x)))
    rng = np.random.default_rng(seed)
    replicates = aggregate(_replicate_cells(x, n_resamples, rng, members))
    low, high = _percentile_interval(replicates, confidence)
    return Estimate(value, float(low), float(high), runs, over)


def probability_of_improvement(
    x: ArrayLike,
    y: ArrayLike,
    confidence: float = CONFIDENCE,
    n_resamples: int = N_RESAMPLES,
    seed: int = BOOTSTRAP_SEED,
    members: Members = "joint",
) -> Estimate:
    """rliable's probability of improvement of ``x`` over ``y`` (each of shape ``(members,
    scenarios, episodes)``, the same scenarios, any member and episode counts): in each
    scenario, P(X > Y) with ties counted 1/2 over the pairs of their members' cell means
    (the Mann-Whitney U statistic over ``n_x * n_y``), averaged over scenarios. The interval
    resamples ``x`` and ``y`` independently, each as in :func:`stratified_estimate` (as
    rliable's ``StratifiedIndependentBootstrap``); ``runs`` counts both sides' episodes."""
    a = _check_data(x, "x")
    b = _check_data(y, "y")
    if a.shape[1] != b.shape[1]:
        raise ValueError(f"x and y must have the same number of scenarios, got {a.shape[1]} and {b.shape[1]}")
    _check_bootstrap(confidence, n_resamples, members)
    runs = int(np.count_nonzero(~np.isnan(a)) + np.count_nonzero(~np.isnan(b)))
    over = _describe(a.shape, confidence, members, b.shape)
    value = float(_improvement(_cell_means(a), _cell_means(b)))
    if math.isnan(value):
        return Estimate(math.nan, math.nan, math.nan, 0, over)
    rng = np.random.default_rng(seed)
    cells_a = _replicate_cells(a, n_resamples, rng, members)
    cells_b = _replicate_cells(b, n_resamples, rng, members)
    low, high = _percentile_interval(_improvement(cells_a, cells_b), confidence)
    return Estimate(value, float(low), float(high), runs, over)


def performance_profile(
    data: ArrayLike,
    taus: ArrayLike,
    confidence: Optional[float] = None,
    n_resamples: int = N_RESAMPLES,
    seed: int = BOOTSTRAP_SEED,
    members: Members = "joint",
) -> Profile:
    """rliable's score distribution (``create_performance_profile`` with its default
    ``use_score_distribution=True``): at each of ``taus`` (1-D), the fraction of counted
    (member, scenario) cell means of ``data`` strictly above it; with ``confidence`` (e.g.
    0.95) also its stratified bootstrap interval, pointwise in tau."""
    x = _check_data(data, "data")
    t = np.asarray(taus, dtype=np.float64)
    if t.ndim != 1 or t.size == 0 or np.isnan(t).any():
        raise ValueError(f"taus must be a non-empty 1-D array without NaN, got shape {t.shape}")
    if confidence is None:
        return Profile(t, _fraction_above(_cell_means(x), t), None, None, "")
    _check_bootstrap(confidence, n_resamples, members)
    rng = np.random.default_rng(seed)
    replicates = _fraction_above(_replicate_cells(x, n_resamples, rng, members), t)
    low, high = _percentile_interval(replicates, confidence)
    fraction = _fraction_above(_cell_means(x), t)
    return Profile(t, fraction, low, high, _describe(x.shape, confidence, members))


# --- Aggregates over (..., members, scenarios) cell means, NaN cells dropped -----------------


def _nanmean(x: NDArray[np.float64], axis: int) -> NDArray[np.float64]:
    """The mean over ``axis`` of the non-NaN entries; NaN where there are none (without
    NumPy's warning, which would reach a user for an expected case)."""
    counted = ~np.isnan(x)
    total = np.where(counted, x, 0.0).sum(axis=axis)
    with np.errstate(invalid="ignore", divide="ignore"):
        return total / counted.sum(axis=axis)


def _aggregate_mean(cells: NDArray[np.float64]) -> NDArray[np.float64]:
    if not np.isnan(cells).any():
        # rliable's aggregate_mean, operation for operation.
        return cells.mean(axis=-2).mean(axis=-1)
    return _nanmean(_nanmean(cells, axis=-2), axis=-1)


def _aggregate_iqm(cells: NDArray[np.float64]) -> NDArray[np.float64]:
    flat = np.sort(cells.reshape(*cells.shape[:-2], -1), axis=-1)  # NaN sort last
    n = np.count_nonzero(~np.isnan(flat), axis=-1)
    cut = n // 4  # scipy's trim_mean: int(0.25 * n) cut from each end
    position = np.arange(flat.shape[-1])
    # A mask rather than a difference of cumulative sums: no cancellation when the trimmed
    # tails are large, which is what the IQM is for.
    middle = (position >= cut[..., None]) & (position < (n - cut)[..., None])
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(middle, flat, 0.0).sum(axis=-1) / (n - 2 * cut)


def _improvement(x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
    """P(X > Y) + P(X = Y) / 2 per scenario over counted member pairs, averaged over the
    scenarios where both sides have a counted member (NaN compares neither greater nor
    equal, so it only has to leave the pair count)."""
    a = x[..., :, None, :]
    b = y[..., None, :, :]
    wins = (a > b).sum(axis=(-3, -2)) + 0.5 * (a == b).sum(axis=(-3, -2))
    pairs = np.count_nonzero(~np.isnan(x), axis=-2) * np.count_nonzero(~np.isnan(y), axis=-2)
    with np.errstate(invalid="ignore", divide="ignore"):
        per_scenario = wins / pairs
    if not np.isnan(per_scenario).any():
        return per_scenario.mean(axis=-1)
    return _nanmean(per_scenario, axis=-1)


def _fraction_above(cells: NDArray[np.float64], taus: NDArray[np.float64]) -> NDArray[np.float64]:
    flat = cells.reshape(*cells.shape[:-2], -1)
    above = (flat[..., :, None] > taus).sum(axis=-2)
    with np.errstate(invalid="ignore", divide="ignore"):
        return above / np.count_nonzero(~np.isnan(flat), axis=-1)[..., None]


# --- The bootstrap ---------------------------------------------------------------------------


def _cell_means(x: NDArray[np.float64]) -> NDArray[np.float64]:
    if not np.isnan(x).any():
        return x.mean(axis=-1)
    return _nanmean(x, axis=-1)


def _replicate_cells(
    x: NDArray[np.float64], n_resamples: int, rng: np.random.Generator, members: Members
) -> NDArray[np.float64]:
    """``(n_resamples, members, scenarios)`` cell means of the seeds-first, scenario-stratified
    bootstrap (module docstring)."""
    n_members, n_scenarios, n_episodes = x.shape
    counted = ~np.isnan(x)
    has_nan = not counted.all()
    # Drawing k episodes at once: a uniform index into the table of sums over every ordered
    # k-tuple of a cell's episodes is k independent uniform episode draws, summed, so a
    # replicate needs E / k draws and gathers instead of E. k is as large as keeps the tables
    # in cache; the remainder E mod k takes one draw from a smaller table.
    k = 1
    while k < n_episodes and n_episodes ** (k + 1) * n_members * n_scenarios <= _TABLE_ENTRIES:
        k += 1
    whole, rest = divmod(n_episodes, k)
    parts = [(k, whole)] + ([(rest, 1)] if rest else [])
    values = np.where(counted, x, 0.0)
    tables = [
        (size, draws, _tuple_sums(values, size), _tuple_sums(counted.astype(np.float64), size)) for size, draws in parts
    ]
    out = np.empty((n_resamples, n_members, n_scenarios))
    chunk = max(1, _CHUNK_DRAWS // (n_members * n_scenarios * whole))
    for start in range(0, n_resamples, chunk):
        reps = min(chunk, n_resamples - start)
        draw_shape = (reps, n_members, 1 if members == "joint" else n_scenarios)
        member = rng.integers(0, n_members, size=draw_shape) if n_members > 1 else np.zeros(draw_shape, np.intp)
        if n_episodes == 1:
            out[start : start + reps] = x.ravel()[member * n_scenarios + np.arange(n_scenarios)]
            continue
        total = np.zeros((reps, n_members, n_scenarios))
        count = np.zeros_like(total)
        for size, draws, sums, counts in tables:
            entries = n_episodes**size
            cell_start = (member * n_scenarios + np.arange(n_scenarios)) * entries
            index = rng.integers(0, entries, size=(reps, n_members, n_scenarios, draws))
            index += cell_start[..., None]
            total += sums.ravel().take(index).sum(axis=-1)
            if has_nan:
                count += counts.ravel().take(index).sum(axis=-1)
        if has_nan:
            with np.errstate(invalid="ignore", divide="ignore"):
                out[start : start + reps] = total / count
        else:
            out[start : start + reps] = total / n_episodes
    return out


def _tuple_sums(x: NDArray[np.float64], k: int) -> NDArray[np.float64]:
    """``(members, scenarios, E**k)``: per cell, the sum over each ordered k-tuple of its E
    episodes, tuple ``(i_1, ..., i_k)`` at index ``i_1 E^(k-1) + ... + i_k``."""
    sums = x
    for _ in range(k - 1):
        sums = (sums[..., :, None] + x[..., None, :]).reshape(*x.shape[:2], -1)
    return sums


def _percentile_interval(
    replicates: NDArray[np.float64], confidence: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The percentile interval over the first axis, leaving out replicates with nothing
    counted (NaN); NaN where every replicate is NaN."""
    alpha = (1.0 - confidence) / 2.0
    if not np.isnan(replicates).any():
        low, high = np.quantile(replicates, [alpha, 1.0 - alpha], axis=0)
        return low, high
    with np.errstate(invalid="ignore"):
        empty = np.isnan(replicates).all(axis=0)
        filled = np.where(empty, 0.0, replicates)  # a placeholder, set back to NaN below
        low, high = np.nanquantile(filled, [alpha, 1.0 - alpha], axis=0)
    return np.where(empty, np.nan, low), np.where(empty, np.nan, high)


def _describe(
    shape: tuple[int, ...], confidence: float, members: Members, other: Optional[tuple[int, ...]] = None
) -> str:
    def sizes(s: tuple[int, ...]) -> str:
        parts = [] if s[0] == 1 else [f"{s[0]} training seeds"]
        parts += [f"{s[1]} scenario{'s' * (s[1] != 1)}", f"{s[2]} episode{'s' * (s[2] != 1)}"]
        return " × ".join(parts)

    text = f"{100 * confidence:g} % stratified bootstrap over {sizes(shape)}"
    if other is not None:
        text += f" against {sizes(other)}"
    if members == "per_scenario" and max(shape[0], (other or shape)[0]) > 1:
        text += " (seeds drawn per scenario)"
    return text


def _check_data(data: ArrayLike, name: str) -> NDArray[np.float64]:
    try:
        x = np.asarray(data, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise TypeError(f"{name} must be a numeric array of shape (members, scenarios, episodes): {error}") from None
    if x.ndim != 3:
        raise ValueError(f"{name} must have shape (members, scenarios, episodes), got {x.ndim} dimensions")
    if x.size == 0:
        raise ValueError(f"{name} must have at least one member, scenario and episode, got shape {x.shape}")
    if np.isinf(x).any():
        raise ValueError(f"{name} must be finite or NaN (not counted), got an infinite entry")
    return x


def _check_bootstrap(confidence: float, n_resamples: int, members: str) -> None:
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    if isinstance(n_resamples, bool) or not isinstance(n_resamples, (int, np.integer)) or n_resamples < 1:
        raise ValueError(f"n_resamples must be an integer >= 1, got {n_resamples!r}")
    if members not in _MEMBERS:
        raise ValueError(f"members must be one of {_MEMBERS}, got {members!r}")


# --- The pooled interval ---------------------------------------------------------------------


def iqm(values: ArrayLike, axis: int = -1) -> NDArray[np.float64] | float:
    """The interquartile mean: the mean of the middle 50 % of the values (the 25 % trimmed
    mean, as ``scipy.stats.trim_mean(values, 0.25)`` and rliable's ``aggregate_iqm``)."""
    x = np.sort(np.asarray(values, dtype=np.float64), axis=axis)
    n = x.shape[axis]
    if n == 0:
        raise ValueError("iqm of no values")
    cut = int(0.25 * n)
    middle = np.take(x, np.arange(cut, n - cut), axis=axis)
    return middle.mean(axis=axis)


def bootstrap_ci(
    values: ArrayLike,
    statistic: Callable[..., NDArray[np.floating[Any]] | np.floating[Any] | float],
    confidence: float = CONFIDENCE,
    n_resamples: int = N_RESAMPLES,
    seed: int = BOOTSTRAP_SEED,
) -> tuple[float, float]:
    """The percentile bootstrap interval of ``statistic`` (a function of an array and
    ``axis``) over ``values`` pooled and resampled with replacement as if independent."""
    x = np.asarray(values, dtype=np.float64).ravel()
    if x.size == 0:
        raise ValueError("bootstrap of no values")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    rng = np.random.default_rng(seed)
    samples = x[rng.integers(0, x.size, size=(n_resamples, x.size))]
    stats = statistic(samples, axis=-1)
    alpha = (1.0 - confidence) / 2.0
    low, high = np.quantile(stats, [alpha, 1.0 - alpha])
    return float(low), float(high)


def estimate(values: ArrayLike, statistic: str = "mean") -> Estimate:
    """``"mean"`` or ``"iqm"`` of ``values`` pooled, with :func:`bootstrap_ci`'s interval; NaN
    for no values."""
    functions = {"mean": lambda a, axis=-1: np.mean(a, axis=axis), "iqm": iqm}
    if statistic not in functions:
        raise ValueError(f"statistic must be 'mean' or 'iqm', got {statistic!r}")
    x = np.asarray(values, dtype=np.float64).ravel()
    if x.size == 0:
        return Estimate(math.nan, math.nan, math.nan, 0)
    fn = functions[statistic]
    low, high = bootstrap_ci(x, fn)
    return Estimate(float(fn(x)), low, high, int(x.size), "95 % bootstrap over pooled episodes")
