"""Every ```python block of README.md and baselines/README.md runs as pasted, on its own, in a
fresh namespace (blocks that load a model trained by baselines/train_sb3.py are left out; blocks
that need an extra run where it is installed)."""

import re
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

#: A fenced python block, possibly indented (inside a list item).
BLOCK = re.compile(r"^( *)```python\n(.*?)^\1```", re.S | re.M)

#: Modules whose use in a block means it needs that optional dependency.
EXTRA_MODULES = {
    "krang_env.sb3": "stable_baselines3",
    "stable_baselines3": "stable_baselines3",
    "from krang_env.policies import load": "stable_baselines3",
}

#: What a block that needs a trained model reads.
TRAINED_MODEL = "runs/"


def python_blocks(path: Path) -> list:
    text = path.read_text(encoding="utf-8")
    blocks = []
    for match in BLOCK.finditer(text):
        line = text.count("\n", 0, match.start()) + 1
        blocks.append((f"{path.relative_to(ROOT)}:{line}", textwrap.dedent(match.group(2))))
    return blocks


README_BLOCKS = python_blocks(ROOT / "README.md")
BASELINES_BLOCKS = python_blocks(ROOT / "baselines" / "README.md")
RUNNABLE = [(name, code) for name, code in README_BLOCKS + BASELINES_BLOCKS if TRAINED_MODEL not in code]


def test_the_blocks_are_found():
    assert len(README_BLOCKS) == 7
    assert len(BASELINES_BLOCKS) == 1 and TRAINED_MODEL not in BASELINES_BLOCKS[0][1]


@pytest.mark.parametrize(("name", "code"), RUNNABLE, ids=[name for name, _ in RUNNABLE])
def test_block_runs_as_pasted(name, code, tmp_path, monkeypatch):
    for module, requirement in EXTRA_MODULES.items():
        if module in code:
            pytest.importorskip(requirement)
    monkeypatch.chdir(tmp_path)  # a block that writes files writes them here
    exec(compile(code, name, "exec"), {"__name__": "__readme__"})
