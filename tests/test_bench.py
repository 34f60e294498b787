"""Smoke test of the benchmark of issue 4 (krang_env.bench): it runs and prints its one table.

No speed is asserted (timed tests are forbidden: the numbers depend on the machine and its
load); only that every row is there and holds finite, positive numbers.
"""

import math
import re

from krang_env import bench


def test_quick_benchmark_prints_every_row_with_finite_positive_numbers(capsys):
    report = bench.run(["--quick", "--no-cargo", "--repeats", "1", "--min-time", "0.002"])
    out = capsys.readouterr().out

    assert out.startswith("command: ")
    assert "os.cpu_count()" in out and "numpy" in out
    for label in bench.LABELS.values():
        assert label in out, label
    assert "unavailable: --no-cargo" in out

    timed = [r for r in report.rows if r.value is None]
    assert {r.label for r in timed} >= {
        bench.LABELS[k]
        for k in ("vector", "cartpole_vector", "numpy", "sync", "single", "cartpole_single", "rollout", "dummy_vecenv")
    }
    for row in timed:
        assert math.isfinite(row.rate) and row.rate > 0, row
        assert math.isfinite(row.us_per_call) and row.us_per_call > 0, row
    vector_ns = {r.n for r in timed if r.label == bench.LABELS["vector"]}
    assert vector_ns == set(bench.QUICK_NS)

    memory = next(r for r in report.rows if r.label == bench.LABELS["memory"])
    added = float(re.match(r"(-?[\d.]+) MB", memory.value).group(1))
    assert math.isfinite(added) and added > 0

    assert len(report.checks) == 8
    for check in report.checks:
        assert check.status in {"PASS", "MISS", "N/A"}
        assert f"{check.status:4}  {check.name}" in out
    assert "NumPy RK4 vs Rust env" in out
