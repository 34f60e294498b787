"""Ray is optional: without it, the features that need it say in one line which extra brings
it, and nothing else changes."""

import subprocess
import sys

import pytest

HINT = 'needs ray, which is not installed; install it with: pip install "krang-env[rllib]"'


def _without_ray(code: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", "import sys; sys.modules['ray'] = None\n" + code], capture_output=True, text=True
    )


def test_evaluate_over_ray_without_ray_is_one_line_naming_the_extra():
    done = _without_ray(
        "from krang_env.cli import main; raise SystemExit(main(['evaluate', '--ray', '--scenarios', 'nominal']))"
    )
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [f"krang-env evaluate: error: evaluating over Ray {HINT}"]


def test_import_krang_env_needs_neither_ray_nor_torch():
    done = _without_ray(
        "sys.modules['torch'] = None\nimport krang_env, krang_env.integrations.rllib, "
        "krang_env.evaluation.on_ray\nprint('ok')"
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "ok"


def test_rllib_configs_without_ray_raise_the_install_hint():
    from krang_env.integrations.rllib import algorithm_config

    if "ray" in sys.modules or _ray_installed():
        pytest.skip("ray is installed here")
    with pytest.raises(ImportError, match="krang-env\\[rllib\\]"):
        algorithm_config("ppo")


def _ray_installed() -> bool:
    import importlib.util

    return importlib.util.find_spec("ray") is not None
