"""The scenario registry (krang_env.evaluation.scenarios) and the evaluation harness (krang_env.evaluation)."""

from __future__ import annotations

import csv
import dataclasses
import math

import numpy as np
import pytest

from krang_env import KrangParams
from krang_env._core import rollout
from krang_env.control.policies import LQGPolicy, LQRPolicy
from krang_env.control.settling import settling_time
from krang_env.envs.task import native_seed
from krang_env.evaluation import COLUMNS, NormalizedPolicy, cli, evaluate, load_sb3_policy, scenarios

STUDY = [
    "nominal",
    "impulse_2000N_saturated",
    "impulse_9000N",
    "impulse_9000N_saturated",
    "noise_20deg",
    "noise_20deg_kalman",
]


class ZeroPolicy:
    """Not an LQR: no with_overrides; commands no current at all."""

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return np.zeros((len(observation), 1), dtype=np.float32), state


@pytest.fixture(scope="module")
def lqr_results():
    return evaluate(LQRPolicy(), STUDY, episodes=2, seed=0)


# -- the registry -----------------------------------------------------------------------------


def test_registry_covers_every_study_of_section_4():
    required = ["nominal"]
    for force in (500, 2000, 3000, 9000):
        required += [f"impulse_{force}N", f"impulse_{force}N_saturated"]
    required += [f"period_{ms}ms" for ms in (2, 10, 50, 100, 200, 300, 500)]
    for deg in ("2deg", "5deg", "20deg"):
        required += [f"noise_{deg}", f"noise_{deg}_kalman"]
    for deg in ("0.5deg", "1deg", "2deg", "5deg"):
        required += [f"com_bias_{deg}", f"com_bias_{deg}_position_control"]
    for field in ("body_mass", "body_inertia", "com_height"):
        required += [f"model_{field}_{pct}pct" for pct in (20, 60, 100, 140, 180)]
    required += [f"tilt_{deg}deg" for deg in (5, 10, 15, 20, 25)]
    report = {n for n, s in scenarios.SCENARIOS.items() if s.section not in scenarios.REALISM_SECTIONS}
    assert sorted(required) == sorted(report)
    sections = {s.section for s in scenarios.SCENARIOS.values()} - set(scenarios.REALISM_SECTIONS)
    assert sections == {"4", "4.2", "4.3", "4.4", "4.7", "4.8.1", "4.8.2", "4.8.3", "4.8.4", "4.9", "4.9.1"}
    assert set(sections) <= set(scenarios.STUDIES)


def test_scenario_contents_follow_the_report():
    s = scenarios.get("impulse_9000N")
    assert s.reset_options["impulse"] == (9000.0, 0.0, 0.1)
    assert s.env_kwargs["max_current"] is None and s.policy_overrides["max_current"] is None
    assert scenarios.get("impulse_9000N_saturated").max_current == 50.0
    assert scenarios.get("period_200ms").control_period == 0.2
    assert scenarios.get("period_200ms").max_episode_steps == 50
    assert scenarios.get("tilt_25deg").reset_options["initial_state"][0] == math.radians(25)
    assert scenarios.get("noise_5deg").env_kwargs["noise_std"][0] == math.radians(5)
    assert scenarios.get("noise_5deg_kalman").observation_filter == "kalman"
    assert scenarios.get("com_bias_0.5deg").env_kwargs["phi_bias"] == math.radians(0.5)
    assert scenarios.get("com_bias_0.5deg").policy_overrides == {"position_control": False}
    assert scenarios.get("com_bias_0.5deg_position_control").policy_overrides == {"position_control": True}
    model = scenarios.get("model_com_height_60pct").policy_overrides["model_params"]
    assert model == KrangParams(com_height=0.6 * 0.25)
    assert scenarios.get("model_com_height_60pct").reset_options["params"] == KrangParams()
    assert scenarios.get("nominal").policy_overrides == {} and scenarios.get("nominal").reset_options == {}


def test_every_scenario_builds_a_valid_env():
    for s in scenarios.SCENARIOS.values():
        assert s.max_episode_steps == round(s.duration / s.control_period)
        env = s.make_env(2)
        obs, info = env.reset(seed=0, options=s.reset_options)
        assert obs.shape == (2, 4) and env.observation_space.contains(obs)
        if "initial_state" in s.reset_options:
            np.testing.assert_allclose(info["state"][0], s.reset_options["initial_state"])
        env.step(np.zeros((2, 1)))
        env.close()


