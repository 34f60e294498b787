"""`baselines/training_summary.py`: one row per committed run, and a bad folder refused in one line."""

import subprocess
import sys
from pathlib import Path

from krang_env.learned import SETTINGS_FILE, SHIPPED_MODELS

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = ROOT / "baselines" / "training_summary.py"


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True, timeout=120)


def test_the_table_has_a_row_for_every_committed_run():
    done = run()
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    runs = len(SHIPPED_MODELS) + len(list((ROOT / "baselines" / "models").glob(f"*/{SETTINGS_FILE}")))
    assert len(lines) == 2 + runs
    # Every row has as many cells as the header: no label breaks the markdown table.
    assert {line.count("|") for line in lines} == {lines[0].count("|")}
    assert any("smoothness 0.1 (absolute)" in line for line in lines)
    assert sum("| history 8 | KrangBalanceNoisy-v0 |" in line for line in lines) == 5
    assert sum("| SB3 | PPO | plain | KrangBalanceHardKicks-v0 |" in line for line in lines) == 5
    # The library tells RLlib's PPO at 20 ms from SB3's: five seeds each.
    for library in ("SB3", "RLlib"):
        assert sum(f"| {library} | PPO | plain | KrangBalance20ms-v0 |" in line for line in lines) == 5


def test_a_folder_without_a_training_record_is_refused_in_one_line(tmp_path):
    done = run(str(tmp_path))
    assert done.returncode == 2
    assert done.stdout == ""
    (line,) = done.stderr.strip().splitlines()
    assert f"error: {tmp_path} has no {SETTINGS_FILE}: not a folder written by a training script" in line
