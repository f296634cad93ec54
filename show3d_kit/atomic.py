"""Atomic outputs: write to a temporary sibling, then rename.

A failed or interrupted stage never leaves a half-written file behind: either
the complete new file is in place, or nothing (the old file, if any) is. A power
cut neither: the temporary's data reach the disk before the rename, and the
rename reaches it before the writer returns (:func:`show3d_kit.durable.replace_durably`,
the last step of every writer here).

Outputs never replace what the kit did not make (:mod:`show3d_kit.ownership`):
an existing file is overwritten only when it carries the kit's mark, a folder
replaced only when it is an output of the same command holding only the kit's
files. Temporaries are created with the mode an output needs (0666 for a file,
0777 for a folder), so the user's umask applies as to any file; the umask is
never read.

Temporaries are named ``.NAME.show3d-tmp.<pid>.<random><suffix>``: recognisably
the kit's, with the writer's pid. A SIGKILL cannot be caught, so every write of
``NAME`` first removes what a dead writer of ``NAME`` left
(:func:`remove_stale_temporaries`; ``package``'s unit of files uses the same names).

An :class:`OSError` while writing (permission, a read-only or full disk) leaves
nothing behind and becomes a :class:`~show3d_kit.errors.DiskError` naming the
target, not the temporary.
"""

from __future__ import annotations

import contextlib
import os
import re
import secrets
import shutil
from collections.abc import Collection, Iterator
from pathlib import Path
from typing import Any

from show3d_kit import strict_json
from show3d_kit.durable import fsync_folder, replace_durably
from show3d_kit.errors import KitError, disk_error, os_error_cause
from show3d_kit.ownership import (
    check_replaceable_folder,
    mark_file,
    refuse_foreign_file,
    write_marker,
)

TMP_TAG = ".show3d-tmp"
#: Of a folder replaced by :func:`atomic_dir`: the previous version, set aside during the swap.
OLD_SUFFIX = ".old"


