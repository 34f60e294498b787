"""Aggregate statistics with confidence intervals, in the manner of the rliable library.

Point estimates are the mean (success rates) and the interquartile mean (costs: robust to the
few episodes a controller barely survives); intervals are percentile bootstrap intervals over
the runs (training seeds × episodes pooled), with a fixed resampling seed so that a table is
reproducible. NumPy only: the comparison runs wherever the package does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["Estimate", "bootstrap_ci", "estimate", "iqm"]

#: Bootstrap resamples per interval.
N_RESAMPLES = 2000

#: Seed of the resampling generator.
BOOTSTRAP_SEED = 0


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
    statistic: Callable[..., NDArray[np.float64]],
    confidence: float = 0.95,
    n_resamples: int = N_RESAMPLES,
    seed: int = BOOTSTRAP_SEED,
) -> tuple[float, float]:
    """The percentile bootstrap interval of ``statistic`` (a function of an array and
    ``axis``) over ``values`` resampled with replacement."""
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


@dataclass(frozen=True)
class Estimate:
    """A point estimate with its 95 % interval and the number of runs behind it."""

    value: float
    low: float
    high: float
    runs: int

    def format(self, spec: str = ".2f") -> str:
        """``value [low, high]``, or ``–`` for no runs."""
        if self.runs == 0 or math.isnan(self.value):
            return "–"
        return f"{self.value:{spec}} [{self.low:{spec}}, {self.high:{spec}}]"


def estimate(values: ArrayLike, statistic: str = "mean") -> Estimate:
    """``"mean"`` or ``"iqm"`` of ``values`` with its bootstrap interval; NaN for no values."""
    functions = {"mean": lambda a, axis=-1: np.mean(a, axis=axis), "iqm": iqm}
    if statistic not in functions:
        raise ValueError(f"statistic must be 'mean' or 'iqm', got {statistic!r}")
    x = np.asarray(values, dtype=np.float64).ravel()
    if x.size == 0:
        return Estimate(math.nan, math.nan, math.nan, 0)
    fn = functions[statistic]
    low, high = bootstrap_ci(x, fn)
    return Estimate(float(fn(x)), low, high, int(x.size))
