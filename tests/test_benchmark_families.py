"""`baselines/compare.py`'s default members: the shipped balancers and every committed seed of
the benchmark's families, and none of the studies' folders."""

import re
import runpy
from collections import Counter
from pathlib import Path

from krang_env.learned import SETTINGS_FILE, SHIPPED_MODELS

ROOT = Path(__file__).resolve().parent.parent
MODELS = ROOT / "baselines" / "models"


def benchmark_members() -> list[str]:
    # Run as a module of another name, so that the script's `__main__` block stays out.
    script = runpy.run_path(str(ROOT / "baselines" / "compare.py"), run_name="benchmark_script")
    return script["models"]()


def test_the_benchmark_runs_the_shipped_models_then_every_seed_of_its_families():
    members = benchmark_members()
    assert members[: len(SHIPPED_MODELS)] == list(SHIPPED_MODELS)
    folders = [Path(m) for m in members[len(SHIPPED_MODELS) :]]
    assert all(f.parent == MODELS and (f / SETTINGS_FILE).is_file() for f in folders)
    assert [f.name for f in folders] == sorted(f.name for f in folders)
    family = Counter(re.sub(r"_s\d+$", "", f.name) for f in folders)
    # Seed 0 of the 2 ms families and of the residual SAC ships inside the package; five
    # training seeds per family.
    assert family == {
        "ppo": 4,
        "sac": 4,
        "td3": 4,
        "ppo_20ms": 5,
        "sac_20ms": 5,
        "td3_20ms": 5,
        "rllib_ppo_20ms": 5,
        "sac_residual": 4,
        "ppo_hardkicks": 5,
    }


def test_the_studies_folders_are_left_to_their_own_commands():
    chosen = {Path(m).name for m in benchmark_members()}
    studies = {p.parent.name for p in MODELS.glob(f"*/{SETTINGS_FILE}")} - chosen
    assert studies, "the studies' folders exist"
    prefixes = ("td3_noisy", "td3_realistic", "td3_residual", "td3_smooth", "sac_residual_smooth")
    assert all(name.startswith(prefixes) for name in studies), sorted(studies)
