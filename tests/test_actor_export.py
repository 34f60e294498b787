"""The committed ``actor.npz`` files act as their SB3 models do, and the shipped models'
evaluations are the ones recorded at training time."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from krang_env.evaluation import evaluate
from krang_env.learned import (
    ACTOR_FILE,
    SHIPPED_MODELS,
    LearnedPolicy,
    NumpyActor,
    load,
    load_sb3_model,
    on_reference,
    read_settings,
)

pytest.importorskip("stable_baselines3")

from krang_env.integrations.sb3.export import ACTOR_TOLERANCE, export_actor, max_action_difference  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SB3_FOLDERS = sorted(p.parent for p in (ROOT / "krang_env" / "models").glob("*/model.zip")) + sorted(
    p.parent for p in (ROOT / "baselines" / "models").glob("*/model.zip")
)


def test_all_committed_sb3_folders_are_covered():
    # Shipped; then 27 nominal and 20 ms runs (seeds 1-4 at 2 ms, 0-4 at 20 ms), 10 residual,
    # 10 smoothness, 5 realistic, 7 noisy and 5 HardKicks runs.
    assert len(SB3_FOLDERS) == 4 + 64


@pytest.mark.parametrize("folder", SB3_FOLDERS, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_actor_equals_sb3_predict(folder):
    """On 20000 random normalised observations over the whole clip range, the committed actor
    gives SB3's deterministic action to float32 rounding."""
    settings = read_settings(folder)
    model = load_sb3_model(folder, settings, trust_pickle=True)  # the repository's own files
    actor = NumpyActor.read(folder / ACTOR_FILE, settings.observation_history)
    assert max_action_difference(model, actor, settings) <= ACTOR_TOLERANCE


class _SB3Only:
    """The SB3 model behind its ``predict`` alone, so that LearnedPolicy cannot translate it."""

    def __init__(self, model):
        self._model = model

    def predict(self, observation, deterministic=True):
        return self._model.predict(observation, deterministic=deterministic)


@pytest.mark.parametrize("name", SHIPPED_MODELS)
def test_shipped_evaluations_are_unchanged(name):
    policy = load(name)
    recorded = json.loads((_folder(name) / "eval.json").read_text())
    first, last = recorded["seeds"]
    result = evaluate(policy, ["nominal"], episodes=recorded["episodes"], seed=first).results[0]
    assert last == first + recorded["episodes"] - 1
    assert result.success_rate == recorded["policy"]["success_rate"]
    assert result.cost_mean == pytest.approx(recorded["policy"]["cost_mean"], rel=1e-6)
    # SB3's own predict on harder scenarios: the same successes.
    settings = read_settings(name)
    correction = LearnedPolicy(_SB3Only(load_sb3_model(_folder(name), settings, trust_pickle=True)), settings)
    assert correction._actor is None
    sb3 = on_reference(correction)  # a residual acts on its reference, as load() returns it
    scenarios = ["impulse_9000N_saturated", "tilt_20deg", "noise_5deg"]
    ours = evaluate(policy, scenarios, episodes=4, seed=0)
    theirs = evaluate(sb3, scenarios, episodes=4, seed=0)
    for a, b in zip(ours.results, theirs.results):
        assert [e.success for e in a.episodes] == [e.success for e in b.episodes], a.name


def _folder(name):
    from krang_env.learned import shipped_model_path

    return shipped_model_path(name)


def test_export_rewrites_the_same_actor_and_needs_trust(tmp_path):
    import shutil

    source = _folder("sac")
    folder = tmp_path / "sac"
    shutil.copytree(source, folder)
    (folder / ACTOR_FILE).unlink()
    with pytest.raises(ValueError, match="trust_pickle=True"):
        export_actor(folder)
    assert not (folder / ACTOR_FILE).exists()
    assert export_actor(folder, trust_pickle=True) <= ACTOR_TOLERANCE
    assert (folder / ACTOR_FILE).read_bytes() == (source / ACTOR_FILE).read_bytes()
    np.testing.assert_array_equal(load(folder).decide(np.ones((3, 4))), load("sac").decide(np.ones((3, 4))))
