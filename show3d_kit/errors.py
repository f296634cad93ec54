"""The kit's one error type: bad input, reported as one clear line.

Every stage raises :class:`KitError` with a message that names the file (and the
line, frame or sample) and what was expected. The CLI prints it as one line and
exits non-zero; it never shows a traceback for bad input.
"""

from __future__ import annotations

from pathlib import Path


class KitError(Exception):
    """Bad input or a refused operation; ``str(err)`` is the one line users see."""

    exit_code = 2

    def __init__(self, message: str, *, path: str | Path | None = None, where: str | None = None):
        parts = []
        if path is not None:
            parts.append(str(path))
        if where:
            parts.append(where)
        prefix = ": ".join(parts)
        super().__init__(f"{prefix}: {message}" if prefix else message)
