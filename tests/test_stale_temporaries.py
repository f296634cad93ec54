"""What a SIGKILLed writer leaves is the kit's own and the next run removes it (issue 20):
every output goes through one mechanism (``atomic.remove_stale_temporaries``, the names
``.NAME.show3d-tmp.<pid>.<random>...``), ``package``'s unit, ``ensemble``'s ``.npz`` and
``report``'s folder alike; a live writer's temporaries and the user's files are left alone."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from click.testing import CliRunner

from show3d_kit.atomic import TMP_TAG, atomic_dir, remove_stale_temporaries, temp_name
from show3d_kit.cli.main import cli
from tests.test_submission import _preds

REPO = Path(__file__).resolve().parents[1]

#: A writer killed with SIGKILL while its temporary exists (nothing of Python's runs after it).
_KILLED_WRITER = """
import os, signal, sys
from pathlib import Path
from show3d_kit.atomic import atomic_dir, atomic_path
target = Path(sys.argv[2])
if sys.argv[1] == "file":
    with atomic_path(target, suffix=".tmp.npz") as tmp:
        tmp.write_bytes(b"x" * 100_000)
        os.kill(os.getpid(), signal.SIGKILL)
else:
    with atomic_dir(target, command="report") as tmp:
        (tmp / "index.html").write_text("half a report")
        os.kill(os.getpid(), signal.SIGKILL)
"""


def _kill_a_writer(kind: str, target: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.run(
        [sys.executable, "-c", _KILLED_WRITER, kind, str(target)], env=env, capture_output=True
    )
    assert proc.returncode == -9, proc.stderr


def _temporaries(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if TMP_TAG in p.name)


def test_a_killed_ensembles_temporary_is_removed_by_the_next_run(tmp_path: Path) -> None:
    ids = [f"BBL925/mug_drinking_0a1b:{12 * k:06d}" for k in range(4)]
    _preds(tmp_path / "a.npz", ids)
    _preds(tmp_path / "b.npz", ids, seed=1)
    out = tmp_path / "ens.npz"
    _kill_a_writer("file", out)
    assert len(_temporaries(tmp_path)) == 1  # what the kill left
    result = CliRunner().invoke(
        cli, ["ensemble", str(tmp_path / "a.npz"), str(tmp_path / "b.npz"), "--out", str(out)]
    )
    assert result.exit_code == 0, result.output
    assert _temporaries(tmp_path) == [] and out.is_file()


def test_a_killed_reports_folder_is_removed_by_the_next_run(tmp_path: Path) -> None:
    out = tmp_path / "report"
    _kill_a_writer("folder", out)
    assert len(_temporaries(tmp_path)) == 1 and not out.exists()
    with atomic_dir(out, command="report") as tmp:  # what make_report does
        (tmp / "index.html").write_text("a report")
    assert _temporaries(tmp_path) == []
    assert (out / "index.html").read_text() == "a report"


def test_a_folder_set_aside_by_a_killed_swap_is_put_back(tmp_path: Path) -> None:
    out = tmp_path / "report"
    with atomic_dir(out, command="report") as tmp:
        (tmp / "index.html").write_text("the previous report")
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True
    )
    pid = int(dead.stdout)
    aside = tmp_path / f".report{TMP_TAG}.{pid}.0123abcd.old"
    os.replace(out, aside)  # killed between its two renames: the old version aside, none in
    notes = remove_stale_temporaries(out)
    assert len(notes) == 1 and "restored" in notes[0]
    assert (out / "index.html").read_text() == "the previous report"


def test_live_writers_and_users_files_are_left_alone(tmp_path: Path) -> None:
    out = tmp_path / "ens.npz"
    live = temp_name(out, ".tmp.npz")  # this process's: alive
    live.write_bytes(b"x")
    users = tmp_path / f".ens.npz{TMP_TAG}.notes"  # no pid and random part: not the kit's naming
    users.write_text("mine")
    other = tmp_path / f".other.npz{TMP_TAG}.1.0123abcd.tmp"  # another target's
    other.write_text("x")
    assert remove_stale_temporaries(out) == []
    assert live.exists() and users.exists() and other.exists()
