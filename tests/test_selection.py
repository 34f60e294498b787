"""The best-checkpoint rule of validated training (krang_env.training.selection)."""

from __future__ import annotations

import types

import pytest

pytest.importorskip("stable_baselines3")

from krang_env.evaluation.results import EpisodeResult  # noqa: E402
from krang_env.training import selection  # noqa: E402


def point(success: float, alive: float, cost: float) -> dict[str, float]:
    return {"success_rate": success, "time_alive_mean": alive, "cost_mean": cost}


def test_more_episodes_up_wins_whatever_the_cost():
    assert selection.checkpoint_rank(point(0.5, 5.0, 900.0)) > selection.checkpoint_rank(point(0.25, 9.0, 10.0))


def test_among_equally_few_up_the_longer_alive_wins_though_it_costs_more():
    # A policy that falls at once costs almost nothing: cost alone would keep it.
    untrained, nearly = point(0.0, 0.4, 3.0), point(0.0, 6.5, 400.0)
    assert selection.checkpoint_rank(nearly) > selection.checkpoint_rank(untrained)


def test_when_every_episode_is_up_the_lower_cost_wins():
    assert selection.checkpoint_rank(point(1.0, 10.0, 80.0)) > selection.checkpoint_rank(point(1.0, 10.0, 81.0))


def episode(seed: int, up: bool, alive: float, cost: float) -> EpisodeResult:
    return EpisodeResult(seed, up, int(alive / 0.002), alive, cost, 0.1, 10.0, 0, 0.0, 0.0, 0.0)


class FakeModel:
    """What LearningCurve reads of an SB3 model: its timesteps, its VecNormalize and its weights."""

    def __init__(self) -> None:
        self.num_timesteps = 0
        self.weights = 0
        self.policy = types.SimpleNamespace(state_dict=lambda: {"w": self.weights})

    def get_vec_normalize_env(self):
        return types.SimpleNamespace(norm_obs=False)


def test_the_curve_keeps_the_checkpoint_that_lives_longest_when_none_stays_up(monkeypatch):
    """Three checkpoints that keep nothing up: the untrained one falls at once (cheapest), the
    second lives longest; the curve records time alive and keeps the second."""
    outcomes = iter(
        [
            [episode(0, False, 0.3, 2.0), episode(1, False, 0.5, 3.0)],
            [episode(0, False, 7.0, 500.0), episode(1, False, 6.0, 450.0)],
            [episode(0, False, 2.0, 90.0), episode(1, False, 1.0, 60.0)],
        ]
    )

    def fake_evaluate(policy, scenarios, episodes, seed):
        assert seed == selection.VALIDATION.start
        return types.SimpleNamespace(results=[types.SimpleNamespace(**summary(next(outcomes)))])

    def summary(eps):
        return {
            "episodes": tuple(eps),
            "success_rate": sum(e.success for e in eps) / len(eps),
            "cost_mean": sum(e.cost for e in eps) / len(eps),
        }

    monkeypatch.setattr(selection, "evaluate", fake_evaluate)
    monkeypatch.setattr(selection, "LearnedPolicy", lambda model, settings: model)
    monkeypatch.setattr(selection, "on_reference", lambda policy: policy)
    curve = selection.LearningCurve("KrangBalance-v0", lambda env: None, every=10, episodes=2)
    model = FakeModel()
    curve.init_callback(model)
    for weights, steps in ((0, 0), (1, 10), (2, 20)):
        model.weights, model.num_timesteps = weights, steps
        curve._validate()
    assert [p["time_alive_mean"] for p in curve.points] == [0.4, 6.5, 1.5]
    assert curve.best == curve.points[1]
    assert curve._best_state is not None and curve._best_state[0] == {"w": 1}
    assert curve.first_full_success() is None


def test_validation_leaves_the_training_as_it_was(tmp_path):
    """Validating every 512 steps (with the final policy kept) trains the very weights a run
    without validation trains: the validation's episodes, seeds and predictions take nothing
    from the training's random streams, so a validated run's curve describes the run it kept."""
    import hashlib
    import io
    import json
    import zipfile
    from pathlib import Path

    import torch

    from krang_env.training import sb3 as train

    hyperparams = Path(__file__).resolve().parent.parent / "baselines" / "hyperparams"

    def weights(name: str, *extra: str) -> dict[str, str]:
        out = tmp_path / name
        common = ["--algo", "ppo", "-n", "1024", "--n-envs", "2", "--eval-episodes", "1", "--no-progress"]
        train.main([*common, "--out", str(out), "--keep", "final", *extra], hyperparams)
        with zipfile.ZipFile(out / "model.zip") as archive:
            state = torch.load(io.BytesIO(archive.read("policy.pth")), map_location="cpu")
        return {key: hashlib.sha256(value.numpy().tobytes()).hexdigest() for key, value in state.items()}

    plain = weights("plain")
    validated = weights("validated", "--eval-freq", "512", "--validation-episodes", "2")
    assert len(plain) > 4
    assert validated == plain
    curve = json.loads((tmp_path / "validated" / "eval.json").read_text())["learning_curve"]
    assert [point["timesteps"] for point in curve] == [0, 512, 1024]


def test_a_held_decision_is_validated_over_the_ids_own_ten_seconds():
    """The 20 ms id is validated as the harness runs it, one control period per step with the
    policy holding each decision for ten: the task keeps no action repeat of its own, or every
    decision would be held for 200 ms over 100 s episodes (a 20 ms LQR then falls)."""
    from krang_env import LQRPolicy, evaluate
    from krang_env.learned import HeldPolicy
    from krang_env.seeds import VALIDATION

    held, plain = (selection.validation_scenario(env_id) for env_id in ("KrangBalance20ms-v0", "KrangBalance-v0"))
    assert "action_repeat" not in held.env_kwargs
    assert held.duration == plain.duration == 10.0
    assert held.max_episode_steps == plain.max_episode_steps
    policy = HeldPolicy(LQRPolicy(control_period=0.02), 10)
    episodes = evaluate(policy, [held], episodes=4, seed=VALIDATION.start).results[0].episodes
    assert all(e.success for e in episodes)
    assert max(e.time_alive for e in episodes) <= held.duration + 1e-9
