"""The package surface: what `import krang_env` gives and what it must not pull in."""

import subprocess
import sys

import krang_env


def test_import_needs_neither_torch_nor_sb3(tmp_path):
    code = "import sys, krang_env; print('torch' in sys.modules, 'stable_baselines3' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


def test_public_names_exist():
    for name in krang_env.__all__:
        assert hasattr(krang_env, name), name


def test_cli_demo_prints_the_summary(capsys):
    from krang_env.cli import main

    assert main(["demo"]) == 0
    out = capsys.readouterr().out
    assert "-225.8715" in out and "-70.5301" in out and "stayed up" in out
