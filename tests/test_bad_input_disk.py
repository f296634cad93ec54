"""The disk says no (issue 20): a folder that cannot be written and a full disk are one line
naming the path and the cause, exit 2, no traceback and nothing left behind, for every
command (one error boundary, ``cli/main.py``), here package, evaluate --json and labels.

We run as root, for whom permission bits stop nothing: the read-only folder is made
immutable (``chattr +i``), else a read-only tmpfs is mounted; the full disk is a 2 MB
tmpfs filled up. A case is skipped, with the reason, where neither can be made.
"""

from __future__ import annotations

import contextlib
import errno
import shutil
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest

from show3d_kit.errors import DiskError, disk_error
from tests.bad_input_fixture import assert_one_error, build_kit, invoke


@pytest.fixture(scope="module")
def kit(tmp_path_factory) -> dict[str, Path]:
    return build_kit(tmp_path_factory.mktemp("disk"))


def _run_quiet(*args: str) -> bool:
    return subprocess.run(list(args), capture_output=True).returncode == 0


@contextlib.contextmanager
def _read_only_folder(base: Path, how: str) -> Iterator[Path]:
    """An immutable folder (``chattr +i``) or a read-only file system (a tmpfs mounted ro)."""
    folder = base / "ro"
    folder.mkdir()
    if how == "immutable":
        if not (shutil.which("chattr") and _run_quiet("chattr", "+i", str(folder))):
            pytest.skip("chattr +i is not permitted here (or the file system has no such flag)")
        try:
            yield folder
        finally:
            _run_quiet("chattr", "-i", str(folder))
        return
    if not _run_quiet("mount", "-t", "tmpfs", "-o", "ro,size=1m", "tmpfs", str(folder)):
        pytest.skip("mounting a read-only tmpfs is not permitted here")
    try:
        yield folder
    finally:
        _run_quiet("umount", str(folder))


@contextlib.contextmanager
def _full_disk(base: Path) -> Iterator[Path]:
    folder = base / "full"
    folder.mkdir()
    if not _run_quiet("mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(folder)):
        pytest.skip("mounting a 2 MB tmpfs is not permitted here")
    try:
        (folder / "out").mkdir()
        with open(folder / "filler", "wb", buffering=0) as fh:  # every block taken
            with contextlib.suppress(OSError):
                while True:
                    fh.write(b"\0" * 4096)
        yield folder / "out"
    finally:
        _run_quiet("umount", str(folder))


CASES = {
    "package": lambda kit, out: [
        "package",
        kit["files"] / "plain.npz",
        "--manifest",
        kit["files"] / "test_manifest.jsonl",
        "--out",
        out / "a.zip",
    ],
    "evaluate --json": lambda kit, out: [
        "evaluate",
        kit["files"] / "predictions.jsonl",
        "--labels",
        kit["raw"],
        "--by",
        "none",
        "--json",
        out / "metrics.json",
    ],
    "labels": lambda kit, out: ["labels", kit["raw"], "--out", out / "labels.jsonl"],
}


def _check(result, out: Path, target: str, causes: tuple[str, ...]) -> None:
    line = assert_one_error(result, str(out / target))  # the path given, not a temporary
    assert any(c in line for c in causes), line
    assert list(out.iterdir()) == [], sorted(p.name for p in out.iterdir())


TARGETS = {"package": "a.zip", "evaluate --json": "metrics.json", "labels": "labels.jsonl"}


@pytest.mark.parametrize("how", ["immutable", "read-only-mount"])
@pytest.mark.parametrize("command", list(CASES))
def test_read_only_folder(kit, tmp_path: Path, command: str, how: str) -> None:
    with _read_only_folder(tmp_path, how) as out:
        result = invoke(CASES[command](kit, out))
        _check(result, out, TARGETS[command], ("not permitted", "read-only", "permission denied"))


@pytest.mark.parametrize("command", list(CASES))
def test_full_disk(kit, tmp_path: Path, command: str) -> None:
    with _full_disk(tmp_path) as out:
        result = invoke(CASES[command](kit, out))
        _check(result, out, TARGETS[command], ("no space left on the device",))


def test_an_os_error_anywhere_is_one_line_at_the_boundary(kit, tmp_path: Path) -> None:
    """An OSError no writer translated (here: reading a folder as a file) reaches the CLI's
    boundary and is one line naming the path and the cause."""
    folder = tmp_path / "looks_like.parquet"
    folder.mkdir()
    result = invoke(["labels", folder, "--out", tmp_path / "labels.jsonl"])
    assert_one_error(result, str(folder))


def test_disk_error_names_the_target_not_the_temporary(tmp_path: Path) -> None:
    target, tmp = tmp_path / "a.json", tmp_path / ".a.json.show3d-tmp.1.abcdef01.tmp"
    err = OSError(errno.ENOSPC, "No space left on device", str(tmp))
    assert str(disk_error(err, target, tmp)) == f"{target}: no space left on the device"
    inner = OSError(errno.EROFS, "Read-only file system", str(tmp / "overlays" / "x.png"))
    assert str(disk_error(inner, target, tmp)) == (
        f"{target / 'overlays' / 'x.png'}: read-only file system"
    )
    other = OSError(errno.EACCES, "Permission denied", "/elsewhere/input.parquet")
    assert str(DiskError(other)) == "/elsewhere/input.parquet: permission denied"
