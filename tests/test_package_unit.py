"""package writes its zip and report as one unit: real signals on a subprocess, and what a SIGKILL leaves."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

import show3d_kit.submission.file_unit as file_unit
from show3d_kit.errors import DiskError
from show3d_kit.submission.package import package
from tests.test_submission import _preds, _small_manifest

REPO = Path(__file__).resolve().parents[1]

# The child gets Python's own SIGINT handler whatever it inherited: a shell starts background
# jobs with SIGINT ignored, and the tests stand for a Ctrl-C at a terminal.
_DRIVER = """
import signal, sys, time
signal.signal(signal.SIGINT, signal.default_int_handler)
import show3d_kit.submission.file_unit as u
def pause(*args):
    print("READY", flush=True)
    time.sleep(120)
setattr(u, sys.argv[1], pause)
from show3d_kit.cli.main import cli
sys.argv = ["show3d-kit", "package", *sys.argv[2:]]
cli()
"""


def _setup(tmp_path: Path) -> tuple[Path, Path, Path]:
    manifest = tmp_path / "test.jsonl"
    ids = _small_manifest(manifest)
    _preds(tmp_path / "p.npz", ids)
    return tmp_path / "p.npz", manifest, tmp_path / "subs" / "a.zip"


#: How long a signalled child may take to clean up and exit: generous, because on a loaded
#: 2-core machine an exit took over 60 s (CI of 15 December); a child whose handler fails
#: sleeps 120 s and then writes its unit, which the assertions catch.
EXIT_WAIT_S = 300


def _start(seam: str, pred: Path, manifest: Path, out: Path, *extra: str) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    args = [str(pred), "--manifest", str(manifest), "--out", str(out), *extra]
    proc = subprocess.Popen(
        [sys.executable, "-c", _DRIVER, seam, *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=env,
        text=True,
    )
    line = proc.stdout.readline()
    assert line.strip() == "READY", (line, proc.stderr.read() if proc.poll() is not None else "")
    return proc


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_signal_before_commit_leaves_nothing(tmp_path: Path, sig: int) -> None:
    pred, manifest, out = _setup(tmp_path)
    proc = _start("_after_temps_written", pred, manifest, out)
    assert any(file_unit.TMP_TAG in n for n in _leftovers(out.parent))  # the temporaries exist now
    proc.send_signal(sig)
    proc.wait(timeout=EXIT_WAIT_S)
    assert proc.returncode != 0
    assert "Traceback" not in proc.stderr.read()
    assert _leftovers(out.parent) == []
    assert not out.exists() and not out.with_suffix(".json").exists()


def test_sigint_keeps_the_earlier_unit(tmp_path: Path) -> None:
    pred, manifest, out = _setup(tmp_path)
    package(pred, manifest, out)
    before = (out.read_bytes(), out.with_suffix(".json").read_bytes())
    # other numbers: a child that ignored the signal would replace the unit with another one
    _preds(pred, [json.loads(s)["sample_id"] for s in open(manifest)], seed=7)
    proc = _start("_after_temps_written", pred, manifest, out, "--force")
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=EXIT_WAIT_S)
    assert _leftovers(out.parent) == []
    assert (out.read_bytes(), out.with_suffix(".json").read_bytes()) == before


def test_sigkill_leftovers_are_removed_by_the_next_run(tmp_path: Path) -> None:
    pred, manifest, out = _setup(tmp_path)
    proc = _start("_after_temps_written", pred, manifest, out)
    proc.kill()
    proc.wait(timeout=EXIT_WAIT_S)
    left = _leftovers(out.parent)
    assert len(left) == 2 and all(file_unit.TMP_TAG in n for n in left), left
    package(pred, manifest, out)
    assert _leftovers(out.parent) == []
    report = json.loads(out.with_suffix(".json").read_text())
    assert report["sha256"] == file_unit._sha256(out)


def test_sigkill_inside_the_commit_never_leaves_a_mixed_unit(tmp_path: Path) -> None:
    pred, manifest, out = _setup(tmp_path)
    package(pred, manifest, out)
    _preds(pred, [json.loads(s)["sample_id"] for s in open(manifest)], seed=7)  # other numbers
    proc = _start("_during_commit", pred, manifest, out, "--force")
    proc.kill()  # the zip is new, the report still the old one's
    proc.wait(timeout=EXIT_WAIT_S)
    old_report = json.loads(out.with_suffix(".json").read_text())
    assert old_report["sha256"] != file_unit._sha256(out)
    notes = file_unit.recover([out, out.with_suffix(".json")])
    assert len(notes) == 3  # the report's temporary, the new zip, the old report
    assert not out.exists() and not out.with_suffix(".json").exists()
    assert _leftovers(out.parent) == []
    package(pred, manifest, out)
    assert json.loads(out.with_suffix(".json").read_text())["sha256"] == file_unit._sha256(out)


def test_failure_before_commit_removes_temporaries(tmp_path: Path, monkeypatch) -> None:
    pred, manifest, out = _setup(tmp_path)

    def fail() -> None:
        raise OSError("disk full")

    monkeypatch.setattr(file_unit, "_after_temps_written", fail)
    with pytest.raises(DiskError, match=f"^{out}: disk full$"):  # one line, naming the zip
        package(pred, manifest, out)
    assert _leftovers(out.parent) == [] and not out.exists()


def test_live_writers_temporaries_are_left_alone(tmp_path: Path) -> None:
    out = tmp_path / "a.zip"
    mine = file_unit.temp_path(out)  # this process is alive
    mine.write_bytes(b"x")
    assert file_unit.recover([out, out.with_suffix(".json")]) == []
    assert mine.exists()


def test_outputs_follow_the_umask(tmp_path: Path) -> None:
    pred, manifest, out = _setup(tmp_path)
    old = os.umask(0o022)
    try:
        package(pred, manifest, out)
    finally:
        os.umask(old)
    assert out.stat().st_mode & 0o777 == 0o644
    assert out.with_suffix(".json").stat().st_mode & 0o777 == 0o644
