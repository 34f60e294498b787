"""The comparison: its statistics against SciPy, the robustness search against brute force,
and a smoke run of training and comparing every algorithm."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from krang_env.control.policies import LQRPolicy
from krang_env.evaluation.scenarios import get
from krang_env.studies.comparison import (
    GROUPS,
    REALISM_GROUPS,
    SUITES,
    Comparison,
    Controller,
    compare,
    estimate,
    iqm,
    largest_kick,
    largest_tilt,
    reference_controllers,
    suite,
    survives,
)
from krang_env.studies.comparison.cli import main as compare_main
from krang_env.studies.comparison.runner import FALL_COST_RATE, REFERENCE_FAMILY, Run
from krang_env.studies.comparison.stats import bootstrap_ci

ROOT = Path(__file__).resolve().parent.parent


def test_iqm_is_scipys_25_percent_trimmed_mean():
    stats = pytest.importorskip("scipy.stats")
    rng = np.random.default_rng(1)
    for n in (4, 5, 17, 100):
        x = rng.lognormal(size=n)
        assert iqm(x) == pytest.approx(stats.trim_mean(x, 0.25), rel=1e-12)
    assert iqm([1.0, 2.0, 3.0, 1000.0]) == 2.5


def test_bootstrap_interval_agrees_with_scipy_and_covers_the_estimate():
    stats = pytest.importorskip("scipy.stats")
    x = np.random.default_rng(2).normal(3.0, 1.0, size=200)
    low, high = bootstrap_ci(x, lambda a, axis=-1: np.mean(a, axis=axis))
    ref = stats.bootstrap((x,), np.mean, method="percentile", n_resamples=4000, random_state=0).confidence_interval
    # Both are Monte Carlo intervals: they agree to the resampling error, ~2 % of the width.
    width = ref.high - ref.low
    assert abs(low - ref.low) < 0.1 * width and abs(high - ref.high) < 0.1 * width
    assert low < x.mean() < high


def test_estimate_of_constant_and_empty_runs():
    e = estimate([1.0] * 10)
    assert (e.value, e.low, e.high, e.runs) == (1.0, 1.0, 1.0, 10)
    assert e.format(".2f") == "1.00 [1.00, 1.00]"
    empty = estimate([], "iqm")
    assert empty.runs == 0 and math.isnan(empty.value) and empty.format() == "–"
    with pytest.raises(ValueError, match="statistic must be"):
        estimate([1.0], "median")


def test_suites_name_real_scenarios_and_model_errors_become_plant_errors():
    for name in SUITES:
        groups = suite(name)
        assert set(groups) <= set(GROUPS) | set(REALISM_GROUPS)
        for scenarios in groups.values():
            for s in scenarios:
                assert "model_params" not in s.policy_overrides, s.name
    plant = suite({"g": ["model_body_mass_180pct"]})["g"][0]
    assert plant.name == "model_body_mass_180pct_as_plant" and plant.reset_options["params"] is not None
    with pytest.raises(ValueError, match="suite must be one of"):
        suite("huge")
    with pytest.raises(KeyError, match="unknown scenario"):
        suite({"g": ["nope"]})


def test_largest_kick_is_the_survival_boundary():
    """LQR as in the report's section 4.3 scenarios (no position gain) survives the found kick
    and every kick up to 1 kN below it on a grid, with either sign, and falls 1 kN above it.
    (Within a few hundred N of the boundary survival is not monotonic in the force.)"""
    policy = LQRPolicy().with_overrides(**get("impulse_9000N_saturated").policy_overrides)
    kick = largest_kick(policy, resolution=25.0)
    assert 11_000 < kick < 14_000
    below = np.linspace(kick - 1000.0, kick, 9)
    ok = survives(policy, impulses=[(s * f, 0.0, 0.1) for s in (1, -1) for f in below])
    assert ok.all()
    assert not survives(policy, impulses=[(kick + 1000.0, 0.0, 0.1), (-kick - 1000.0, 0.0, 0.1)]).any()


def test_largest_tilt_is_the_region_of_attraction():
    policy = LQRPolicy().with_overrides(**get("tilt_20deg").policy_overrides)
    tilt = largest_tilt(policy, resolution=1e-3)
    assert math.radians(26) < tilt < math.radians(28.6)
    below = np.linspace(tilt - 0.05, tilt, 11)
    assert survives(policy, initial_states=[(s * t, 0, 0, 0) for s in (1, -1) for t in below]).all()
    assert not survives(policy, initial_states=[(tilt + 0.01, 0, 0, 0), (-tilt - 0.01, 0, 0, 0)]).any()


def test_compare_pools_members_and_writes_tables(tmp_path):
    lqr = LQRPolicy()
    controllers = [Controller("twin", "twin a", lqr, 0), Controller("twin", "twin b", lqr, 1), *reference_controllers()]
    result = compare(
        controllers, suite={"kicks": ["impulse_2000N_saturated", "tilt_25deg"]}, episodes=3, robustness=False
    )
    assert result.families == ("twin", "LQR (Q = I)", "LQR (tuned)", "LQG", "MPC")
    runs = [r for r in result.runs if r.family == "twin"]
    assert len(runs) == 2 * 2 * 3
    twin = result.summary("twin", "kicks")
    lqr = result.summary("LQR (Q = I)", "kicks")
    # Two members of the same policy pool to the policy's own figures, with twice the runs.
    assert twin.extent == (2, 2, 3) and lqr.extent == (1, 2, 3)
    assert twin.success.runs == 2 * lqr.success.runs and twin.success.value == lqr.success.value
    # The twins are the reference itself, episode by episode.
    assert twin.paired_cost.value == 1.0 and twin.penalised_cost.value == 1.0
    assert twin.chatter.value == pytest.approx(lqr.chatter.value)
    assert "2 training seeds × 2 scenarios × 3 episodes" in twin.success.over
    paths = result.write(tmp_path)
    with open(paths["summary"]) as f:
        rows = list(csv.DictReader(f))
    assert {r["controller"] for r in rows} == {"twin", "LQR (Q = I)", "LQR (tuned)", "LQG", "MPC"}
    assert all(math.isfinite(float(r["success"])) for r in rows)
    assert {r["members_scenarios_episodes"] for r in rows if r["controller"] == "twin"} == {"2x2x3"}
    assert "| kicks |" in Path(paths["markdown"]).read_text()
    with pytest.raises(ValueError, match="labels must be unique"):
        compare([controllers[0], controllers[0]], suite={"g": ["nominal"]})


def _run(family, scenario, seed, success, cost, time_alive=10.0):
    return Run(
        family=family,
        label=family,
        training_seed=None,
        group="g",
        scenario=scenario,
        episode_seed=seed,
        success=success,
        cost=cost,
        time_alive=time_alive,
        duration=10.0,
        cost_no_x=cost,
    )


def test_falling_on_the_hard_episodes_never_lowers_a_cost():
    """A controller that drops the hard episodes (which cost the reference most) and matches
    the reference elsewhere: the cost over its own survivors would flatter it; the paired cost
    says it is the reference's equal where both stood, the penalised one that it is worse."""
    runs = []
    for seed in range(6):
        runs.append(_run(REFERENCE_FAMILY, "easy", seed, True, 10.0 + seed))
        runs.append(_run(REFERENCE_FAMILY, "hard", seed, True, 400.0 + seed))
        runs.append(_run("dropper", "easy", seed, True, 10.0 + seed))
        runs.append(_run("dropper", "hard", seed, seed % 2 == 0, 400.0 + seed if seed % 2 == 0 else 50.0, 2.0))
    controllers = tuple(Controller(f, f, LQRPolicy()) for f in (REFERENCE_FAMILY, "dropper"))
    result = Comparison(suite="custom", episodes=6, seed=0, controllers=controllers, groups=("g",), runs=runs)
    dropper = result.summary("dropper", "g")
    # The naive figure: the mean cost over its own survivors is below the reference's.
    own = np.mean([r.cost_no_x for r in runs if r.family == "dropper" and r.success])
    ref = np.mean([r.cost_no_x for r in runs if r.family == REFERENCE_FAMILY])
    assert own < ref
    assert dropper.paired_cost.value == pytest.approx(1.0)
    assert dropper.paired_cost.runs == 9  # the 6 easy and the 3 hard episodes both kept up
    assert dropper.penalised_cost.value > 1.0
    assert dropper.success.value == pytest.approx(0.75)
    fallen = [r for r in runs if not r.success][0]
    assert fallen.penalised_cost == pytest.approx(50.0 + FALL_COST_RATE * 8.0)


