"""`baselines/targets.py`: each target checked seed by seed on a comparison run's CSVs, a family
meeting a target only when every seed does, and a folder that is not a run refused in one line."""

import csv
import runpy
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = ROOT / "baselines" / "targets.py"
targets = runpy.run_path(str(SCRIPT), run_name="targets_script")

RESIDUAL = "SAC + LQR (tuned) [KrangBalanceRobust-v0]"
#: (group, scenario) of the synthetic run: one plant-error scenario every linear reference keeps
#: up and one that none keeps.
SCENARIOS = [
    ("nominal", "nominal"),
    ("kicks, 50 A", "impulse_2000N_saturated"),
    ("plant error", "model_body_mass_140pct_as_plant"),
    ("plant error", "model_body_mass_20pct_as_plant"),
    ("COM bias", "com_bias_2deg"),
    ("phi noise", "noise_2deg"),
    ("phi noise", "noise_5deg"),
]
FIELDS = (
    "family,label,training_seed,group,scenario,episode_seed,success,cost,time_alive,duration,cost_no_x,"
    "current_squared,chatter,max_abs_x,x_return_time,success_within_travel"
)


def episodes(family, label, *, cost=100.0, chatter=0.01, falls=(), x_back=False):
    """20 episodes of every scenario; those of the scenarios in ``falls`` fall, and the plant
    error the references cannot hold falls for everyone."""
    for group, scenario in SCENARIOS:
        for seed in range(20):
            up = scenario not in falls and scenario != "model_body_mass_20pct_as_plant"
            yield {
                "family": family,
                "label": label,
                "group": group,
                "scenario": scenario,
                "episode_seed": seed,
                "success": up,
                "cost_no_x": cost * (1 + seed / 100),
                "chatter": chatter,
                "x_return_time": 3.0 if (x_back and up) else ("inf" if up else "nan"),
            }


def write_run(folder: Path, members) -> Path:
    folder.mkdir()
    kicks = {m["label"]: m.pop("kick", 0.95) for m in members}
    rows = [
        *episodes("LQR (Q = I)", "LQR (Q = I)"),
        *episodes("LQR (tuned)", "LQR (tuned)", cost=60.0),
        *(row for m in members for row in episodes(**m)),
    ]
    with (folder / "runs.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, FIELDS.split(","), restval="")
        writer.writeheader()
        writer.writerows(rows)
    with (folder / "robustness.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, ["controller", "member", "kick_share_of_bound"])
        writer.writeheader()
        for m in members:
            writer.writerow({"controller": m["family"], "member": m["label"], "kick_share_of_bound": kicks[m["label"]]})
    return folder


def member_checks(folder: Path, label: str, residual: bool = False):
    runs, _ = targets["read_runs"](folder / "runs.csv")
    shares = targets["read_kick_shares"](folder / "robustness.csv")
    return {name: check.met for name, check in targets["checks"](label, runs, shares, residual).items()}


def test_a_member_as_good_as_the_reference_at_half_its_cost_meets_every_target(tmp_path):
    folder = write_run(tmp_path / "run", [{"family": "TD3", "label": "TD3 s0", "cost": 50.0}])
    assert member_checks(folder, "TD3 s0") == dict.fromkeys(targets["TARGETS"], True)


def test_each_target_fails_on_its_own_shortfall(tmp_path):
    members = [
        {"family": "TD3", "label": "TD3 s0", "kick": 0.89},
        {"family": "TD3", "label": "TD3 s1", "falls": ("model_body_mass_140pct_as_plant",)},
        {"family": "TD3", "label": "TD3 s2", "falls": ("noise_5deg",)},
        {"family": "TD3", "label": "TD3 s3", "cost": 101.0},
        {"family": "TD3", "label": "TD3 s4", "chatter": 0.021},
    ]
    folder = write_run(tmp_path / "run", [dict(m) for m in members])
    for m, failing in zip(members, targets["TARGETS"]):
        met = member_checks(folder, m["label"])
        assert [name for name, ok in met.items() if not ok] == [failing], m["label"]


def test_a_plant_error_no_linear_reference_keeps_is_not_demanded(tmp_path):
    # Every member falls in the 20 % body mass scenario, the references too.
    folder = write_run(tmp_path / "run", [{"family": "TD3", "label": "TD3 s0"}])
    assert member_checks(folder, "TD3 s0")["plant, COM"] is True


def test_a_residual_is_held_to_its_reference(tmp_path):
    members = [
        {"family": RESIDUAL, "label": f"{RESIDUAL} s0", "cost": 50.0, "x_back": True},
        {"family": RESIDUAL, "label": f"{RESIDUAL} s1", "cost": 70.0, "falls": ("impulse_2000N_saturated",)},
    ]
    folder = write_run(tmp_path / "run", [dict(m) for m in members])
    best = member_checks(folder, f"{RESIDUAL} s0", residual=True)
    assert best["≥ tuned"] and best["cheaper than tuned"] and best["x back"]
    worse = member_checks(folder, f"{RESIDUAL} s1", residual=True)
    assert worse["≥ tuned"] is False and worse["cheaper than tuned"] is False and worse["x back"] is None
    family_row = next(line for line in targets["table"](folder).splitlines() if line.startswith(f"| {RESIDUAL} |"))
    assert "✗ (1 of 2)" in family_row


def test_a_folder_that_is_not_a_run_is_refused_in_one_line(tmp_path):
    done = subprocess.run([sys.executable, str(SCRIPT), "--results", str(tmp_path)], capture_output=True, text=True)
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and "--results" in done.stderr and "runs.csv" in done.stderr
