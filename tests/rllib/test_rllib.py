"""RLlib on Krang: env runners that hold the native vector env, checkpoints as policies, and
the evaluation over Ray equal to the local one. Run by ``tests/rllib/run`` in a virtualenv
with ``krang-env[rllib]``; skipped where Ray is not installed."""

from __future__ import annotations

import os
import pickle
import shutil
import socket
import subprocess
import sys
from dataclasses import astuple
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("ray")
pytest.importorskip("ray.rllib")

import gymnasium as gym  # noqa: E402

from krang_env.control.policies import LQRPolicy  # noqa: E402
from krang_env.envs import KrangBalanceVectorEnv  # noqa: E402
from krang_env.envs.registration import VARIANTS  # noqa: E402
from krang_env.evaluation import evaluate  # noqa: E402
from krang_env.evaluation.harness import make_policy  # noqa: E402
from krang_env.integrations.rllib import NATIVE, SYNC, algorithm_config, env_classes, export_checkpoint, load_checkpoint  # noqa: E402
from krang_env.learned import ModelError, load  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
ENV_RUNNERS = 2
ENVS_PER_RUNNER = 8
ITERATIONS = 2
BATCH = 256


@pytest.fixture(scope="module")
def trained(local_ray, tmp_path_factory):
    """PPO trained for two small iterations with two env runners on the native vector env:
    (the env class each runner holds, env steps sampled, the checkpoint folder)."""
    config = algorithm_config(
        "ppo", "KrangBalance-v0", num_env_runners=ENV_RUNNERS, num_envs_per_env_runner=ENVS_PER_RUNNER, seed=0
    )
    config.training(train_batch_size_per_learner=BATCH, minibatch_size=128, num_epochs=1)
    algo = config.build_algo()
    try:
        holds = env_classes(algo)
        for _ in range(ITERATIONS):
            result = algo.train()
        sampled = int(result["env_runners"]["num_env_steps_sampled_lifetime"])
        checkpoint = Path(algo.save_to_path(str(tmp_path_factory.mktemp("rllib") / "checkpoint")))
    finally:
        algo.stop()
    return holds, sampled, checkpoint


def _same_episodes(a, b) -> None:
    """Every episode metric equal, bit for bit (NaN where both are NaN)."""
    assert [r.name for r in a] == [r.name for r in b]
    for x, y in zip(a, b):
        np.testing.assert_equal([astuple(e) for e in x.episodes], [astuple(e) for e in y.episodes])


def test_each_env_runner_steps_the_native_vector_env(trained):
    holds, sampled, _ = trained
    assert holds == ["KrangBalanceVectorEnv"] * ENV_RUNNERS
    assert sampled >= ITERATIONS * BATCH


def test_the_vectorize_modes_are_gymnasiums_own():
    """RLlib's runner calls make_vec(id, num_envs, vectorization_mode=VectorizeMode(mode)): the
    native mode is the id's vector entry point, the sync mode Gymnasium's SyncVectorEnv."""
    native = gym.make_vec("KrangBalance-v0", num_envs=3, vectorization_mode=gym.VectorizeMode(NATIVE))
    sync = gym.make_vec("KrangBalance-v0", num_envs=3, vectorization_mode=gym.VectorizeMode(SYNC))
    assert type(native) is KrangBalanceVectorEnv and native.num_envs == 3
    assert type(sync) is gym.vector.SyncVectorEnv and sync.num_envs == 3
    native.close()
    sync.close()


def test_checkpoint_loads_as_a_policy_and_its_export_loads_without_ray(trained, tmp_path):
    _, _, checkpoint = trained
    policy = load_checkpoint(checkpoint)
    assert policy.settings.library == "rllib" and policy.settings.env_id == "KrangBalance-v0"
    assert policy.settings.action_scale == 50.0 and policy.action_repeat == 1
    obs = np.random.default_rng(1).normal(0.0, 0.2, size=(16, 4)).astype(np.float32)
    actions, _ = policy.predict(obs)
    assert actions.shape == (16, 1) and np.all(np.isfinite(actions)) and np.all(np.abs(actions) <= 50.0)
    assert np.ptp(actions) > 0.0  # it reads its observations

    export_checkpoint(checkpoint, tmp_path / "export", training={"note": "test"})
    exported = load(tmp_path / "export")
    np.testing.assert_array_equal(exported.predict(obs)[0], actions)
    assert exported.settings.training["note"] == "test"
    # make_policy (krang-env evaluate --policy) takes the checkpoint itself when trusted (it
    # unpickles), and the export.
    with pytest.raises(ValueError, match="trust_pickle"):
        make_policy(str(checkpoint))
    spec_actions = make_policy(str(checkpoint), trust_pickle=True).predict(obs)[0]
    np.testing.assert_array_equal(spec_actions, actions)

    code = (
        "import sys; sys.modules['torch'] = None; sys.modules['ray'] = None\n"
        "import numpy as np\n"
        "from krang_env.learned import load\n"
        f"p = load({str(tmp_path / 'export')!r})\n"
        f"np.save({str(tmp_path / 'out.npy')!r}, p.predict(np.load({str(tmp_path / 'obs.npy')!r}))[0])\n"
    )
    np.save(tmp_path / "obs.npy", obs)
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    np.testing.assert_array_equal(np.load(tmp_path / "out.npy"), actions)


