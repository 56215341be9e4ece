# SPDX-License-Identifier: Apache-2.0
"""The README is a first-day page whose links lead somewhere, and the docs' examples run.

The measured tables, benchmark rounds and design notes live in ``docs/`` (issue 22); these
checks keep the README short, every relative link in it and in ``docs/*.md`` pointing at a file
(and, with ``#anchor``, at a heading of that file), and the public-API example in
``docs/design.md`` working.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"
DOCS = sorted((REPO / "docs").glob("*.md"))
README_MAX_LINES = 250

FENCE = re.compile(r"^```.*?^```", re.MULTILINE | re.DOTALL)
INLINE_CODE = re.compile(r"`[^`\n]*`")
LINK = re.compile(r"!?\[[^\]\n]*\]\(([^)\s]+)\)")
HEADING = re.compile(r"^#{1,6}\s+(.+?)\s*$", re.MULTILINE)


def prose(text: str) -> str:
    """The text without fenced code blocks and inline code (links there are not links)."""
    return INLINE_CODE.sub("", FENCE.sub("", text))


def anchors(path: Path) -> set[str]:
    """GitHub's anchors for the headings of a Markdown file (duplicates numbered -1, -2, ...)."""
    seen: dict[str, int] = {}
    found = set()
    for heading in HEADING.findall(FENCE.sub("", path.read_text())):
        slug = re.sub(r"[^\w\- ]", "", heading.replace("`", "").lower()).replace(" ", "-")
        count = seen.get(slug, 0)
        seen[slug] = count + 1
        found.add(slug if count == 0 else f"{slug}-{count}")
    return found


def relative_links(path: Path) -> list[str]:
    """Every link target in the file that is not a URL."""
    return [target for target in LINK.findall(prose(path.read_text()))
            if not re.match(r"^[a-z][a-z0-9+.-]*:", target)]


@pytest.mark.parametrize("page", [README, *DOCS], ids=lambda p: p.relative_to(REPO).as_posix())
def test_every_relative_link_resolves_to_a_file_and_heading(page):
    broken = []
    for target in relative_links(page):
        name, _, anchor = target.partition("#")
        file = (page.parent / name).resolve() if name else page
        if not file.exists():
            broken.append(f"{target}: no file {file}")
        elif anchor and file.suffix == ".md" and anchor not in anchors(file):
            broken.append(f"{target}: no heading #{anchor} in {file.relative_to(REPO)}")
    assert not broken, "\n".join(broken)


def test_the_readme_links_every_page_under_docs():
    linked = {(README.parent / t.partition("#")[0]).resolve() for t in relative_links(README)}
    assert [p.name for p in DOCS if p.resolve() not in linked] == []


def test_the_readme_stays_a_first_day_page_with_the_quick_start_first():
    text = README.read_text()
    assert len(text.splitlines()) <= README_MAX_LINES, "move measured detail to docs/"
    first_block = FENCE.search(text).group(0).splitlines()
    assert [line.split()[:2] for line in first_block[1:3]] == [["make", "demo"], ["make", "test"]]


def test_the_readme_lists_every_offline_command():
    from mpc_tracker.cli import build_parser

    parser = build_parser()
    (subparsers,) = [a for a in parser._actions if a.dest == "command"]
    text = README.read_text()
    assert [name for name in subparsers.choices if f"| `{name}` |" not in text] == []


def python_blocks(path: Path) -> list[str]:
    return [block.group(1) for block in re.finditer(r"^```python\n(.*?)^```", path.read_text(),
                                                    re.MULTILINE | re.DOTALL)]


def test_the_public_api_example_in_docs_design_runs_and_gives_a_command(capsys):
    (example,) = python_blocks(REPO / "docs" / "design.md")
    namespace: dict = {}
    exec(compile(example, "docs/design.md", "exec"), namespace)
    assert namespace["decision"].command.shape == (2,)
    assert capsys.readouterr().out.strip().startswith("[")
