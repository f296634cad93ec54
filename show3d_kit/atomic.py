"""Atomic outputs: write to a temporary sibling, then rename.

A failed or interrupted stage never leaves a half-written file behind: either
the complete new file is in place, or nothing (the old file, if any) is.

Outputs never replace what the kit did not make (:mod:`show3d_kit.ownership`):
an existing file is overwritten only when it carries the kit's mark, a folder
replaced only when it is an output of the same command holding only the kit's
files. Outputs get the mode the user's umask gives (``mkstemp`` makes 0600).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Collection, Iterator
from pathlib import Path

from show3d_kit.errors import KitError
from show3d_kit.ownership import (
    check_replaceable_folder,
    mark_file,
    refuse_foreign_file,
    write_marker,
)


def umask_mode(base: int = 0o666) -> int:
    """``base`` less the process's umask (0644 for files under umask 022)."""
    mask = os.umask(0)
    os.umask(mask)
    return base & ~mask


def _make_parent(target: Path) -> None:
    parent = target.parent
    if parent.exists() and not parent.is_dir():
        raise KitError(f"{parent} is not a folder", path=target)
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise KitError(f"cannot create the folder {parent} ({err.strerror})", path=target) from None


def _temp_beside(target: Path, suffix: str, *, folder: bool) -> Path:
    try:
        if folder:
            return Path(
                tempfile.mkdtemp(prefix=f".{target.name}.", suffix=suffix, dir=target.parent)
            )
        fd, name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=suffix, dir=target.parent)
    except OSError as err:
        raise KitError(f"cannot write in {target.parent} ({err.strerror})", path=target) from None
    os.close(fd)
    return Path(name)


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
    tmp = _temp_beside(
        target,
        suffix if suffix is not None else "".join(target.suffixes) + ".tmp",
        folder=False,
    )
    try:
        yield tmp
        refuse_foreign_file(target)  # a file that appeared meanwhile
        os.chmod(tmp, umask_mode())
        mark_file(tmp)
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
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
    check_replaceable_folder(target, command, accept)
    _make_parent(target)
    tmp = _temp_beside(target, ".tmp", folder=True)
    old: Path | None = None
    try:
        yield tmp
        write_marker(tmp, command, _all_files(tmp))
        os.chmod(tmp, umask_mode(0o777))
        check_replaceable_folder(target, command, accept)
        if target.exists():
            old = _temp_beside(target, ".old", folder=True)
            os.replace(target, old)
        try:
            os.replace(tmp, target)
        except BaseException:
            if old is not None:
                os.replace(old, target)
                old = None
            raise
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)


def write_text_atomic(target: str | Path, text: str) -> None:
    """Write ``text`` to ``target`` atomically (UTF-8)."""
    with atomic_path(target) as tmp:
        tmp.write_text(text, encoding="utf-8")
