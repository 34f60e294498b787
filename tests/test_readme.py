"""Every ```python block of README.md, baselines/README.md and the docs site's pages (docs/**/*.md)
runs as pasted, on its own, in a fresh namespace (blocks that load a model trained by
baselines/train_sb3.py are left out; blocks that need an extra run where it is installed)."""

import re
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

#: A fenced python block, possibly indented (inside a list item).
BLOCK = re.compile(r"^( *)```python\n(.*?)^\1```", re.S | re.M)

#: Modules whose use in a block means it needs that optional dependency.
EXTRA_MODULES = {
    "krang_env.integrations.sb3": "stable_baselines3",
    "stable_baselines3": "stable_baselines3",
    "from krang_env.learned import load": "stable_baselines3",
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
DOCS_PAGES = sorted((ROOT / "docs").rglob("*.md"))
DOCS_BLOCKS = [block for page in DOCS_PAGES for block in python_blocks(page)]
RUNNABLE = [(name, code) for name, code in README_BLOCKS + BASELINES_BLOCKS + DOCS_BLOCKS if TRAINED_MODEL not in code]

#: How many python blocks each docs page holds: a block lost in an edit (a broken fence) fails here.
DOCS_BLOCK_COUNTS = {
    "docs/control.md": 1,
    "docs/environment.md": 1,
    "docs/learned.md": 1,
    "docs/physics.md": 1,
    "docs/scenarios.md": 1,
    "docs/tuning.md": 2,
    "docs/vector.md": 3,
}


def test_the_blocks_are_found():
    assert len(README_BLOCKS) == 4
    assert len(BASELINES_BLOCKS) == 1 and TRAINED_MODEL not in BASELINES_BLOCKS[0][1]
    counts = {}
    for name, _ in DOCS_BLOCKS:
        page = name.rsplit(":", 1)[0]
        counts[page] = counts.get(page, 0) + 1
    assert counts == DOCS_BLOCK_COUNTS
    assert not any(TRAINED_MODEL in code for _, code in DOCS_BLOCKS)


@pytest.mark.parametrize(("name", "code"), RUNNABLE, ids=[name for name, _ in RUNNABLE])
def test_block_runs_as_pasted(name, code, tmp_path, monkeypatch):
    for module, requirement in EXTRA_MODULES.items():
        if module in code:
            pytest.importorskip(requirement)
    monkeypatch.chdir(tmp_path)  # a block that writes files writes them here
    exec(compile(code, name, "exec"), {"__name__": "__readme__"})
