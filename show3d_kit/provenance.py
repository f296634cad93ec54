"""What made an output: the git commit, the resolved config and the input hashes.

The machine a number was computed on is :mod:`show3d_kit.machine`'s (it may import torch;
this module, which the scoring core reads, never does).
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import subprocess
from pathlib import Path
from typing import Any

from show3d_kit import __version__
from show3d_kit.resources import source_checkout


def git_commit() -> str:
    """The kit's git commit (with ``-dirty`` when the tree has changes) when it is imported
    from a source checkout (``unknown`` if git cannot tell); for an installed package,
    ``installed <version>``: the commit of whatever repository encloses its folder is not
    the kit's."""
    root = source_checkout()
    if root is None:
        return f"installed {__version__}"
    try:
        sha = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        ).stdout.strip()
        return sha + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def file_sha256(path: str | Path, chunk: int = 1 << 20) -> str:
    """SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()


def provenance(
    config: dict[str, Any] | None = None, inputs: dict[str, str | Path] | None = None
) -> dict[str, Any]:
    """A record to store beside (or inside) an output."""
    return {
        "kit_version": __version__,
        "git_commit": git_commit(),
        "created_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "config": config or {},
        "inputs": {
            name: {"path": str(p), "sha256": file_sha256(p)} for name, p in (inputs or {}).items()
        },
    }
