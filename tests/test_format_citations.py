"""Every section of the format page that the kit cites exists.

Modules, configs and docs cite the official format as ``docs/format.md "Section"`` (the
heading's text, in double quotes; a citation may wrap onto the next line of a docstring or
comment). Each cited section must be a heading of docs/format.md, and nothing points to the
challenge's own ``FORMAT.md``, which is not part of the repository.
"""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FORMAT_PAGE = ROOT / "docs" / "format.md"
# docs/format.md "Name", the name possibly wrapped over a comment or docstring line break.
CITATION = re.compile(r'docs/format\.md(?:\s|#:?)+"([^"]+)"')
HEADING = re.compile(r"^#{1,6}\s+(.+?)\s*$", re.MULTILINE)
FENCE = re.compile(r"^```.*?^```", re.MULTILINE | re.DOTALL)


def sources() -> list[Path]:
    """What a participant or a developer reads: the package, configs, Makefile, docs."""
    found = [*(ROOT / "show3d_kit").rglob("*.py"), *(ROOT / "pipelines").rglob("*.toml")]
    found += [*(ROOT / "benchmarks").glob("*.py"), ROOT / "Makefile", ROOT / "README.md"]
    return sorted(found + [*(ROOT / "docs").rglob("*.md")])


def cited_sections(text: str) -> list[str]:
    """The section names cited in ``text``, line breaks (and comment marks) folded."""
    return [re.sub(r"\s*\n\s*(?:#:?\s*)?", " ", m).strip() for m in CITATION.findall(text)]


def headings(page: Path) -> set[str]:
    return set(HEADING.findall(FENCE.sub("", page.read_text(encoding="utf-8"))))


def test_the_citation_reader_folds_wrapped_names() -> None:
    text = 'see docs/format.md "The label\n    rule" and (docs/format.md\n#: "Reference numbers")'
    assert cited_sections(text) == ["The label rule", "Reference numbers"]


def test_every_cited_section_is_a_heading_of_the_format_page() -> None:
    known = headings(FORMAT_PAGE)
    missing, count = [], 0
    for path in sources():
        for name in cited_sections(path.read_text(encoding="utf-8")):
            count += 1
            if name not in known:
                missing.append(f"{path.relative_to(ROOT)}: {name!r}")
    assert missing == [], f"not a heading of docs/format.md (headings: {sorted(known)})"
    assert count >= 40  # the modules do cite it; a changed syntax would find none


def test_nothing_points_to_the_challenge_format_file() -> None:
    offenders = [
        f"{p.relative_to(ROOT)}:{i}"
        for p in sources()
        for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1)
        if re.search(r"(?<![\w/-])FORMAT\.md", line)
    ]
    assert offenders == []
