"""Every relative link of the Markdown files outside the docs site (README.md and the others that
GitHub shows) names a file that exists, and an anchor names a heading of that file. The docs
site's own pages are checked by `mkdocs build --strict` (`make docs`)."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

#: The Markdown files a reader opens in the repository rather than on the docs site.
PAGES = ["README.md", "CHANGELOG.md", "baselines/README.md", "benches/README.md"]

#: An inline link or image, `[text](target)` or `![alt](target)`, outside code.
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")
FENCE = re.compile(r"^```.*?^```", re.S | re.M)
CODE_SPAN = re.compile(r"`[^`\n]*`")
HEADING = re.compile(r"^#{1,6} +(.+?) *$", re.M)


def anchor(heading: str) -> str:
    """The anchor GitHub and MkDocs give a heading: lower case, punctuation dropped, spaces as -."""
    text = CODE_SPAN.sub(lambda m: m.group(0).strip("`"), heading).lower()
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def anchors(path: Path) -> set:
    text = FENCE.sub("", path.read_text(encoding="utf-8"))
    return {anchor(h) for h in HEADING.findall(text)}


def links(page: str) -> list:
    text = FENCE.sub("", (ROOT / page).read_text(encoding="utf-8"))
    text = CODE_SPAN.sub("", text)
    return [t for t in LINK.findall(text) if not re.match(r"[a-z]+:", t)]


def test_the_links_are_found():
    # The README links to its docs pages, results and neighbours; an extraction that finds
    # none would make the test below pass on nothing.
    assert len(links("README.md")) >= 15


def test_the_anchor_rule_matches_headings():
    assert anchor("Learned balancers against LQR") == "learned-balancers-against-lqr"
    assert anchor("`rollout`") == "rollout"
    assert anchor("RLlib PPO at 20 ms") == "rllib-ppo-at-20-ms"


@pytest.mark.parametrize("page", PAGES)
def test_every_relative_link_names_a_file(page):
    base = (ROOT / page).parent
    broken = []
    for target in links(page):
        path_part, _, fragment = target.partition("#")
        path = (base / path_part).resolve() if path_part else ROOT / page
        if not path.exists():
            broken.append(target)
        elif fragment and path.suffix == ".md" and fragment not in anchors(path):
            broken.append(target)
    assert not broken, f"{page}: links to nothing: {broken}"