def test_an_rllib_balancer_enters_evaluate_beside_lqr(trained):
    _, _, checkpoint = trained
    results = evaluate(load_checkpoint(checkpoint), ["nominal"], episodes=2, seed=0)
    reference = evaluate(LQRPolicy(), ["nominal"], episodes=2, seed=0)
    assert [e.seed for e in results[0].episodes] == [e.seed for e in reference[0].episodes]
    assert all(np.isfinite(e.cost) for e in results[0].episodes)


def test_evaluate_over_ray_equals_the_local_run(trained):
    _, _, checkpoint = trained
    scenarios = ["nominal", "impulse_9000N_saturated", "tilt_20deg"]
    for policy in (LQRPolicy(), load_checkpoint(checkpoint)):
        local = evaluate(policy, scenarios, episodes=3, seed=5)
        on_ray = evaluate(policy, scenarios, episodes=3, seed=5, ray=True)
        _same_episodes(local, on_ray)


def _foreign_checkpoint(checkpoint: Path, folder: Path) -> Path:
    """A copy of ``checkpoint`` whose config names another env."""
    copy = folder / "foreign"
    shutil.copytree(checkpoint, copy)
    ctor = copy / "class_and_ctor_args.pkl"
    with open(ctor, "rb") as f:
        saved = pickle.load(f)
    saved["ctor_args_and_kwargs"][0][0]["env"] = "CartPole-v1"
    with open(ctor, "wb") as f:
        pickle.dump(saved, f)
    return copy


def _run(*args: str, env=None) -> subprocess.CompletedProcess:
    return subprocess.run(list(args), capture_output=True, text=True, cwd=ROOT, env=env, timeout=240)


def _error_lines(done: subprocess.CompletedProcess) -> list[str]:
    """stderr's lines, less Ray's own log lines (timestamped, or from its C++ core)."""
    return [line for line in done.stderr.splitlines() if line.strip() and not line.startswith(("[", "20"))]


def _ray_processes() -> set[int]:
    """Pids of the Ray daemons running on this machine."""
    pids = set()
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                cmdline = Path(f"/proc/{entry}/cmdline").read_bytes()
            except OSError:
                continue
            if b"raylet" in cmdline or b"gcs_server" in cmdline:
                pids.add(int(entry))
    return pids


def test_a_checkpoint_of_another_env_is_refused_in_one_line(trained, tmp_path):
    _, _, checkpoint = trained
    foreign = _foreign_checkpoint(checkpoint, tmp_path)
    with pytest.raises(ModelError, match="CartPole-v1"):
        load_checkpoint(foreign)
    # The checkpoint is a pickle: the command loads it only when asked to trust it.
    done = _run(
        sys.executable,
        "-m",
        "krang_env.cli",
        "evaluate",
        "--policy",
        str(foreign),
        "--trust-pickle",
        "--scenarios",
        "nominal",
    )
    assert done.returncode == 2
    assert _error_lines(done) == [
        f"krang-env evaluate: error: {foreign.resolve()}: a checkpoint of env 'CartPole-v1', not of a Krang id "
        f"({', '.join(VARIANTS)})"
    ]


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_an_unreachable_address_is_one_line_and_leaves_no_ray_running():
    before = _ray_processes()
    address = f"127.0.0.1:{_closed_port()}"
    train = _run(sys.executable, "baselines/train_rllib.py", "--address", address, "--iterations", "1")
    assert train.returncode != 0
    (line,) = _error_lines(train)
    assert line.startswith(f"train_rllib.py: cannot reach the Ray cluster at {address!r}")
    evaluate_cli = _run(sys.executable, "-m", "krang_env.cli", "evaluate", "--ray", address, "--scenarios", "nominal")
    assert evaluate_cli.returncode == 2
    (line,) = _error_lines(evaluate_cli)
    assert line.startswith(f"krang-env evaluate: error: cannot reach the Ray cluster at {address!r}")
    assert _ray_processes() <= before


def test_an_unknown_algorithm_is_one_line_and_starts_nothing():
    before = _ray_processes()
    done = _run(sys.executable, "baselines/train_rllib.py", "--algo", "dqn")
    assert done.returncode != 0
    assert _error_lines(done) == ["train_rllib.py: unknown algorithm 'dqn'; choose one of ppo, sac"]
    assert _ray_processes() <= before
