"""The command lines' conventions: outputs checked before the work and written whole, nothing
stale beside new results, every error one line with exit status 2, nothing ignored."""

from __future__ import annotations

import os

import numpy as np
import pytest

import krang_env.comparison.runner as runner
import krang_env.evaluation.harness as harness
from krang_env.comparison.cli import main as compare_main
from krang_env.evaluation import cli as evaluate_main
from krang_env.learned import shipped_model_path

QUICK = ["--scenarios", "nominal", "--episodes", "1", "--no-robustness", "--no-plots"]


@pytest.fixture
def no_episodes(monkeypatch):
    """Fail the test if any episode runs."""

    def refuse(*args, **kwargs):
        raise AssertionError("an episode ran before the arguments were checked")

    monkeypatch.setattr(runner, "evaluate", refuse)
    monkeypatch.setattr(harness, "_run_scenario", refuse)


def _one_line(capsys, *needles):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    for needle in needles:
        assert needle in err[0], err[0]
    return err[0]


def test_compare_checks_its_folder_before_running(tmp_path, capsys, no_episodes):
    afile = tmp_path / "file"
    afile.write_text("x")
    assert compare_main([*QUICK, "--out", str(afile)]) == 2
    _one_line(capsys, "--out", "is a file")
    assert compare_main([*QUICK, "--out", str(tmp_path / "missing" / "out")]) == 2
    _one_line(capsys, "does not exist")
    if os.geteuid() != 0:  # root writes anywhere
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o500)
        assert compare_main([*QUICK, "--out", str(locked / "out")]) == 2
        _one_line(capsys, "permission denied")


def test_compare_seed_out_of_range_is_one_line(capsys, tmp_path, no_episodes):
    assert compare_main([*QUICK, "--seed", str(2**64), "--out", str(tmp_path / "o")]) == 2
    _one_line(capsys, "--seed")


def test_compare_leaves_nothing_stale(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    for name in ("robustness.csv", "success.png", "kicks.png"):
        (out / name).write_text("old")
    (out / "notes.txt").write_text("mine")
    assert compare_main(["--models", "ppo", *QUICK, "--out", str(out)]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == ["comparison.md", "linearization.csv", "notes.txt", "runs.csv", "summary.csv"]
    assert (out / "notes.txt").read_text() == "mine"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no staging left


def test_compare_nan_actions_are_one_line(tmp_path, capsys, monkeypatch):
    from krang_env.learned import LearnedPolicy

    monkeypatch.setattr(LearnedPolicy, "decide", lambda self, obs: np.full((len(obs), 1), np.nan, np.float32))
    assert compare_main(["--models", "ppo", *QUICK, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()  # progress lines, then the error
    assert [line for line in err if "error" in line] == [err[-1]]
    assert err[-1] == "krang-env compare: error: PPO s0: policy.predict returned non-finite actions"
    assert not (tmp_path / "o").exists()


def test_evaluate_checks_csv_before_running(tmp_path, capsys, no_episodes):
    for target, reason in ((tmp_path, "is a folder"), (tmp_path / "no" / "x.csv", "does not exist")):
        assert evaluate_main(["--scenarios", "nominal", "--csv", str(target)]) == 2
        _one_line(capsys, "krang-env evaluate: error: --csv", reason)


def test_evaluate_writes_its_csv_whole(tmp_path, capsys):
    path = tmp_path / "r.csv"
    assert evaluate_main(["--scenarios", "nominal", "--episodes", "1", "--csv", str(path)]) == 0
    assert path.read_text().startswith("scenario,")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.csv"]


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--group", ""], "--group is empty"),
        (["--group", "."], "--group is empty"),
        (["--num-threads", "-1"], "--num-threads must be >= 1"),
        (["--num-threads", "0"], "--num-threads must be >= 1"),
        (["--policy", "ppo", "--action-bound", "10"], "--action-bound and --vecnormalize"),
        (["--policy", "sac", "--vecnormalize", "x.pkl"], "--action-bound and --vecnormalize"),
        (["--policy", str(shipped_model_path("td3")), "--action-bound", "10"], "carries its own"),
    ],
)
def test_evaluate_refuses_what_it_would_ignore(capsys, args, needle, no_episodes):
    assert evaluate_main(args) == 2
    _one_line(capsys, "krang-env evaluate: error:", needle)