def temp_name(target: Path, suffix: str = "") -> Path:
    """A new temporary's path beside ``target`` (module docstring: the pid is in the name)."""
    return target.parent / f".{target.name}{TMP_TAG}.{os.getpid()}.{secrets.token_hex(4)}{suffix}"


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` runs (this one included)."""
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _stale(target: Path) -> list[Path]:
    pattern = re.compile(re.escape(f".{target.name}{TMP_TAG}.") + r"(\d+)\.[0-9a-f]{8}")
    found = []
    with contextlib.suppress(OSError):
        for entry in target.parent.iterdir():
            m = pattern.match(entry.name)
            if m and not pid_alive(int(m.group(1))):
                found.append(entry)
    return sorted(found)


def remove_stale_temporaries(target: str | Path) -> list[str]:
    """Remove the temporaries of ``target`` left by a writer that is no longer running
    (a SIGKILLed ``ensemble``, ``report``, ...); returns one note per removal.

    A folder's previous version set aside by a writer killed between its two renames
    (the target then missing) is put back rather than removed.
    """
    target = Path(target)
    notes = []
    for entry in _stale(target):
        try:
            if entry.is_dir() and not entry.is_symlink():
                if entry.name.endswith(OLD_SUFFIX) and not os.path.lexists(target):
                    os.replace(entry, target)
                    fsync_folder(target.parent)
                    notes.append(
                        f"restored {target} from {entry} (an interrupted run set it aside)"
                    )
                    continue
                shutil.rmtree(entry)
            else:
                entry.unlink(missing_ok=True)
        except OSError:  # a disk that no longer takes writes: the writer will say so itself
            continue
        notes.append(f"removed {entry} (temporary of an interrupted run)")
    return notes


def _make_parent(target: Path) -> None:
    parent = target.parent
    if parent.exists() and not parent.is_dir():
        raise KitError(f"{parent} is not a folder", path=target)
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise KitError(
            f"cannot create the folder {parent} ({os_error_cause(err)})", path=target
        ) from None


def _temp_beside(target: Path, suffix: str, *, folder: bool) -> tuple[Path, int]:
    """A new temporary beside ``target`` and the mode the umask gave it."""
    for _ in range(100):
        tmp = temp_name(target, suffix)
        try:
            if folder:
                os.mkdir(tmp, 0o777)
                return tmp, os.stat(tmp).st_mode & 0o7777
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except FileExistsError:
            continue
        except OSError as err:
            raise KitError(
                f"cannot write in {target.parent} ({os_error_cause(err)})", path=target
            ) from None
        try:
            return tmp, os.fstat(fd).st_mode & 0o7777
        finally:
            os.close(fd)
    raise KitError(f"cannot make a temporary name in {target.parent}", path=target)


@contextlib.contextmanager
def atomic_path(target: str | Path, *, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``target``; rename it onto ``target`` on success.

    The temporary keeps the target's suffix (libraries such as numpy and
    pyarrow look at it). On any exception the temporary is removed. A target
    that is a folder, a symbolic link or a file the kit did not write is
    refused before anything is written.
    """
    target = Path(target)
    refuse_foreign_file(target)
    _make_parent(target)
    remove_stale_temporaries(target)
    tmp, mode = _temp_beside(
        target,
        suffix if suffix is not None else "".join(target.suffixes) + ".tmp",
        folder=False,
    )
    try:
        yield tmp
        refuse_foreign_file(target)  # a file that appeared meanwhile
        os.chmod(tmp, mode)  # a writer that made the file anew gave it its own mode
        mark_file(tmp)
        replace_durably(tmp, target)
    except BaseException as err:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        if isinstance(err, OSError):
            raise disk_error(err, target, tmp) from None
        raise


def _all_files(folder: Path) -> list[str]:
    return [
        (Path(d) / f).relative_to(folder).as_posix()
        for d, _, files in os.walk(folder)
        for f in files
    ]


@contextlib.contextmanager
def atomic_dir(
    target: str | Path, *, command: str = "", accept: Collection[str] = ()
) -> Iterator[Path]:
    """Yield a temporary folder beside ``target``; move it onto ``target`` on success.

    The folder gets the kit's marker naming ``command`` and listing its files.
    An existing ``target`` is replaced only when it is empty or an output of
    ``command`` (or of one in ``accept``; of any command when ``command`` is
    "") that holds nothing but the kit's files; anything else is refused
    before anything is written.
    """
    target = Path(target)
    remove_stale_temporaries(target)
    check_replaceable_folder(target, command, accept)
    _make_parent(target)
    tmp, mode = _temp_beside(target, ".tmp", folder=True)
    old: Path | None = None
    try:
        yield tmp
        write_marker(tmp, command, _all_files(tmp))
        os.chmod(tmp, mode)
        check_replaceable_folder(target, command, accept)
        if target.exists():
            old = temp_name(target, OLD_SUFFIX)
            os.replace(target, old)
        try:
            replace_durably(tmp, target)  # every file of tmp on the disk first
        except BaseException:
            if old is not None:
                os.replace(old, target)
                old = None
            raise
    except BaseException as err:
        shutil.rmtree(tmp, ignore_errors=True)
        if isinstance(err, OSError):
            raise disk_error(err, target, tmp) from None
        raise
    finally:
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)


def write_text_atomic(target: str | Path, text: str) -> None:
    """Write ``text`` to ``target`` atomically (UTF-8)."""
    with atomic_path(target) as tmp:
        tmp.write_text(text, encoding="utf-8")


def write_json(
    path: str | Path,
    doc: Any,
    *,
    indent: int | None = 2,
    sort_keys: bool = False,
    default: Any = None,
) -> None:
    """Write ``doc`` as strict JSON (:func:`show3d_kit.strict_json.dumps`: never a bare NaN or
    Infinity) and a newline, atomically."""
    try:
        text = strict_json.dumps(doc, indent=indent, sort_keys=sort_keys, default=default)
    except KitError as err:
        raise KitError(str(err), path=path) from None
    write_text_atomic(path, text + "\n")
