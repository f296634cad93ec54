"""A cache of parsed ``labels.jsonl`` files, addressed by their content.

Reference labels are read by every ``evaluate``; parsing 19,000 rows of JSON
costs more than the scoring. The parsed rows are kept as a ``.npz`` under
``<user cache dir>/show3d-kit/labels/<sha256 of the file>-v<CACHE_VERSION>.npz``
(``$SHOW3D_KIT_CACHE_DIR`` replaces ``<user cache dir>/show3d-kit``; set it to
``off`` to disable the cache). The entry records the file's size, mtime and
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

from show3d_kit.constants import HANDS
from show3d_kit.submission.jsonl import Rows

#: Bumped whenever the reading rules or the entry layout change.
CACHE_VERSION = 1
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


def _load(entry: Path, sha256: str) -> Rows | None:
    try:
        with np.load(entry, allow_pickle=False) as npz:
            meta = json.loads(str(npz["meta"]))
            if meta.get("sha256") != sha256 or meta.get("version") != CACHE_VERSION:
                return None
            ids = npz["sample_ids"]
            fields = {h: npz[f"{h}_mm"] for h in HANDS}
            present = {h: npz[f"{h}_present"] for h in HANDS}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
        return None
    n = ids.shape[0]
    if any(fields[h].shape != (n, 21, 3) or present[h].shape != (n,) for h in HANDS):
        return None
    return Rows(ids, fields, present, None)


def _store(entry: Path, rows: Rows, sha256: str, source: Path) -> None:
    from show3d_kit.atomic import atomic_path

    stat = source.stat()
    meta = {
        "version": CACHE_VERSION,
        "sha256": sha256,
        "size": stat.st_size,
        "mtime_ns": stat.st_mtime_ns,
        "source": str(source.resolve()),
    }
    arrays: dict[str, np.ndarray] = {
        "meta": np.asarray(json.dumps(meta)),
        "sample_ids": rows.sample_ids,
    }
    for hand in HANDS:
        arrays[f"{hand}_mm"] = rows.fields_mm[hand]
        arrays[f"{hand}_present"] = rows.present[hand]
    try:
        with atomic_path(entry, suffix=".tmp.npz") as tmp:
            np.savez(tmp, **arrays)
    except OSError as err:
        log.debug("labels cache not written (%s): %s", entry, err)


def cached_rows(source: Path, data: bytes, parse: Callable[[bytes], Rows]) -> Rows:
    """``parse(data)``, served from the cache when an entry for exactly these bytes exists."""
    root = cache_dir()
    if root is None:
        return parse(data)
    sha256 = hashlib.sha256(data).hexdigest()
    entry = _entry_path(root, sha256)
    if entry.is_file():
        rows = _load(entry, sha256)
        if rows is not None:
            return rows
    rows = parse(data)
    _store(entry, rows, sha256, source)
    return rows
