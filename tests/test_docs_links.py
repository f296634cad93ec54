"""The documentation holds together: every relative link in README.md and docs/**/*.md
resolves (file and, where given, heading anchor), and the README stays a short user's guide
with the licence and citation files it points to."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
PAGES = [README, *sorted((ROOT / "docs").rglob("*.md"))]

# [text](target) and ![alt](target); the text may span lines. Code is removed first.
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
FENCE = re.compile(r"^(```|~~~).*?^\1", re.MULTILINE | re.DOTALL)
CODE_SPAN = re.compile(r"`[^`\n]*`")
HEADING = re.compile(r"^#{1,6}\s+(.+?)\s*#*\s*$", re.MULTILINE)
README_MAX_LINES = 250
# The user's guide's sections, in this order (a heading starts with each).
README_SECTIONS = (
    "Install",
    "Check, score and package",
    "The demo",
    "The stages",
    "Real data on a GPU",
    "A headline result",
    "Documentation",
    "Citation and licence",
)


def prose(text: str) -> str:
    """The text without fenced code blocks and code spans (their brackets are not links)."""
    return CODE_SPAN.sub("", FENCE.sub("", text))


def slug(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = CODE_SPAN.sub(lambda m: m.group(0)[1:-1], heading).strip().lower()
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def anchors(page: Path) -> set[str]:
    return {slug(h) for h in HEADING.findall(FENCE.sub("", page.read_text(encoding="utf-8")))}


def relative_links(page: Path) -> list[str]:
    targets = LINK.findall(prose(page.read_text(encoding="utf-8")))
    return [t for t in targets if not re.match(r"^[a-z][a-z0-9+.-]*:", t)]


def broken_links(page: Path, root: Path = ROOT) -> list[str]:
    broken = []
    for target in relative_links(page):
        path_part, _, anchor = target.partition("#")
        dest = (page.parent / path_part).resolve() if path_part else page
        if not dest.exists():
            broken.append(f"{target}: no such file")
        elif not dest.is_relative_to(root):
            broken.append(f"{target}: outside the repository")
        elif anchor and (dest.suffix != ".md" or anchor not in anchors(dest)):
            broken.append(f"{target}: no heading with anchor #{anchor}")
    return broken


def test_the_link_checker_finds_what_is_broken(tmp_path) -> None:
    root = tmp_path / "repo"
    root.mkdir()
    (tmp_path / "beside.md").write_text("# Beside\n", encoding="utf-8")
    (root / "a.md").write_text("# Title\n\n## Two words\n", encoding="utf-8")
    page = root / "page.md"
    page.write_text(
        "[ok](a.md) [anchor](a.md#two-words) [bad anchor](a.md#three) [here](#title-not)\n"
        "[beside](../beside.md)\n"
        "[missing](b.md) ![img\nover two lines](pic.png) [web](https://example.org/x)\n"
        "`[code](c.md)`\n```\n[fenced](d.md)\n```\n",
        encoding="utf-8",
    )
    problems = broken_links(page, root)
    assert problems == [
        "a.md#three: no heading with anchor #three",
        "#title-not: no heading with anchor #title-not",
        "../beside.md: outside the repository",
        "b.md: no such file",
        "pic.png: no such file",
    ]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_every_relative_link_resolves(page: Path) -> None:
    assert broken_links(page) == []


def test_every_docs_page_is_reachable_from_the_index() -> None:
    index = ROOT / "docs" / "index.md"
    linked = {(index.parent / t.partition("#")[0]).resolve() for t in relative_links(index)}
    pages = {p.resolve() for p in (ROOT / "docs").rglob("*.md")} - {index.resolve()}
    assert sorted(p.relative_to(ROOT).as_posix() for p in pages - linked) == []


def test_readme_is_a_short_guide_in_the_set_order() -> None:
    text = README.read_text(encoding="utf-8")
    assert len(text.splitlines()) < README_MAX_LINES
    headings = HEADING.findall(FENCE.sub("", text))
    found = [
        next((i for i, h in enumerate(headings) if h.startswith(s)), -1) for s in README_SECTIONS
    ]
    assert -1 not in found, dict(zip(README_SECTIONS, found))
    assert found == sorted(found), dict(zip(README_SECTIONS, found))
    # The two set-up commands; CI runs the second.
    assert "make demo" in text and "make test" in text
    assert "make test" in (ROOT / ".ci" / "run").read_text(encoding="utf-8")


def test_licence_and_citation_are_present_and_agree_with_the_package() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    assert project["license"] == "MIT"
    assert (ROOT / "LICENSE").read_text(encoding="utf-8").startswith("MIT License")
    citation = (ROOT / "CITATION.cff").read_text(encoding="utf-8")
    assert citation.startswith("cff-version: 1.2.0")
    assert f"version: {project['version']}" in citation
    assert "Joint-Conditioned Stereo Surface Reasoning for Interaction Field Estimation" in citation