def _kick_histories(s, first_seed, n, steps):
    """The per-period mean force of each of ``n`` episodes of ``s`` under zero current."""
    env = s.make_env(n)
    _, info = env.reset(seed=first_seed, options=s.episode_options(first_seed, n))
    starts = np.asarray(info["state"], dtype=np.float64)
    forces = []
    for _ in range(min(steps, s.max_episode_steps)):
        _, _, _, _, info = env.step(np.zeros((n, 1), np.float32))
        forces.append(np.asarray(info["force"], dtype=np.float64))
    env.close()
    return starts, np.array(forces).T


@pytest.mark.parametrize("name", list(scenarios.SCENARIOS))
def test_no_two_episodes_of_a_scenario_are_alike(name):
    s = scenarios.get(name)
    n = 6
    kick_steps = int(math.ceil(0.65 / s.control_period))
    starts, forces = _kick_histories(s, 3, n, kick_steps)
    for i in range(n):
        for j in range(i + 1, n):
            assert not np.array_equal(starts[i], starts[j]) or not np.array_equal(forces[i], forces[j]), (i, j)
    if name == "nominal":
        return
    box = np.asarray(s.nuisance.start_box)
    centre = np.asarray(s.reset_options.get("initial_state", np.zeros(4)))
    # The study's variable stays at its value: the start within the box around the study's
    # start (mirrored for the tilts), the tilt exact.
    mirrored = np.where((np.sign(starts[:, :1]) == -np.sign(centre[0])) & s.nuisance.mirror_start, -1.0, 1.0)
    assert np.all(np.abs(starts - mirrored * centre) <= box + 1e-12)
    if s.nuisance.mirror_start:
        np.testing.assert_array_equal(np.abs(starts[:, 0]), abs(centre[0]))
    if s.nuisance.kick_window is not None:
        force, _, duration = s.reset_options["impulse"]
        # Each kick delivers the study's impulse F * duration, of either sign, within the window.
        impulses = forces.sum(axis=1) * s.control_period
        np.testing.assert_allclose(np.abs(impulses), force * duration, rtol=1e-9)
        assert len({round(i / (force * duration)) for i in impulses}) == 2 or n < 4
        # The episodes' starts are the same whatever the number of episodes beside them.
        np.testing.assert_array_equal(s.initial_states([3, 4]), s.initial_states(range(3, 3 + n))[:2])


