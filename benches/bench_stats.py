"""Time of the comparison's stratified bootstrap for a full table: 6 families × 5 training
seeds × 12 scenarios × 20 episodes, 2000 replicates each, success rate (mean) and cost (IQM).

`python benches/bench_stats.py [--repeats R]` prints the best of R rounds per statistic.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from krang_env.studies.comparison.stats import stratified_estimate

FAMILIES, MEMBERS, SCENARIOS, EPISODES = 6, 5, 12, 20


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    shape = (MEMBERS, SCENARIOS, EPISODES)
    data = {
        "mean": [(rng.random(shape) < 0.9).astype(float) for _ in range(FAMILIES)],
        "iqm": [np.where(rng.random(shape) < 0.9, rng.lognormal(size=shape), np.nan) for _ in range(FAMILIES)],
    }
    for statistic, families in data.items():
        best = np.inf
        for _ in range(args.repeats):
            start = time.perf_counter()
            for family in families:
                stratified_estimate(family, statistic)
            best = min(best, time.perf_counter() - start)
        print(f"{statistic:>4} ({FAMILIES} families, {shape}, 2000 replicates): {best * 1e3:.1f} ms")


if __name__ == "__main__":
    main()
