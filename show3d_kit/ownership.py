"""What the kit made: marks on its outputs, so that it never replaces what it did not make.

- A file written through :mod:`show3d_kit.atomic` carries the extended attribute
  ``user.show3d_kit`` (set on the temporary before it is renamed into place).
- A folder the kit makes holds a small marker, ``.show3d-kit-output.json``: the
  command that made it and, for a folder written whole (``report``, ``synth``),
  the list of its files.

A path counts as the kit's when it carries its mark (or, where the file system
keeps no extended attributes, when the marker of the folder it lies in lists it
or the folder was made by the kit). Everything else (a user's file, a mirror,
a folder of notes) is never overwritten, replaced or removed: the command
refuses with one line instead.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
from collections.abc import Collection
from pathlib import Path
from typing import Any

from show3d_kit import __version__, strict_json
from show3d_kit.durable import replace_durably
from show3d_kit.errors import KitError, os_error_cause

MARKER = ".show3d-kit-output.json"
XATTR = "user.show3d_kit"
#: How many folders up a file's marker folder is looked for.
_MARKER_DEPTH = 8
_NO_XATTR = frozenset({errno.ENOTSUP, errno.EOPNOTSUPP, errno.EPERM})


def mark_file(path: str | Path, command: str = "") -> None:
    """Mark ``path`` (a file the kit just wrote) as the kit's; silent where xattrs are unsupported."""
    try:
        os.setxattr(path, XATTR, (command or "show3d-kit").encode(), follow_symlinks=False)
    except OSError:
        pass


def _xattr_state(path: Path) -> bool | None:
    """True: marked; False: xattrs work here and it is not marked; None: no xattrs here."""
    try:
        os.getxattr(path, XATTR, follow_symlinks=False)
        return True
    except OSError as err:
        if err.errno in _NO_XATTR:
            return None
        return False