def test_nuisance_rejects_bad_ranges():
    with pytest.raises(ValueError, match="start_box"):
        scenarios.Nuisance((0.1, -1.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="kick_window"):
        scenarios.Nuisance(kick_window=(0.5, 0.1))
    with pytest.raises(ValueError, match="needs a kick"):
        scenarios.Scenario("bad", "4", "", nuisance=scenarios.Nuisance(kick_window=(0.0, 0.5)))


def test_registry_helpers():
    assert scenarios.names() == list(scenarios.SCENARIOS)
    assert scenarios.names("4.8") == [n for n, s in scenarios.SCENARIOS.items() if s.section.startswith("4.8.")]
    assert scenarios.names("4.9") == [n for n in scenarios.SCENARIOS if n.startswith("noise_")]
    beyond = [n for section in scenarios.REALISM_SECTIONS for n in scenarios.names(section)]
    assert len(scenarios.names("4")) + len(beyond) == len(scenarios.SCENARIOS)
    assert scenarios.names("latency") == [n for n in scenarios.SCENARIOS if n.startswith("latency_")]
    assert scenarios.names("backlash") == [n for n in scenarios.SCENARIOS if n.startswith("backlash_")]
    with pytest.raises(KeyError, match="impulse_2000N"):
        scenarios.get("impulse_2000")
    with pytest.raises(KeyError):
        scenarios.names("7.1")
    s = scenarios.get("nominal")
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.duration = 1.0  # type: ignore[misc]
    with pytest.raises(ValueError, match="env_kwargs"):
        scenarios.Scenario("bad", "4", "", env_kwargs={"bogus": 1})
    with pytest.raises(ValueError, match="observation_filter"):
        scenarios.Scenario("bad", "4", "", observation_filter="median")
    table = scenarios.markdown_table()
    assert all(f"`{name}`" in table for name in scenarios.SCENARIOS)


def test_plant_side_twin_of_a_modelling_error():
    twin = scenarios.as_plant_error(scenarios.get("model_body_mass_20pct"))
    assert "model_params" not in twin.policy_overrides
    assert twin.reset_options["params"].body_mass == pytest.approx(135.18 / 0.2)
    with pytest.raises(ValueError):
        scenarios.as_plant_error(scenarios.get("nominal"))


# -- the harness ------------------------------------------------------------------------------


def test_lqr_balances_nominal_and_the_2000N_kick(lqr_results):
    assert lqr_results["nominal"].success_rate == 1.0
    assert lqr_results["impulse_2000N_saturated"].success_rate == 1.0
    assert lqr_results["impulse_2000N_saturated"].policy_overrides == "applied"
    assert lqr_results["nominal"].policy_overrides == "none"


def test_saturation_shows_in_the_9000N_kick(lqr_results):
    free, limited = lqr_results["impulse_9000N"], lqr_results["impulse_9000N_saturated"]
    assert free.peak_current > 50.0 and free.saturated_share == 0.0
    assert limited.peak_current == pytest.approx(50.0) and limited.saturated_share > 0.0
    assert limited.max_abs_phi >= free.max_abs_phi  # section 4.3: higher peaks under the limit


def test_kalman_filter_helps_under_20deg_noise(lqr_results):
    raw, filtered = lqr_results["noise_20deg"], lqr_results["noise_20deg_kalman"]
    assert filtered.observation_filter == "kalman" and raw.observation_filter is None
    assert raw.success_rate < filtered.success_rate or raw.cost_mean > filtered.cost_mean
    assert raw.cost_mean > filtered.cost_mean


def test_results_are_deterministic_for_a_seed(lqr_results):
    again = evaluate(LQRPolicy(), STUDY, episodes=2, seed=0)
    strip = lambda rows: [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]  # noqa: E731
    assert strip(again.rows()) == strip(lqr_results.rows())
    other = evaluate(LQRPolicy(), ["nominal"], episodes=2, seed=5)
    assert other["nominal"].cost_mean != lqr_results["nominal"].cost_mean


def test_cost_matches_the_native_rollout():
    s = scenarios.get("impulse_2000N_saturated")
    policy = LQRPolicy(position_control=False)
    result = evaluate(LQRPolicy(), [s], episodes=1)[0]
    config = s.make_env(1).task_config
    # The episode's start and its kick (the task's draw under the episode seed) are the
    # rollout's under the native seed that the env's reset(seed=0) gives its generator.
    start = s.initial_states([0])
    seed = native_seed(np.random.default_rng(0))
    native = rollout(policy.gains, start, s.max_episode_steps, config, seed=seed)
    assert result.episodes[0].cost == pytest.approx(native.cost[0], rel=1e-9)
    # The harness's Kalman filter is the rollout's (started at the first measurement).
    filtered = dataclasses.replace(s, name="kalman_2000N", observation_filter="kalman")
    result = evaluate(LQRPolicy(), [filtered], episodes=1)[0]
    native = rollout(policy.gains, start, s.max_episode_steps, config, seed=seed, kalman=True)
    assert result.episodes[0].cost == pytest.approx(native.cost[0], rel=1e-9)
    # LQG filters itself, identically, and is not filtered twice.
    lqg = evaluate(LQGPolicy(), [filtered], episodes=1)[0]
    assert lqg.observation_filter == "kalman (policy's own)"
    assert lqg.episodes[0].cost == pytest.approx(native.cost[0], rel=1e-9)


def test_metrics_of_a_settled_kick(lqr_results):
    r = lqr_results["impulse_2000N_saturated"]
    e = r.episodes[0]
    assert e.success and e.steps == 5000 and e.time_alive == pytest.approx(10.0)
    assert math.isinf(e.settling_time)  # xdot is still above 2 % of its peak at 10 s
    assert e.final_x > 0.5  # pushed toward +x, no position control (section 4.2)
    assert 0.0 <= e.x_wander_rms < 1.0
    assert r.max_abs_phi == pytest.approx(0.0736, abs=2e-3)
    row = r.row()
    assert row["max_abs_phi_deg"] == pytest.approx(math.degrees(row["max_abs_phi_rad"]))


def test_cost_takes_the_tasks_weights_as_the_native_rollout_does():
    base = scenarios.get("impulse_2000N_saturated")
    weights = {"reward_state_weights": (2.0, 0.5, 3.0, 1.5), "reward_current_weight": 0.25}
    s = dataclasses.replace(base, name="weighted_2000N", env_kwargs={**base.env_kwargs, **weights})
    result = evaluate(LQRPolicy(), [s], episodes=1)[0]
    config = s.make_env(1).task_config
    assert list(config.reward_state_weights) == [2.0, 0.5, 3.0, 1.5] and config.reward_current_weight == 0.25
    policy = LQRPolicy(position_control=False)
    seed = native_seed(np.random.default_rng(0))
    native = rollout(policy.gains, s.initial_states([0]), s.max_episode_steps, config, seed=seed)
    # The harness's policy sees float32 observations, the rollout's feedback float64 ones: the
    # costs part in the ninth digit (here about 1.1e-9 relative, with x weighted 3).
    assert result.episodes[0].cost == pytest.approx(native.cost[0], rel=1e-8)
    unweighted = evaluate(LQRPolicy(), [base], episodes=1)[0]
    assert result.episodes[0].cost != pytest.approx(unweighted.episodes[0].cost, rel=1e-3)


def test_settling_time_is_the_shared_definition_on_the_true_states():
    s = dataclasses.replace(scenarios.get("impulse_2000N_saturated"), duration=20.0)
    result = evaluate(LQRPolicy(), [s], episodes=1)[0]
    config = s.make_env(1).task_config
    policy = LQRPolicy(position_control=False)
    seed = native_seed(np.random.default_rng(0))
    native = rollout(policy.gains, s.initial_states([0]), s.max_episode_steps, config, seed=seed)
    expected = settling_time(native.t, native.states[0])
    assert 10.0 < expected < 20.0
    assert result.episodes[0].settling_time == expected
    assert result.settling_time == expected


def test_writers_produce_every_column(lqr_results, tmp_path):
    rows = lqr_results.rows()
    assert [list(r) for r in rows] == [list(COLUMNS)] * len(STUDY)
    path = tmp_path / "out.csv"
    lqr_results.to_csv(path)
    with open(path, newline="") as f:
        read = list(csv.DictReader(f))
    assert list(read[0]) == list(COLUMNS) and [r["scenario"] for r in read] == STUDY
    assert float(read[0]["success_rate"]) == 1.0
    table = lqr_results.to_markdown().splitlines()
    assert len(table) == 2 + len(STUDY)
    assert all(line.count(" | ") == 12 for line in table[2:])
    assert "Success" in table[0] and "Settling" in table[0] and "deg" in table[0]


def test_a_policy_without_overrides_runs_unchanged_and_falls():
    results = evaluate(ZeroPolicy(), ["nominal", "impulse_500N_saturated"], episodes=2)
    assert results["nominal"].success_rate == 0.0
    assert results["nominal"].policy_overrides == "none"
    assert results["impulse_500N_saturated"].policy_overrides == "not applicable"
    assert results["impulse_500N_saturated"].success_rate == 0.0
    e = results["nominal"].episodes[0]
    assert math.isnan(e.settling_time) and e.max_abs_phi > 0.5 and e.steps < 5000
    assert "n/a" in results.to_markdown()


def test_evaluate_rejects_bad_arguments():
    with pytest.raises(TypeError, match="predict"):
        evaluate(object(), ["nominal"])
    with pytest.raises(ValueError, match="episodes"):
        evaluate(LQRPolicy(), ["nominal"], episodes=0)
    with pytest.raises(KeyError):
        evaluate(LQRPolicy(), ["no_such_scenario"])

    class Wrong(ZeroPolicy):
        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            return np.zeros(3), state

    with pytest.raises(ValueError, match="shape"):
        evaluate(Wrong(), ["period_500ms"], episodes=2)


def test_cli(capsys, tmp_path):
    path = tmp_path / "cli.csv"
    assert (
        cli(
            [
                "evaluate",
                "--policy",
                "lqg",
                "--scenarios",
                "period_500ms",
                "tilt_5deg",
                "--episodes",
                "1",
                "--csv",
                str(path),
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "`period_500ms`" in out and "`tilt_5deg`" in out
    assert path.read_text().startswith("scenario,section")
    assert cli(["--group", "4.4", "--episodes", "1"]) == 0
    assert capsys.readouterr().out.count("`period_") == 7
    assert cli(["--scenarios", "nope"]) == 2
    assert "unknown scenario" in capsys.readouterr().err


def test_sb3_model_with_vecnormalize(tmp_path):
    sb3 = pytest.importorskip("stable_baselines3")
    import pickle

    import gymnasium as gym
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    model = sb3.PPO("MlpPolicy", gym.make("KrangBalance-v0"), n_steps=64, batch_size=32, seed=0, device="cpu")
    model.save(tmp_path / "model.zip")
    venv = VecNormalize(DummyVecEnv([lambda: gym.make("KrangBalance-v0")]))
    venv.obs_rms.mean = np.array([0.01, 0.0, 0.5, 0.0])
    venv.obs_rms.var = np.array([1e-3, 1e-2, 1.0, 0.1])
    with open(tmp_path / "vecnormalize.pkl", "wb") as f:
        pickle.dump(venv, f)
    policy = load_sb3_policy(tmp_path / "model.zip")
    assert isinstance(policy, NormalizedPolicy)
    obs = np.array([[0.02, 0.1, 1.0, -0.2]], dtype=np.float32)
    np.testing.assert_array_equal(policy.normalize(obs), venv.normalize_obs(obs))
    raw = load_sb3_policy(tmp_path / "model", vecnormalize=False)
    assert isinstance(raw, sb3.PPO)
    assert policy.action_low is None  # the model acts in A already: no scaling
    results = evaluate(policy, ["period_500ms"], episodes=2)
    assert results[0].policy_overrides == "not applicable" and len(results[0].episodes) == 2

    # A model acting in [-1, 1] (baselines/train_sb3.py's NormalizeActions) is scaled to ±50 A.
    one = np.ones(1, dtype=np.float32)
    unit = gym.wrappers.RescaleAction(gym.make("KrangBalance-v0"), -one, one)
    (tmp_path / "unit").mkdir()
    sb3.SAC("MlpPolicy", unit, seed=0, device="cpu", learning_starts=0).save(tmp_path / "unit" / "model.zip")
    scaled = load_sb3_policy(tmp_path / "unit" / "model.zip")
    assert isinstance(scaled, NormalizedPolicy) and (scaled.action_low, scaled.action_high) == (-50.0, 50.0)
    assert scaled.obs_mean is None
    raw_actions, _ = scaled.model.predict(obs, deterministic=True)
    actions, _ = scaled.predict(obs)
    np.testing.assert_allclose(actions, 50.0 * raw_actions, rtol=1e-6)
    assert not isinstance(load_sb3_policy(tmp_path / "unit" / "model.zip", action_bound=None), NormalizedPolicy)


def test_a_filtering_policy_shared_by_two_threads_gives_each_the_solo_result():
    """One LQGPolicy (its Kalman filters are its memory) in two threads' evaluate calls, with
    batches of different sizes: each call gets the result it gets alone."""
    import threading

    from krang_env.control.policies import LQGPolicy

    scenarios = ["nominal"]  # the scenario without policy overrides (those get a new policy)
    solo = {n: evaluate(LQGPolicy(), scenarios, episodes=n, seed=3).rows() for n in (3, 5)}
    shared = LQGPolicy()
    together = {}

    def run(n):
        for _ in range(3):
            together.setdefault(n, []).append(evaluate(shared, scenarios, episodes=n, seed=3).rows())

    threads = [threading.Thread(target=run, args=(n,)) for n in (3, 5)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for n in (3, 5):
        for rows in together[n]:
            assert _without_wall_times(rows) == _without_wall_times(solo[n])
    assert shared.estimates is None  # the caller's policy is left as it was


def _without_wall_times(rows):
    return [{k: repr(v) for k, v in row.items() if "wall" not in k} for row in rows]  # repr: nan == nan


def test_a_filtering_policy_that_cannot_be_copied_is_refused():
    import threading

    from krang_env.control.policies import LQGPolicy

    class Unshareable(LQGPolicy):
        def __deepcopy__(self, memo):
            raise TypeError("no copies")

    policy = Unshareable()
    policy.lock = threading.Lock()
    with pytest.raises(TypeError, match="filters its observations.*cannot be copied"):
        evaluate(policy, ["nominal"], episodes=1)
