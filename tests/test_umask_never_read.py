"""Outputs get the umask's mode without the kit reading the umask (issue 19): reading it means
setting it and setting it back, which races with any other thread creating a file. Files and
folders are created with the mode they need and the umask applies, as for any program."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from show3d_kit.atomic import atomic_dir, write_text_atomic
from show3d_kit.data import extract as E
from show3d_kit.submission.file_unit import write_unit


@pytest.fixture
def umask_027(monkeypatch):
    old = os.umask(0o027)

    def refuse(_mask: int) -> int:
        raise AssertionError("the kit set the process umask")

    monkeypatch.setattr(os, "umask", refuse)
    yield
    monkeypatch.undo()
    os.umask(old)


def test_writers_apply_the_umask_without_setting_it(tmp_path: Path, umask_027) -> None:
    write_text_atomic(tmp_path / "a.json", "{}")
    with atomic_dir(tmp_path / "report", command="report") as tmp:
        (tmp / "index.html").write_text("x")
    write_unit({tmp_path / "s.zip": b"zip", tmp_path / "s.json": b"{}"})
    recording = E._new_folder(tmp_path, "scene", E.TMP_SUFFIX)
    assert (tmp_path / "a.json").stat().st_mode & 0o777 == 0o640
    assert (tmp_path / "s.zip").stat().st_mode & 0o777 == 0o640
    assert (tmp_path / "report").stat().st_mode & 0o777 == 0o750
    assert recording.stat().st_mode & 0o777 == 0o750
