"""Outputs survive a power cut (issue 26): every writer puts its data on the disk (fsync of the
file, or of every file of a folder), then renames it into place, then fsyncs the folder that
holds the new name (show3d_kit/durable.py).

The order is read off the calls themselves: ``os.fsync`` and ``os.replace`` are wrapped to
record what each one saw (the path behind the descriptor and, for a file, its bytes then).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from show3d_kit import durable
from show3d_kit.atomic import atomic_dir, write_json
from show3d_kit.ownership import MARKER, claim_folder
from show3d_kit.submission.file_unit import pending_path, write_unit

Event = tuple[str, str, bytes | None]


@pytest.fixture
def events(monkeypatch: pytest.MonkeyPatch) -> list[Event]:
    """``("fsync", path, bytes or None for a folder)`` and ``("replace", src, dst)`` in call order."""
    seen: list[Event] = []
    real_fsync, real_replace = os.fsync, os.replace

    def fsync(fd: int) -> None:
        path = os.readlink(f"/proc/self/fd/{fd}")
        seen.append(("fsync", path, None if os.path.isdir(path) else Path(path).read_bytes()))
        real_fsync(fd)

    def replace(src: str | os.PathLike, dst: str | os.PathLike) -> None:
        seen.append(("replace", os.fspath(src), os.fspath(dst).encode()))
        real_replace(src, dst)

    monkeypatch.setattr(os, "fsync", fsync)
    monkeypatch.setattr(os, "replace", replace)
    return seen


def _renames(events: list[Event]) -> list[tuple[int, str, str]]:
    return [(i, e[1], e[2].decode()) for i, e in enumerate(events) if e[0] == "replace"]  # type: ignore[union-attr]


def _synced(events: list[Event], path: str, before: int) -> list[bytes | None]:
    """What each fsync of ``path`` among the first ``before`` events saw."""
    return [e[2] for e in events[:before] if e[0] == "fsync" and e[1] == path]


def test_a_file_is_written_synced_renamed_and_its_folder_synced(
    tmp_path: Path, events: list[Event]
) -> None:
    target = tmp_path / "out" / "metrics.json"
    write_json(target, {"ade_mm": 12.5})
    final = target.read_bytes()
    assert final == b'{\n  "ade_mm": 12.5\n}\n'
    ((i, tmp, dst),) = _renames(events)
    assert dst == str(target) and Path(tmp).parent == target.parent
    # Exactly: the temporary's complete data on the disk, the rename, the folder.
    assert events == [
        ("fsync", tmp, final),
        ("replace", tmp, str(target).encode()),
        ("fsync", str(target.parent), None),
    ]
    assert i == 1


def test_a_folder_has_every_file_on_the_disk_before_it_is_renamed(
    tmp_path: Path, events: list[Event]
) -> None:
    target = tmp_path / "report"
    with atomic_dir(target, command="report") as tmp:
        (tmp / "sub").mkdir()
        (tmp / "a.txt").write_text("a")
        (tmp / "sub" / "b.npy").write_bytes(np.arange(3).tobytes())
    renames = _renames(events)
    (i, src, dst) = renames[-1]
    assert dst == str(target)
    for rel in ("a.txt", "sub/b.npy", MARKER):
        assert _synced(events, os.path.join(src, rel), i) == [(target / rel).read_bytes()], rel
    for folder in (os.path.join(src, "sub"), src):  # the folder itself too (once per marker)
        assert None in _synced(events, folder, i), folder
    assert events[i + 1 :] == [("fsync", str(tmp_path), None)]


def test_replacing_a_folder_syncs_the_parent_after_both_renames(
    tmp_path: Path, events: list[Event]
) -> None:
    target = tmp_path / "report"
    for text in ("old", "new"):
        with atomic_dir(target, command="report") as tmp:
            (tmp / "a.txt").write_text(text)
    assert (target / "a.txt").read_text() == "new"
    renames = _renames(events)
    aside, swap_in = renames[-2], renames[-1]
    assert aside[1] == str(target) and swap_in[2] == str(target)
    assert events[swap_in[0] + 1 :] == [("fsync", str(tmp_path), None)]


def test_packages_unit_syncs_its_marker_and_files_before_renaming(
    tmp_path: Path, events: list[Event]
) -> None:
    zip_path, report = tmp_path / "sub.zip", tmp_path / "sub.json"
    write_unit({zip_path: b"zip bytes", report: b"{}\n"})
    renames = _renames(events)
    assert [dst for _i, _src, dst in renames] == [str(zip_path), str(report)]
    first = renames[0][0]
    marker = str(pending_path(zip_path))
    assert len(_synced(events, marker, first)) == 1  # the pending record, before any rename
    for i, src, dst in renames:
        assert _synced(events, src, i)[-1] == Path(dst).read_bytes()
        assert events[i + 1] == ("fsync", str(tmp_path), None)


def test_a_folders_marker_is_synced_and_renamed_into_place(
    tmp_path: Path, events: list[Event]
) -> None:
    folder = claim_folder(tmp_path / "run", "train")
    ((i, src, dst),) = _renames(events)
    assert dst == str(folder / MARKER)
    assert _synced(events, src, i) == [(folder / MARKER).read_bytes()]
    assert events[i + 1 :] == [("fsync", str(folder), None)]


@pytest.mark.train
def test_a_recording_of_the_frame_store_is_synced_before_its_swap(
    tmp_path: Path, events: list[Event]
) -> None:
    from show3d_kit.data.extract import _swap_in

    target = tmp_path / "SUB" / "scene"
    for text in ("old", "new"):
        new = tmp_path / "SUB" / f".scene.{text}.tmp"
        new.mkdir(parents=True)
        (new / "headset0.bin").write_text(text)
        _swap_in(new, target)
    assert (target / "headset0.bin").read_text() == "new"
    (i, src, dst) = _renames(events)[-1]
    assert dst == str(target)
    assert _synced(events, os.path.join(src, "headset0.bin"), i) == [b"new"]
    assert events[i + 1 :] == [("fsync", str(target.parent), None)]


def test_a_file_system_that_cannot_sync_folders_still_renames(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """EINVAL from fsync of a folder (some network and FUSE file systems): the rename stands."""
    real_fsync = os.fsync

    def fsync(fd: int) -> None:
        if os.path.isdir(os.readlink(f"/proc/self/fd/{fd}")):
            raise OSError(22, "Invalid argument")
        real_fsync(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    src, dst = tmp_path / "a.tmp", tmp_path / "a"
    src.write_text("x")
    durable.replace_durably(src, dst)
    assert dst.read_text() == "x" and not src.exists()
