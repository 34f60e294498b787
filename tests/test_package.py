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


def _cli_without(module, *args):
    code = (
        f"import sys; sys.modules[{module!r}] = None\n"
        "from krang_env.cli import main\n"
        f"raise SystemExit(main({list(args)!r}))\n"
    )
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)


def test_a_missing_optional_dependency_gives_one_line_with_the_install_hint(tmp_path):
    frame = _cli_without("matplotlib", "demo", "--frame", str(tmp_path / "f.png"))
    assert frame.returncode == 1
    assert frame.stderr == (
        'krang-env demo needs matplotlib, which is not installed; install it with: pip install "krang-env[plots]"\n'
    )
    reproduce = _cli_without("scipy", "reproduce", "--out", str(tmp_path))
    assert reproduce.returncode == 1
    assert reproduce.stderr == (
        'krang-env reproduce needs scipy, which is not installed; install it with: pip install "krang-env[plots]"\n'
    )


def test_install_hint_leaves_other_import_errors_alone():
    from krang_env.extras import install_hint

    assert install_hint(ModuleNotFoundError("no", name="not_an_extra"), "x") is None
    assert install_hint(ModuleNotFoundError("no", name="pygame.display"), "y").endswith('"krang-env[human]"')


def test_loading_a_learned_balancer_without_sb3_gives_the_install_hint(tmp_path):
    import json
    import zipfile

    from krang_env.learned import MODEL_FILE, SETTINGS_FILE, Settings

    settings = Settings(
        algo="ppo",
        env_id="KrangBalance-v0",
        env_kwargs={},
        action_repeat=1,
        action_scale=50.0,
        obs_mean=(0.0, 0.0, 0.0, 0.0),
        obs_var=(1.0, 1.0, 1.0, 1.0),
        clip_obs=10.0,
        epsilon=1e-8,
        training={},
    )
    (tmp_path / SETTINGS_FILE).write_text(json.dumps(settings.to_json()))
    with zipfile.ZipFile(tmp_path / MODEL_FILE, "w") as archive:
        archive.writestr("data", "{}")
        archive.writestr("policy.pth", "")
    code = (
        "import sys; sys.modules['stable_baselines3'] = None\n"
        "from krang_env.learned import load\n"
        f"load({str(tmp_path)!r}, trust_pickle=True)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode != 0
    assert done.stderr.splitlines()[-1] == (
        "ImportError: loading a learned balancer needs stable_baselines3, which is not installed; "
        'install it with: pip install "krang-env[sb3]"'
    )


def test_bare_command_is_the_comparison_and_needs_neither_sb3_nor_torch(tmp_path, monkeypatch):
    """`krang-env` alone runs `krang-env compare`, which loads the shipped balancers from their
    arrays: it runs with Stable-Baselines3 and torch missing."""
    import krang_env.studies.comparison.cli as compare_cli
    from krang_env.cli import main

    seen = []
    monkeypatch.setattr(compare_cli, "main", lambda args: seen.append(args) or 0)
    assert main([]) == 0 and seen == [[]]
    code = (
        "import sys; sys.modules['stable_baselines3'] = sys.modules['torch'] = None\n"
        "from krang_env.cli import main\n"
        "raise SystemExit(main(['compare', '--scenarios', 'nominal', '--episodes', '1', '--no-robustness', "
        f"'--no-plots', '--out', {str(tmp_path / 'out')!r}]))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "| PPO | SAC | TD3 |" in done.stdout