def test_references_by_name():
    assert [c.family for c in reference_controllers([10], ["mpc", "lqr"])] == [
        "LQR (Q = I)",
        "MPC",
        "LQR (Q = I, 20 ms)",
    ]
    assert reference_controllers(names=["mpc"])[0].searches == ("kick", "tilt")
    with pytest.raises(ValueError, match="references"):
        reference_controllers(names=["pid"])


def test_held_reference_for_a_slower_decision_period():
    refs = reference_controllers([1, 10])
    assert [c.family for c in refs] == ["LQR (Q = I)", "LQR (tuned)", "LQG", "MPC", "LQR (Q = I, 20 ms)"]
    assert refs[4].policy.action_repeat == 10 and refs[4].policy.policy.control_period == pytest.approx(0.02)


def test_cli_bad_model_and_scenario_are_one_line(capsys):
    assert compare_main(["--models", "nope", "--no-plots"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'nope' is neither a shipped model" in err[0]
    assert compare_main(["--models", "--scenarios", "zzz", "--no-plots"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["krang-env compare: error: unknown scenario 'zzz'; see krang_env.evaluation.scenarios.names()"]


def test_smoke_train_every_algorithm_then_compare(tmp_path, capsys):
    """A few hundred steps of PPO, SAC and TD3 through the trainer behind
    baselines/train_sb3.py, on the checkout's hyperparameter files, then the comparison on two
    scenarios: every file is written and every number is finite."""
    pytest.importorskip("matplotlib")
    pytest.importorskip("stable_baselines3")
    pytest.importorskip("yaml")
    from krang_env.training import sb3 as train

    hyperparams = Path(__file__).resolve().parent.parent / "baselines" / "hyperparams"
    models = []
    for algo in ("ppo", "sac", "td3"):
        out = tmp_path / algo
        train.main(
            ["--algo", algo, "-n", "600", "--n-envs", "2", "--out", str(out), "--eval-episodes", "2", "--no-progress"],
            hyperparams,
        )
        settings = json.loads((out / "krang.json").read_text())
        assert settings["algo"] == algo and settings["action_repeat"] == 1 and settings["action_scale"] == 50.0
        assert settings["env_kwargs"]["reward_current_weight"] == 0.1
        assert len(settings["observation_normalization"]["mean"]) == 4
        assert (out / "actor.npz").is_file()  # what load() reads, so that nothing is unpickled
        evaluation = json.loads((out / "eval.json").read_text())
        assert evaluation["LQR"]["success_rate"] == 1.0 and 0.0 <= evaluation["policy"]["success_rate"] <= 1.0
        models.append(str(out))
    out = tmp_path / "comparison"
    status = compare_main(
        [
            "--models",
            *models,
            # The MPC's robustness searches take minutes (each saturated step is a QP solve);
            # test_references_by_name covers the option.
            "--references",
            "lqr",
            "tuned",
            "lqg",
            "--scenarios",
            "nominal",
            "impulse_9000N_saturated",
            "--episodes",
            "2",
            "--out",
            str(out),
        ]
    )
    assert status == 0
    for name in (
        "comparison.md",
        "summary.csv",
        "runs.csv",
        "robustness.csv",
        "success.png",
        "robustness.png",
        "frontier.png",
        "kicks.png",
    ):
        assert (out / name).stat().st_size > 0, name
    with open(out / "summary.csv") as f:
        rows = list(csv.DictReader(f))
    assert {r["controller"] for r in rows} == {"LQR (Q = I)", "LQR (tuned)", "LQG", "PPO", "SAC", "TD3"}
    assert all(math.isfinite(float(r["success"])) for r in rows)
    with open(out / "robustness.csv") as f:
        for row in csv.DictReader(f):
            assert math.isfinite(float(row["largest_kick_N"])) and math.isfinite(float(row["largest_tilt_rad"]))
            # A few hundred training steps may balance nothing; the references tolerate noise.
            assert 0.0 <= float(row["largest_noise_rad"]) <= 1.0
            assert float(row["largest_noise_rad"]) > 0.0 or not row["controller"].startswith("LQR")
    assert "| nominal |" in capsys.readouterr().out


def test_noise_enters_the_robustness_rows_table_and_frontier(tmp_path):
    pytest.importorskip("matplotlib")
    from krang_env.studies.comparison.plots import nominal_cost, plot_frontier

    lqr = Controller("LQR (Q = I)", "LQR (Q = I)", LQRPolicy())
    result = compare([lqr], suite={"nominal": ["nominal"]}, episodes=2, robustness=False)
    result.robustness[lqr.label] = (12_600.0, 0.47, 0.35)
    (row,) = result.robustness_rows()
    assert row["largest_noise_rad"] == 0.35 and row["largest_noise_deg"] == pytest.approx(math.degrees(0.35))
    assert "| largest phi noise (deg std) |" in result.to_markdown()
    assert f"| {math.degrees(0.35):.1f} |" in result.to_markdown()
    costs = [r.cost_no_x for r in result.runs if r.success]
    assert nominal_cost(result, lqr.label) == pytest.approx(np.mean(costs))  # IQM of two is their mean
    assert math.isnan(nominal_cost(result, "nobody"))
    plot_frontier(result, tmp_path / "frontier.png")
    assert (tmp_path / "frontier.png").stat().st_size > 0


def test_robustness_rows_group_members_by_family_then_seed():
    lqr = LQRPolicy()
    controllers = [Controller("A", "A s1", lqr, 1), Controller("B", "B s0", lqr, 0), Controller("A", "A s0", lqr, 0)]
    result = compare(controllers, suite={"g": ["nominal"]}, episodes=1, robustness=False)
    result.robustness = {c.label: (1.0, 0.1, 0.01) for c in controllers}
    assert [r["member"] for r in result.robustness_rows()] == ["A s0", "A s1", "B s0"]


def test_a_search_left_out_shows_as_a_dash():
    lqr = Controller("LQR (Q = I)", "LQR (Q = I)", LQRPolicy(), searches=())
    result = compare([lqr], suite={"nominal": ["nominal"]}, episodes=1, robustness=True)
    (row,) = result.robustness_rows()
    assert all(math.isnan(row[k]) for k in ("largest_kick_N", "largest_tilt_rad", "largest_noise_rad"))
    assert "| LQR (Q = I) | LQR (Q = I) | – | – | – | – | – |" in result.to_markdown()
