"""The frame store's advisory locks: two writers of one store (``extract`` runs, shards of
a cluster) never write the same recording at once.

One lock file, ``STORE/.extract.lock``, locked by byte range (``fcntl.lockf``): byte 0
guards the store's settings (``store.json``), one byte per recording (a hash of its
name) the rest, so writers of different recordings never wait for each other. The
locks are the process's: released when it ends, however it ends (a SIGKILL too), so a
killed writer never leaves a store locked.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import os
from collections.abc import Callable, Iterator
from pathlib import Path

from show3d_kit.ownership import mark_file

LOCK_FILE = ".extract.lock"
#: The byte that guards ``store.json``.
SETTINGS_SLOT = 0
_SLOTS = 1 << 30


def recording_slot(subject_id: str, scene_id: str) -> int:
    """The byte of a recording's lock (two recordings may share one: they then take turns)."""
    digest = hashlib.sha256(f"{subject_id}/{scene_id}".encode()).digest()
    return 1 + int.from_bytes(digest[:8], "big") % _SLOTS


@contextlib.contextmanager
def locked(store: Path, slot: int, on_wait: Callable[[], None] = lambda: None) -> Iterator[None]:
    """Hold byte ``slot`` of the store's lock file (waiting for another writer's release)."""
    fd = os.open(store / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        mark_file(store / LOCK_FILE, "extract")  # the kit's own file in the store
        try:
            fcntl.lockf(fd, fcntl.LOCK_EX | fcntl.LOCK_NB, 1, slot)
        except (BlockingIOError, PermissionError):  # held by another writer (EAGAIN, EACCES)
            on_wait()
            fcntl.lockf(fd, fcntl.LOCK_EX, 1, slot)
        yield
    finally:
        os.close(fd)  # releases every lock of this process on the file: never nest two
