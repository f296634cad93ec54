"""Two writers of one store at once (issue 20): two ``extract`` runs into the same new store
both end well (the second waits for the recording the first is writing, then finds it done)
and the store is complete; shards still write side by side; a read-only disk is said to be
read-only, not full."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from show3d_kit.cli.main import cli
from show3d_kit.data import extract as E
from show3d_kit.data.frame_store import FrameStore
from show3d_kit.data.ingest import ingest
from tests import handmade_mirror as hm
from tests.test_frame_store import _assert_consistent

REPO = Path(__file__).resolve().parents[1]

#: An extract whose every view write takes SLOW_S longer (so that two runs overlap).
SLOW = """
import sys, time
from show3d_kit.data import extract as E
real_write = E.write_view
delay_s = float(sys.argv[1])
def write_view(*args):
    time.sleep(delay_s)
    return real_write(*args)
E.write_view = write_view
from show3d_kit.cli.main import cli
sys.argv = ["show3d-kit", "extract", *sys.argv[2:]]
cli()
"""
SLOW_S = 1.0


#: Holds a recording's lock for argv[4] seconds (as another extract writing it would).
HOLDER = """
import sys, time
from pathlib import Path
from show3d_kit.data.store_lock import locked, recording_slot
with locked(Path(sys.argv[1]), recording_slot(sys.argv[2], sys.argv[3])):
    print("LOCKED", flush=True)
    time.sleep(float(sys.argv[4]))
"""


@pytest.fixture(scope="module")
def mirror(tmp_path_factory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("mirror")
    info = hm.write(root)
    raw = root.parent / "raw.parquet"
    ingest(root, info["manifest"], raw, fps=10, progress=False)
    return root, raw


def _start(raw: Path, root: Path, store: Path, *extra: str) -> subprocess.Popen:
    args = ["--manifest", str(raw), "--out", str(store), "--root", str(root), "--max-side", "0"]
    return subprocess.Popen(
        [sys.executable, "-c", SLOW, str(SLOW_S), *args, *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env={**os.environ, "PYTHONPATH": str(REPO)},
        text=True,
    )


def test_two_extracts_into_one_new_store(mirror, tmp_path: Path) -> None:
    root, raw = mirror
    store = tmp_path / "store"
    procs = [_start(raw, root, store) for _ in range(2)]
    outs = [p.communicate(timeout=600) for p in procs]
    for p, (_out, err) in zip(procs, outs):
        assert p.returncode == 0, err
        assert "Traceback" not in err
    extracted = sorted(int(out.split("recordings extracted")[0].split()[-1]) for out, _ in outs)
    assert sum(extracted) == len(hm.SCENES), outs  # each recording written once, by one of them
    for scene in hm.SCENES:
        _assert_consistent(store, scene)
    assert not list(store.glob("*/.*.extract-*"))  # no temporary left by either
    again = E.extract(E.ExtractRequest(raw, store, root=root, max_side=0), progress=False)
    assert again["extracted"] == 0 and again["skipped"] == len(hm.SCENES)


def test_shards_write_side_by_side(mirror, tmp_path: Path) -> None:
    """Per-recording locks: a writer of one recording never waits for a writer of another
    (two shards of a cluster): here one recording's lock is held for a minute meanwhile."""
    root, raw = mirror
    store = tmp_path / "store"
    E.extract(E.ExtractRequest(raw, store, root=root, max_side=0), progress=False)
    first, second = sorted(hm.SCENES)
    for path in (store / hm.SUBJECT / second).glob("*.npy"):
        path.unlink()  # the second recording to be redone
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLDER, str(store), hm.SUBJECT, first, "60"],
        stdout=subprocess.PIPE,
        env={**os.environ, "PYTHONPATH": str(REPO)},
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "LOCKED"
        start = time.monotonic()
        counts = E.extract(E.ExtractRequest(raw, store, root=root, max_side=0), progress=False)
        assert time.monotonic() - start < 30  # it never waited for the held recording
    finally:
        holder.kill()
        holder.wait(timeout=60)
    assert counts["extracted"] == 1 and counts["skipped"] == 1
    _assert_consistent(store, second)


def test_a_waiting_writer_keeps_the_frames_the_first_one_added(mirror, tmp_path: Path) -> None:
    """The second writer re-reads a recording once it holds its lock: what the first one
    stored meanwhile is kept, never overwritten by a version planned before it."""
    root, raw = mirror
    store = tmp_path / "store"
    E.extract(E.ExtractRequest(raw, store, root=root, max_side=0), progress=False)
    scene = sorted(hm.SCENES)[0]
    frames = _assert_consistent(store, scene)
    job = E._Job(
        str(root), str(store), hm.SUBJECT, scene, (frames[0],), (hm.W, hm.H), FrameStore(store).meta
    )
    assert E._extract_recording(job) == 0  # already there: nothing rewritten
    assert _assert_consistent(store, scene) == frames


def test_a_second_writer_says_it_waits_and_then_finds_the_work_done(
    mirror, tmp_path: Path, caplog
) -> None:
    root, raw = mirror
    store = tmp_path / "store"
    E.extract(E.ExtractRequest(raw, store, root=root, max_side=0), progress=False)
    scene = sorted(hm.SCENES)[0]
    frames = _assert_consistent(store, scene)
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLDER, str(store), hm.SUBJECT, scene, "2"],
        stdout=subprocess.PIPE,
        env={**os.environ, "PYTHONPATH": str(REPO)},
        text=True,
    )
    assert holder.stdout.readline().strip() == "LOCKED"
    job = E._Job(
        str(root),
        str(store),
        hm.SUBJECT,
        scene,
        tuple(frames),
        (hm.W, hm.H),
        FrameStore(store).meta,
    )
    start = time.monotonic()
    with caplog.at_level("INFO", logger="show3d_kit"):
        assert E._extract_recording(job) == 0  # waited, then found it complete
    assert time.monotonic() - start > 0.5  # it did wait for the holder
    holder.wait(timeout=60)
    waited = [r.getMessage() for r in caplog.records if "waiting for it" in r.getMessage()]
    assert waited == [f"extract: {hm.SUBJECT}/{scene} is being written by another extract; "
                      "waiting for it"]  # fmt: skip


def test_extract_onto_a_read_only_disk_says_so(mirror, tmp_path: Path) -> None:
    root, raw = mirror
    ro = tmp_path / "ro"
    ro.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=1m", "tmpfs", str(ro)]).returncode:
        pytest.skip("mounting a read-only tmpfs is not permitted here")
    try:
        args = ["extract", "--manifest", str(raw), "--out", str(ro / "store"), "--root", str(root)]
        result = CliRunner().invoke(cli, args)
    finally:
        subprocess.run(["umount", str(ro)])
    assert result.exit_code == 2, result.output
    lines = [ln for ln in result.output.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1 and "read-only file system" in lines[0], result.output
    assert "will not fit" not in result.output
