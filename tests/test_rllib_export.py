"""The committed RLlib balancer (an export of baselines/train_rllib.py) loads and acts without
Ray or torch, with the settings of the task it was trained on."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from krang_env.learned import ACTOR_FILE, ModelError, NumpyActor, load

EXPORT = Path(__file__).resolve().parent.parent / "baselines" / "models" / "rllib_ppo_20ms_s0"


def test_the_export_loads_without_ray_or_torch():
    code = (
        "import sys; sys.modules['ray'] = None; sys.modules['torch'] = None\n"
        "import numpy as np\n"
        "from krang_env.learned import load\n"
        f"p = load({str(EXPORT)!r})\n"
        "a, _ = p.predict(np.zeros((2, 4), np.float32), episode_start=np.ones(2, bool))\n"
        "print(p.name, p.settings.library, p.action_repeat, a.shape)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["RLlib", "PPO", "(rllib_ppo_20ms_s0)", "rllib", "10", "(2,", "1)"]


def test_the_export_holds_each_decision_for_its_action_repeat():
    policy = load(EXPORT)
    assert policy.settings.env_id == "KrangBalance20ms-v0" and policy.action_repeat == 10
    obs = np.random.default_rng(0).normal(0.0, 0.1, size=(8, 4)).astype(np.float32)
    first, state = policy.predict(obs, episode_start=np.ones(8, bool))
    assert np.all(np.isfinite(first)) and np.all(np.abs(first) <= 50.0) and np.ptp(first) > 0
    for _ in range(9):  # the rest of the 20 ms: the same currents, whatever is observed
        held, state = policy.predict(obs * 3.0, state=state, episode_start=np.zeros(8, bool))
        np.testing.assert_array_equal(held, first)
    fresh, _ = policy.predict(obs * 3.0, state=state, episode_start=np.zeros(8, bool))
    assert not np.array_equal(fresh, first)


def test_a_damaged_actor_file_is_refused_naming_it(tmp_path):
    (tmp_path / ACTOR_FILE).write_bytes(b"not an npz")
    with pytest.raises(ModelError, match="actor.npz: not a valid actor file"):
        NumpyActor.read(tmp_path / ACTOR_FILE)
    with pytest.raises(ModelError, match="no such actor file"):
        NumpyActor.read(tmp_path / "missing.npz")
