"""A list of problems found at once (nuScenes-devkit style), grouped by kind.

``package`` and ``validate`` check everything before they answer and report
every problem: each kind of problem is one line with its count and the first
examples, so that a submission made for another manifest gives a few lines, not
twenty thousand.
"""

from __future__ import annotations

import dataclasses

from show3d_kit.errors import KitError

EXAMPLES = 3


@dataclasses.dataclass
class Problems:
    """Problems by kind: ``{kind: [example, ...]}`` (kinds in the order first seen)."""

    by_kind: dict[str, list[str]] = dataclasses.field(default_factory=dict)

    def add(self, kind: str, example: str) -> None:
        self.by_kind.setdefault(kind, []).append(example)

    def extend(self, kind: str, examples: list[str]) -> None:
        if examples:
            self.by_kind.setdefault(kind, []).extend(examples)

    def __bool__(self) -> bool:
        return bool(self.by_kind)

    def count(self) -> int:
        return sum(len(v) for v in self.by_kind.values())

    def lines(self) -> list[str]:
        """One line per kind: ``kind: N (e.g. a, b, c)``; a kind with one example shows it whole."""
        out = []
        for kind, examples in self.by_kind.items():
            if len(examples) == 1:
                out.append(f"{kind}: {examples[0]}")
            else:
                shown = ", ".join(examples[:EXAMPLES])
                more = f", ... {len(examples) - EXAMPLES} more" if len(examples) > EXAMPLES else ""
                out.append(f"{kind}: {len(examples)} ({shown}{more})")
        return out

    def as_dict(self) -> dict[str, list[str]]:
        return {k: list(v) for k, v in self.by_kind.items()}


class ProblemsError(KitError):
    """Raised with every problem found; ``str()`` is one line, ``.problems`` holds them all."""

    def __init__(self, what: str, problems: Problems, *, path: str | None = None):
        self.problems = problems
        lines = problems.lines()
        super().__init__(f"{what}: {problems.count()} problem(s): " + " | ".join(lines), path=path)
