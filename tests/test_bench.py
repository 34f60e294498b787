"""Smoke test of the speed benchmark (benches/bench.py): it runs and prints its one table.

No speed is asserted (timed tests would depend on the machine and its load); only that every
row is there and holds finite, positive numbers, and that every target gets a verdict.
"""

import math
import os
import re
import subprocess
import sys
from pathlib import Path

BENCHES = Path(__file__).resolve().parent.parent / "benches"
sys.path.insert(0, str(BENCHES))

import bench  # noqa: E402
from bench_rows import LABELS  # noqa: E402


def test_quick_benchmark_prints_every_row_with_finite_positive_numbers(capsys):
    report = bench.run(["--quick", "--no-cargo", "--repeats", "1", "--min-time", "0.002"])
    out = capsys.readouterr().out

    assert out.startswith("command: python benches/bench.py --quick")
    assert "os.cpu_count()" in out and "numpy" in out
    for label in LABELS.values():
        assert label in out, label
    assert "unavailable: --no-cargo" in out

    timed = [r for r in report.rows if r.value is None]
    assert {r.label for r in timed} >= {
        LABELS[k]
        for k in (
            "vector",
            "vector_nocopy",
            "reset",
            "cartpole_vector",
            "numpy",
            "sync",
            "single",
            "cartpole_single",
            "rollout",
            "simulate",
            "simulate_tiny",
            "dummy_vecenv",
        )
    }
    for row in timed:
        assert math.isfinite(row.rate) and row.rate > 0, row
        assert math.isfinite(row.us_per_call) and row.us_per_call > 0, row
    vector_ns = {r.n for r in timed if r.label == LABELS["vector"]}
    assert vector_ns == set(bench.QUICK_NS)

    memory = next(r for r in report.rows if r.label == LABELS["memory"])
    added = float(re.match(r"(-?[\d.]+) MB", memory.value).group(1))
    assert math.isfinite(added) and added > 0

    assert len(report.checks) == 13
    for check in report.checks:
        assert check.status in {"PASS", "MISS", "N/A"}
        assert f"{check.status:4}  {check.name}" in out
    assert "NumPy RK4 vs Rust env" in out


def test_the_checkouts_benchmark_runs_as_a_script_and_its_help_names_it():
    # The script finds the checkout's own package, as the tests do (not another installed copy).
    path = os.pathsep.join(p for p in (str(BENCHES.parent), os.environ.get("PYTHONPATH", "")) if p)
    done = subprocess.run(
        [sys.executable, str(BENCHES / "bench.py"), "--help"],
        capture_output=True,
        text=True,
        check=True,
        env={**os.environ, "PYTHONPATH": path},
    )
    assert done.stdout.startswith("usage: python benches/bench.py")
    assert "--no-cargo" in done.stdout and "80 s" in done.stdout


def test_the_cli_says_where_the_benchmark_is_without_depending_on_it(capsys):
    """The package does not reach into the checkout: ``krang-env bench`` names the script."""
    from krang_env import cli

    assert cli.main(["bench", "--quick"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("krang-env bench: error: ")
    assert "python benches/bench.py" in err
