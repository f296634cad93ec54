"""A cache of parsed ``labels.jsonl`` files, addressed by their content.

Reference labels are read by every ``evaluate``; parsing 19,000 rows of JSON
costs more than the scoring. The parsed rows are kept as a ``.npz`` under
``<user cache dir>/show3d-kit/labels/<sha256 of the file>-v<CACHE_VERSION>.npz``
(``$SHOW3D_KIT_CACHE_DIR`` replaces ``<user cache dir>/show3d-kit``; set it to
``off`` to disable the cache). An entry holds the arrays (and a small JSON of derived values) that
``read_labels`` builds from the file. The entry records the file's size, mtime and
sha256; it is used only when the sha256 of the bytes just read equals the one
in its name and inside it, so an edited labels file can never be served from
an old entry (the hash is computed on every read: about 40 ms for 43 MB).
Entries are written atomically; an unreadable or foreign entry is ignored and
rewritten; a cache that cannot be written is skipped.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

#: Bumped whenever the reading rules or the entry layout change.
CACHE_VERSION = 2
ENV = "SHOW3D_KIT_CACHE_DIR"

log = logging.getLogger(__name__)


def cache_dir() -> Path | None:
    """Where label entries live, or None when the cache is off."""
    env = os.environ.get(ENV)
    if env is not None:
        return None if env.strip().lower() in ("", "off", "0", "none") else Path(env) / "labels"
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "show3d-kit" / "labels"


def _entry_path(root: Path, sha256: str) -> Path:
    return root / f"{sha256}-v{CACHE_VERSION}.npz"


Arrays = dict[str, np.ndarray]


def _load(entry: Path, sha256: str) -> tuple[Arrays, dict] | None:
    try:
        with np.load(entry, allow_pickle=False) as npz:
            meta = json.loads(str(npz["meta"]))
            if meta.get("sha256") != sha256 or meta.get("version") != CACHE_VERSION:
                return None
            arrays = {k: npz[k] for k in npz.files if k != "meta"}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
        return None
    return arrays, dict(meta.get("derived", {}))


def _store(entry: Path, arrays: Arrays, derived: dict, sha256: str, source: Path) -> None:
    from show3d_kit.atomic import atomic_path

    stat = source.stat()
    meta = {
        "version": CACHE_VERSION,
        "sha256": sha256,
        "size": stat.st_size,
        "mtime_ns": stat.st_mtime_ns,
        "source": str(source.resolve()),
        "derived": derived,
    }
    try:
        with atomic_path(entry, suffix=".tmp.npz") as tmp:
            np.savez(tmp, meta=np.asarray(json.dumps(meta)), **arrays)
    except OSError as err:
        log.debug("labels cache not written (%s): %s", entry, err)


def cached(
    source: Path, data: bytes, build: Callable[[bytes], tuple[Arrays, dict]]
) -> tuple[Arrays, dict]:
    """``build(data)`` (arrays, JSON-able derived values), from the cache when an entry for
    exactly these bytes exists."""
    root = cache_dir()
    if root is None:
        return build(data)
    sha256 = hashlib.sha256(data).hexdigest()
    entry = _entry_path(root, sha256)
    if entry.is_file():
        got = _load(entry, sha256)
        if got is not None:
            return got
    arrays, derived = build(data)
    _store(entry, arrays, derived, sha256, source)
    return arrays, derived
