"""The last step of every output: onto its final name so that it survives a power cut.

A rename makes an output whole for every process that reads it, not for the disk: after a
power cut, a file renamed into place before its data reached the disk can come back empty,
and a rename not yet written into its folder can be undone. :func:`replace_durably` is the
one way the kit puts an output at its final name: the data on the disk first (``fsync`` of
the file, or of every file and folder of a folder), then the rename, then the folder that
holds the new name (``fsync`` of the parent).

The writers of :mod:`show3d_kit.atomic` (every file and folder written whole: checkpoints,
manifests, prediction files, JSON, reports), ``package``'s unit of files
(:mod:`show3d_kit.submission.file_unit`), the recordings of the frame store
(:mod:`show3d_kit.data.extract`), a folder's marker (:mod:`show3d_kit.ownership`) and
``finetune``'s object manifest all end here. The module imports nothing of the kit, so that
:mod:`show3d_kit.ownership`, on which :mod:`show3d_kit.atomic` builds, can use it as well.
"""

from __future__ import annotations

import errno
import os
from pathlib import Path

#: A folder on a file system that cannot fsync folders answers with one of these: the rename
#: is then as durable as that file system makes it.
_NO_FOLDER_FSYNC = frozenset({errno.EINVAL, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EBADF})


def fsync_file(path: str | Path) -> None:
    """Flush the data of the file ``path`` (already written and closed) to the disk."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_folder(folder: str | Path) -> None:
    """Flush the entries of ``folder`` (names made or renamed in it) to the disk."""
    fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    except OSError as err:
        if err.errno not in _NO_FOLDER_FSYNC:
            raise
    finally:
        os.close(fd)


def fsync_tree(folder: str | Path) -> None:
    """Flush every file of ``folder``, then each folder in it, deepest first, then ``folder``."""
    for here, _dirs, files in os.walk(folder, topdown=False):
        for name in sorted(files):
            path = os.path.join(here, name)
            if not os.path.islink(path):
                fsync_file(path)
        fsync_folder(here)


def write_new_file(path: str | Path, data: bytes) -> None:
    """Create ``path`` (it must not exist; mode 0666 less the umask) holding ``data``, on the disk."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())


def replace_durably(src: str | Path, dst: str | Path) -> None:
    """Rename the complete file or folder ``src`` onto ``dst`` (``os.replace``), durably:
    ``src``'s data on the disk before the rename, the rename in ``dst``'s folder after it."""
    src, dst = Path(src), Path(dst)
    if src.is_dir() and not src.is_symlink():
        fsync_tree(src)
    else:
        fsync_file(src)
    os.replace(src, dst)
    fsync_folder(dst.parent)
