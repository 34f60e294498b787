"""The command lines' conventions: outputs checked before the work and written whole, nothing
stale beside new results, every error one line with exit status 2, nothing ignored."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

import krang_env.evaluation.harness as harness
import krang_env.studies.comparison.runner as runner
from krang_env.evaluation import cli as evaluate_main
from krang_env.learned import shipped_model_path
from krang_env.studies.comparison.cli import main as compare_main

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
        (["--num-threads", "-1"], "--num-threads must be in [1, 256], got -1"),
        (["--num-threads", "0"], "--num-threads must be in [1, 256], got 0"),
        (["--policy", "ppo", "--action-bound", "10"], "--action-bound and --vecnormalize"),
        (["--policy", "sac", "--vecnormalize", "x.pkl"], "--action-bound and --vecnormalize"),
        (["--policy", str(shipped_model_path("td3")), "--action-bound", "10"], "carries its own"),
    ],
)
def test_evaluate_refuses_what_it_would_ignore(capsys, args, needle, no_episodes):
    assert evaluate_main(args) == 2
    _one_line(capsys, "krang-env evaluate: error:", needle)


# -- the counts of compare and evaluate -----------------------------------------------------


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--episodes", "0"], "--episodes must be in [1, 10000], got 0"),
        (["--episodes", "-3"], "--episodes must be in [1, 10000], got -3"),
        (["--episodes", "10001"], "--episodes must be in [1, 10000], got 10001"),
        (["--episodes", str(2**64)], "--episodes must be in [1, 10000]"),
        (["--seed", "-1"], "--seed: the evaluation episodes are seeded -1.."),
        (["--seed", "9999", "--episodes", "2"], "--seed: the evaluation episodes are seeded 9999..10000"),
    ],
)
@pytest.mark.parametrize("command", ["compare", "evaluate"])
def test_compare_and_evaluate_bound_their_counts_alike(command, args, needle, capsys, tmp_path, no_episodes):
    if command == "compare":
        assert compare_main([*QUICK, *args, "--out", str(tmp_path / "o")]) == 2
    else:
        assert evaluate_main(["--scenarios", "nominal", *args]) == 2
    _one_line(capsys, f"krang-env {command}: error: {needle}")
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("threads", ["257", "100000"])
def test_evaluate_bounds_its_thread_count(threads, capsys, no_episodes):
    assert evaluate_main(["--scenarios", "nominal", "--num-threads", threads]) == 2
    _one_line(capsys, f"krang-env evaluate: error: --num-threads must be in [1, 256], got {threads}")


# -- reproduce ---------------------------------------------------------------------------------


@pytest.fixture
def no_studies(monkeypatch):
    """Fail the test if any study runs."""
    import krang_env.studies.reproduce as reproduce

    def refuse():
        raise AssertionError("a study ran before the arguments were checked")

    monkeypatch.setattr(reproduce, "_studies", refuse)


def _fake_studies(monkeypatch, *, names=("fig_4_1_new.png",), then=None):
    """Replace the studies by one that writes ``names`` (and then raises ``then``)."""
    import krang_env.studies.reproduce as reproduce
    from krang_env.studies.reproduce.common import Section

    def study(ctx):
        for name in names:
            with open(ctx.path(name), "wb") as f:
                f.write(b"new")
        if then is not None:
            raise then
        return Section("4.1", "fake")

    monkeypatch.setattr(reproduce, "_studies", lambda: {key: ("fake", study) for key in reproduce.STUDIES})


def test_reproduce_checks_its_folder_and_arguments_before_running(tmp_path, capsys, no_studies):
    from krang_env.studies.reproduce import main as reproduce_main

    afile = tmp_path / "file"
    afile.write_text("x")
    cases = [
        (["--out", str(afile)], "--out", "is a file, not a folder"),
        (["--out", str(tmp_path / "missing" / "out")], "does not exist"),
        (["--out", str(tmp_path / "o"), "--threads", "0"], "--threads must be in [1, 256], got 0"),
        (["--out", str(tmp_path / "o"), "--threads", "1000"], "--threads must be in [1, 256], got 1000"),
        (["--out", str(tmp_path / "o"), "--only", "5.1"], "--only: unknown study '5.1'"),
    ]
    if os.geteuid() != 0:  # root writes anywhere
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o500)
        cases.append((["--out", str(locked / "out")], "permission denied"))
    for args, *needles in cases:
        assert reproduce_main(args) == 2
        _one_line(capsys, "krang-env reproduce: error:", *needles)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("existing", [True, False])
def test_an_interrupted_reproduce_leaves_its_folder_as_it_was(tmp_path, monkeypatch, existing):
    from krang_env.studies.reproduce import main as reproduce_main

    out = tmp_path / "out"
    if existing:
        out.mkdir()
        (out / "report.md").write_text("old")
        (out / "fig_4_1_new.png").write_text("old")
    _fake_studies(monkeypatch, then=KeyboardInterrupt())
    with pytest.raises(KeyboardInterrupt):
        reproduce_main(["--out", str(out), "--only", "4.1"])
    if existing:
        assert {p.name: p.read_text() for p in out.iterdir()} == {"report.md": "old", "fig_4_1_new.png": "old"}
    else:
        assert not out.exists()
    assert [p.name for p in tmp_path.iterdir()] == (["out"] if existing else [])  # no staging left


def test_reproduce_leaves_nothing_stale_and_reports_the_real_folder(tmp_path, monkeypatch, capsys):
    from krang_env.studies.reproduce import main as reproduce_main

    out = tmp_path / "out"
    out.mkdir()
    for name in ("report.md", "fig_4_2_impulse.png", "fig_4_9_noise_2deg.png"):
        (out / name).write_text("old")
    (out / "notes.txt").write_text("mine")
    _fake_studies(monkeypatch)
    assert reproduce_main(["--out", str(out), "--only", "4.1"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["fig_4_1_new.png", "notes.txt", "report.md"]
    assert (out / "fig_4_1_new.png").read_bytes() == b"new"
    assert (out / "notes.txt").read_text() == "mine"
    report = (out / "report.md").read_text()
    assert "--out out" in report and ".tmp" not in report
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


# -- demo --------------------------------------------------------------------------------------


def test_demo_checks_its_frame_before_running(tmp_path, capsys, monkeypatch):
    import krang_env.demo as demo

    def refuse():
        raise AssertionError("the demo ran before --frame was checked")

    monkeypatch.setattr(demo, "report_gains", refuse)
    cases = [(tmp_path, "is a folder, not a file"), (tmp_path / "no" / "f.png", "does not exist")]
    if os.geteuid() != 0:
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o500)
        cases.append((locked / "f.png", "permission denied"))
    for target, reason in cases:
        assert demo.main(["--frame", str(target)]) == 2
        _one_line(capsys, "krang-env demo: error: --frame", reason)


def test_demo_writes_its_frame_whole(tmp_path, monkeypatch):
    import matplotlib.pyplot as plt

    from krang_env.demo import save_frame

    path = tmp_path / "f.png"
    save_frame(str(path))
    assert path.read_bytes().startswith(b"\x89PNG\r\n\x1a\n")
    assert [p.name for p in tmp_path.iterdir()] == ["f.png"]

    def cut_short(f, *args, **kwargs):
        f.write(b"\x89PNG partial")
        raise KeyboardInterrupt

    monkeypatch.setattr(plt, "imsave", cut_short)
    before = path.read_bytes()
    with pytest.raises(KeyboardInterrupt):
        save_frame(str(path))
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["f.png"]


# -- tune --------------------------------------------------------------------------------------

TINY_TUNE = ["--spaces", "gains", "--episodes", "1", "--maxiter", "1", "--popsize", "2", "--no-progress"]


@pytest.fixture
def no_search(monkeypatch):
    import krang_env.control.tune_cli as tune

    def refuse(*args, **kwargs):
        raise AssertionError("the search ran before the arguments were checked")

    monkeypatch.setattr(tune, "Objective", refuse)


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--out", "."], "--out .: is a folder, not a file"),
        (["--out", "no/such/folder/t.json"], "does not exist"),
        (["--episodes", "0"], "--episodes must be in [1, 1000], got 0"),
        (["--episodes", "1001"], "--episodes must be in [1, 1000], got 1001"),
        (["--maxiter", "0"], "--maxiter must be in [1, 10000], got 0"),
        (["--maxiter", "10001"], "--maxiter must be in [1, 10000], got 10001"),
        (["--popsize", "1"], "--popsize must be in [2, 1000], got 1"),
        (["--popsize", str(2**40)], "--popsize must be in [2, 1000]"),
        (["--tol", "nan"], "--tol must be a finite number > 0"),
        (["--seed", "-1"], "--seed must be >= 0, got -1"),
        (["--tuning-seed", "5"], "tuning_seed (5) and held_out_seed (0) must be at least 4000 apart"),
        (["--tuning-seed", "999999"], "--tuning-seed: the tuning episodes are seeded 999999.."),
    ],
)
def test_tune_checks_its_arguments_and_output_before_searching(args, needle, capsys, tmp_path, no_search):
    from krang_env.control.tune_cli import main as tune_main

    defaults = ["--out", str(tmp_path / "t.json")]
    assert tune_main([*TINY_TUNE, *defaults, *args]) == 2
    _one_line(capsys, "krang-env tune: error:", needle)
    assert not (tmp_path / "t.json").exists()


def test_tune_writes_its_record_whole(tmp_path, monkeypatch, capsys):
    import json

    import krang_env.control.tune_cli as tune

    path = tmp_path / "t.json"
    path.write_text("old")

    def cut_short(record, f, **kwargs):
        f.write('{"reference": ')
        raise KeyboardInterrupt

    monkeypatch.setattr(tune.json, "dump", cut_short)
    with pytest.raises(KeyboardInterrupt):
        tune.main([*TINY_TUNE, "--out", str(path)])
    assert path.read_text() == "old"
    monkeypatch.undo()
    assert tune.main([*TINY_TUNE, "--out", str(path)]) == 0
    assert json.loads(path.read_text())["designs"]["gains"]["K"]
    assert [p.name for p in tmp_path.iterdir()] == ["t.json"]


# -- bench -------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--repeats", "0"], "--repeats must be in [1, 100], got 0"),
        (["--repeats", "101"], "--repeats must be in [1, 100], got 101"),
        (["--threads", "0"], "--threads must be in [1, 256], got 0"),
        (["--threads", "100000"], "--threads must be in [1, 256], got 100000"),
        (["--min-time", "0"], "--min-time must be in (0, 10] s, got 0.0"),
        (["--min-time", "nan"], "--min-time must be in (0, 10] s, got nan"),
    ],
)
def test_bench_refuses_bad_counts_in_one_line(args, needle, capsys, monkeypatch):
    benches = str(Path(__file__).resolve().parent.parent / "benches")
    monkeypatch.syspath_prepend(benches)
    import bench

    assert bench.main(["--quick", "--no-cargo", *args]) == 2
    _one_line(capsys, f"python benches/bench.py: error: {needle}")


@pytest.mark.parametrize(
    "argv",
    [
        ["nope"],
        ["compare", "--bogus"],
        ["compare", "--suite", "huge"],
        ["evaluate", "--episodes", "x"],
        ["tune", "--popsize"],
        ["reproduce"],
        ["demo", "--nope"],
    ],
    ids=lambda argv: " ".join(argv),
)
def test_argparse_errors_are_one_line_with_exit_2(argv, capsys):
    """argparse's own errors (an unknown option, a value of the wrong type, a missing
    argument) follow the project's rule too: one line on stderr, exit status 2, no usage block."""
    from krang_env.cli import main

    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    assert "error:" in lines[0] and "usage:" not in captured.err and "--help" in lines[0]
    assert captured.out == ""