def write_marker(folder: str | Path, command: str, files: Collection[str] | None = None) -> None:
    """Write the marker of a kit output folder (``files``: its files, relative, when known)."""
    doc: dict[str, Any] = {
        "made_by": "show3d-kit",
        "command": command or "show3d-kit",
        "kit_version": __version__,
    }  # no time stamp: the same inputs give the same bytes
    if files is not None:
        doc["files"] = sorted(files)
    path = Path(folder) / MARKER
    # Whole or not at all (a second writer of the same new folder may be reading it), a power
    # cut included: a temporary beside it, renamed into place durably. Mode 0666 less the
    # umask, as any file.
    tmp = path.with_name(f"{MARKER}.{os.getpid()}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o666)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(strict_json.dumps(doc, indent=1) + "\n")
        mark_file(tmp, command)
        replace_durably(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def read_marker(folder: str | Path) -> dict[str, Any] | None:
    """The marker of ``folder``, or None when it has none (or an unreadable one)."""
    path = Path(folder) / MARKER
    if path.is_symlink() or not path.is_file():
        return None
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(doc, dict) or doc.get("made_by") != "show3d-kit":
        return None
    return doc


def _marked_folder(path: Path) -> tuple[Path, dict[str, Any]] | None:
    folder = path.parent
    for _ in range(_MARKER_DEPTH):
        doc = read_marker(folder)
        if doc is not None:
            return folder, doc
        if folder.parent == folder:
            return None
        folder = folder.parent
    return None


def is_kit_file(path: str | Path) -> bool:
    """Whether ``path`` (an existing file) was written by the kit."""
    path = Path(path)
    if path.is_symlink() or not path.is_file():
        return False
    state = _xattr_state(path)
    if state:
        return True
    found = _marked_folder(path)
    if found is None:
        return False
    folder, doc = found
    listed = doc.get("files")
    if isinstance(listed, list) and path.relative_to(folder).as_posix() in listed:
        return True
    return state is None  # no xattrs on this file system: the kit's folder vouches for it


def refuse_foreign_file(path: str | Path) -> None:
    """Raise unless ``path`` may be replaced: it does not exist, or it is a file the kit wrote."""
    path = Path(path)
    if path.is_symlink():
        raise KitError("is a symbolic link; refusing to replace it (give the real path)", path=path)
    if path.is_dir():
        raise KitError("is a folder, expected a file path", path=path)
    if path.exists() and not is_kit_file(path):
        raise KitError(
            "exists and was not written by show3d-kit (it carries no mark of the kit's); "
            "refusing to overwrite it: remove it yourself or choose another path",
            path=path,
        )


def _check_folder(folder: Path, command: str, accept: Collection[str]) -> dict[str, Any] | None:
    """The marker of an existing non-empty ``folder`` the command may use, else raise.

    ``command`` "" accepts an output folder of any command of the kit.
    """
    if folder.is_symlink():
        raise KitError(
            "is a symbolic link; refusing to replace it (give the real path)", path=folder
        )
    if not folder.is_dir():
        raise KitError("is a file, expected a folder", path=folder)
    doc = read_marker(folder)
    if doc is None:
        inside = _marked_folder(folder)
        if inside is not None:  # a folder inside one of the kit's (e.g. a store's recording)
            return {**inside[1], "command": command}
        if not any(not p.name.startswith(f"{MARKER}.") for p in folder.iterdir()):
            return None  # empty, or only another writer's marker on its way in
        raise KitError(
            f"exists and is not an output of show3d-kit (no {MARKER}); refusing to write "
            "into or replace it: choose a new or empty folder",
            path=folder,
        )
    allowed = {command, *accept}
    if command and doc.get("command") not in allowed:
        raise KitError(
            f"is the output of `show3d-kit {doc.get('command')}`, not of `{command}`; "
            "refusing to replace it: choose another folder",
            path=folder,
        )
    return doc


def foreign_files(folder: Path) -> list[str]:
    """Files below ``folder`` that the kit did not write (relative paths, sorted)."""
    doc = read_marker(folder) or {}
    listed = set(doc.get("files") or ())
    foreign = []
    for dirpath, dirnames, filenames in os.walk(folder):
        here = Path(dirpath)
        names = filenames + [d for d in dirnames if (here / d).is_symlink()]
        for name in names:
            p = here / name
            rel = p.relative_to(folder).as_posix()
            if rel == MARKER or rel in listed:
                continue
            if p.is_symlink() or _xattr_state(p) is False:
                foreign.append(rel)
    return sorted(foreign)


def check_replaceable_folder(
    folder: str | Path, command: str, accept: Collection[str] = ()
) -> None:
    """Raise unless the whole of ``folder`` may be replaced by ``command``'s new output.

    It may when it does not exist, is empty, or is an output of ``command`` (or
    of one in ``accept``) holding nothing but the kit's files.
    """
    folder = Path(folder)
    if not folder.exists() and not folder.is_symlink():
        return
    if _check_folder(folder, command, accept) is None:
        return
    foreign = foreign_files(folder)
    if foreign:
        raise KitError(
            f"holds {foreign[0]!r}"
            + (f" and {len(foreign) - 1} more file(s)" if len(foreign) > 1 else "")
            + " that show3d-kit did not write; refusing to replace the folder (move them out first)",
            path=folder,
        )


def claim_folder(folder: str | Path, command: str, accept: Collection[str] = ()) -> Path:
    """Make (or adopt) ``folder`` as ``command``'s output folder, written into file by file.

    A missing or empty folder is made the kit's (its marker is written); a folder
    of the kit's (``command`` or one in ``accept``) is used as it is; anything
    else is refused before anything is written.
    """
    folder = Path(folder)
    if not (folder.exists() or folder.is_symlink()):
        try:
            folder.mkdir(parents=True)
        except FileExistsError:  # another writer made it meanwhile: check it as found
            pass
        except OSError as err:
            raise KitError(
                f"cannot create the folder ({os_error_cause(err)})", path=folder
            ) from None
    if _check_folder(folder, command, accept) is not None:
        return folder
    try:
        write_marker(folder, command)
    except OSError as err:
        raise KitError(
            f"cannot write into the folder ({os_error_cause(err)})", path=folder
        ) from None
    return folder
