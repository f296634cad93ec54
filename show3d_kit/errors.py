"""The kit's one error type: bad input, reported as one clear line.

Every stage raises :class:`KitError` with a message that names the file (and the
line, frame or sample) and what was expected. The CLI prints it as one line and
exits non-zero; it never shows a traceback for bad input.

An :class:`OSError` on an input or output (permission, a read-only or full disk, ...)
is bad input too: the CLI's error boundary (:mod:`show3d_kit.cli.main`) turns any that
reaches it into a :class:`DiskError`, one line naming the path and the cause; the kit's
writers (:mod:`show3d_kit.atomic`, :mod:`show3d_kit.submission.file_unit`) name their
target rather than their temporary (:func:`disk_error`).
"""

from __future__ import annotations

import errno
import os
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


#: The cause of an OS error in the user's words, by errno (else the system's own text).
_CAUSES: dict[int, str] = {
    errno.EACCES: "permission denied",
    errno.EPERM: "operation not permitted (permission denied, or the file or folder is immutable)",
    errno.EROFS: "read-only file system",
    errno.ENOSPC: "no space left on the device",
    errno.EDQUOT: "disk quota exceeded",
    errno.EFBIG: "file too large for the file system",
    errno.ENOENT: "no such file or folder",
    errno.ENOTDIR: "a part of the path is not a folder",
    errno.EISDIR: "is a folder",
    errno.EEXIST: "already exists",
    errno.EIO: "input/output error (a failing disk or a lost network mount?)",
    errno.EMFILE: "too many open files",
    errno.ENAMETOOLONG: "file name too long",
    errno.ELOOP: "too many levels of symbolic links",
}


def os_error_cause(err: OSError) -> str:
    """What went wrong, in a few words (``no space left on the device``, ...)."""
    if err.errno in _CAUSES:
        return _CAUSES[err.errno]
    return (err.strerror or str(err) or type(err).__name__).lower()


def os_error_path(err: OSError) -> str | None:
    """The path an OS error names (the second one of a rename), or None."""
    names = [n for n in (err.filename, err.filename2) if n not in (None, "")]
    return os.fsdecode(names[0]) if names else None


class DiskError(KitError):
    """An OS error on an input or output, as one line naming the path and the cause."""

    def __init__(self, err: OSError, path: str | Path | None = None):
        where = path if path is not None else os_error_path(err)
        super().__init__(os_error_cause(err), path=where)
        self.os_error = err


def disk_error(err: OSError, target: str | Path, *temporaries: str | Path) -> DiskError:
    """``err`` as a :class:`DiskError` naming ``target`` when it names none of its own or names
    one of ``temporaries`` (the kit's temporary beside ``target`` is no name for the user)."""
    named = os_error_path(err)
    if named is None:
        return DiskError(err, target)
    for temp in map(os.fspath, temporaries):
        if named == temp:
            return DiskError(err, target)
        if named.startswith(temp + os.sep):  # a file inside a temporary folder
            return DiskError(err, os.path.join(os.fspath(target), named[len(temp) + 1 :]))
    return DiskError(err)
