"""Reader, label rule and ingest on a mirror the kit did not write (tests/handmade_mirror.py)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from show3d_kit.data import label_rule as L
from show3d_kit.data.ingest import ingest
from show3d_kit.data.official_mirror import read_calibration, read_hand_poses, read_object_poses
from show3d_kit.data.schema import read_manifest, stack_column
from tests import handmade_mirror as hm
from tests.shared_paths import OFFICIAL as SHARED


@pytest.fixture(scope="module")
def mirror(tmp_path_factory) -> tuple[Path, dict]:
    root = tmp_path_factory.mktemp("mirror")
    info = hm.write(root)
    return root, info


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "show3d_kit.cli.main", *args], capture_output=True, text=True
    )


@pytest.mark.parametrize("view_rule", ["headset0", "both"])
@pytest.mark.parametrize("fps", [10, 5])
def test_ingest_gives_the_official_labels(mirror, tmp_path, view_rule, fps):
    root, info = mirror
    out = tmp_path / "raw.parquet"
    summary = ingest(root, info["manifest"], out, fps=fps, view_rule=view_rule, progress=False)
    df = read_manifest(out, "raw")
    expected = hm.official_labels(root, info["vertices_mm"], fps, view_rule)
    assert list(df["sample_id"]) == list(expected)  # same frames, same order
    assert summary.frames == len(expected)
    for hand, key in (("left", "left_to_object"), ("right", "right_to_object")):
        got, present = stack_column(df, f"{hand}_to_object_mm")
        for i, sid in enumerate(df["sample_id"]):
            want = expected[sid][key]
            assert present[i] == (want is not None), (sid, hand)
            if want is not None:
                np.testing.assert_allclose(got[i], want, atol=1e-6, rtol=0)
    # The awkward cases were really exercised.
    ids = dict(zip(df["sample_id"], range(len(df))))
    s0 = hm.SCENES[0]
    assert (
        df["left_to_object_mm"].iloc[ids[f"{hm.SUBJECT}/{s0}:000000"]] is None
    )  # confidence exactly 0.5
    assert (
        df["left_to_object_mm"].iloc[ids[f"{hm.SUBJECT}/{s0}:000012"]] is None
    )  # headset0 synthesized
    assert (
        df["right_to_object_mm"].iloc[ids[f"{hm.SUBJECT}/{s0}:000024"]] is None
    )  # object confidence 0.5
    if fps == 10:
        row6 = df.iloc[ids[f"{hm.SUBJECT}/{s0}:000006"]]
        assert (
            row6["left_to_object_mm"] is None and row6["left_landmarks_world_mm"] is None
        )  # null landmarks
        assert (
            pd.isna(row6["right_confidence"]) and row6["right_to_object_mm"] is None
        )  # absent key
        row30 = df.iloc[ids[f"{hm.SUBJECT}/{s0}:000030"]]
        assert pd.isna(row30["object_confidence"]) and row30["object_R_world_from_object"] is None
        assert row30["left_to_object_mm"] is None  # no object pose: no target
        r18 = df.iloc[ids[f"{hm.SUBJECT}/{s0}:000018"]]
        assert (r18["left_to_object_mm"] is None) == (view_rule == "both")  # headset1 synthesized


def test_t_as_3x1_reads_like_3(mirror):
    root, _ = mirror
    p = root / "object_pose/v1/scenes" / hm.SUBJECT / hm.SCENES[1] / "object_pose.json"
    assert isinstance(json.loads(p.read_text())["0"]["t"][0], list)
    poses = read_object_poses(p)
    assert poses[0].t_world_mm.shape == (3,)


def test_indexed_rule_equals_brute_force_bitwise():
    rng = np.random.default_rng(3)
    V = rng.normal(size=(2000, 3)) * 50
    V[7] = V[3]  # an exact tie: argmin keeps the lower index
    R = np.stack([hm.random_rotation(rng) for _ in range(40)])
    R[5] *= 1.3  # not a rotation: still exact
    R[6] = np.diag([1.0, 1.0, 0.0])  # singular: falls back
    t = rng.normal(size=(40, 3)) * 100
    J = rng.normal(size=(40, 21, 3)) * 80 + t[:, None]
    J[0, 0] = L.pose_vertices(V[3:4], R[0], t[0])[0]  # a joint on the tied vertex
    J[1, 2] = np.nan
    fast = L.fields_indexed(L.MeshIndex(V), R, t, J)
    slow = np.stack([L.fields_brute_force(V, R[i], t[i], J[i]) for i in range(40)])
    assert np.array_equal(np.isnan(fast), np.isnan(slow))
    assert np.array_equal(np.nan_to_num(fast), np.nan_to_num(slow))


def test_official_meshes_read():
    if not SHARED.is_dir():
        pytest.skip("../shared not present")
    from show3d_kit.data.glb import read_glb

    sizes = {
        p.stem: read_glb(p).vertices_mm.shape[0] for p in sorted((SHARED / "objects").glob("*.glb"))
    }
    assert len(sizes) == 21
    assert (
        min(sizes.values()) == 887 and max(sizes.values()) == 10484
    )  # FORMAT.md: 887 to 10,484 vertices


def test_official_manifests_read():
    if not SHARED.is_dir():
        pytest.skip("../shared not present")
    from show3d_kit.data.official_manifests import read_official_manifest

    train = read_official_manifest(SHARED / "train_manifest_202607.jsonl")
    test = read_official_manifest(SHARED / "test_manifest_5fps_202607.jsonl")
    assert len(train.recordings) == 468 and train.frames is None
    assert len(test.frames) == 20042 and len(test.recordings) == 139
    assert {r.subject_id for r in test.recordings} == {"BBL925", "KHE522", "SHE109"}


def test_calibration_and_hand_pose_readers(mirror):
    root, _ = mirror
    sdir = root / "scenes" / hm.SUBJECT / hm.SCENES[0]
    c = read_calibration(sdir / "camera_calibration" / "headset0.json")
    assert (c.width_px, c.height_px) == (hm.W, hm.H) and c.frames[12].is_synthesized
    hands = read_hand_poses(
        root / "hand_pose/v2/scenes" / hm.SUBJECT / hm.SCENES[0] / "hand_pose.json"
    )
    assert "right" not in hands[6] and hands[6]["left"].landmarks_world_mm is None


def _copy_mirror(src: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(src, dst)
    return dst


@pytest.mark.parametrize(
    "damage, expect",
    [
        (
            lambda r: (r / "scenes" / hm.SUBJECT / hm.SCENES[0] / "headset1.mp4").unlink(),
            "headset1.mp4: video not found",
        ),
        (
            lambda r: (
                r / "scenes" / hm.SUBJECT / hm.SCENES[0] / "camera_calibration" / "headset0.json"
            ).write_text("{oops"),
            "headset0.json: camera calibration is not valid JSON",
        ),
        (
            lambda r: (r / "objects" / "mug.glb").write_bytes(b"glTF\x02\0\0\0garbage"),
            "mug.glb: corrupt GLB",
        ),
        (
            lambda r: (r / "train_manifest.jsonl").write_text(
                '{"object_alias": "mug", "scene_id": "mug_absent_0000", "subject_id": "TST001"}\n'
            ),
            "recording 1: scene TST001/mug_absent_0000 of the manifest is not in the mirror",
        ),
    ],
)
def test_bad_mirror_gives_one_clear_line(mirror, tmp_path, damage, expect):
    root = _copy_mirror(mirror[0], tmp_path / "m")
    damage(root)
    out = tmp_path / "raw.parquet"
    res = run_cli(
        "ingest",
        "--root",
        str(root),
        "--manifest",
        str(root / "train_manifest.jsonl"),
        "--out",
        str(out),
    )
    assert res.returncode == 2
    assert "Traceback" not in res.stderr
    lines = [line for line in res.stderr.splitlines() if line.startswith("error:")]
    assert len(lines) == 1 and expect in lines[0], res.stderr
    assert not out.exists() and not list(tmp_path.glob(".raw.parquet*"))


def test_extract_decodes_the_needed_frames(mirror, tmp_path):
    from show3d_kit.data.extract import ExtractRequest, extract
    from show3d_kit.data.frame_store import FrameStore

    root, info = mirror
    raw = tmp_path / "raw.parquet"
    ingest(root, info["manifest"], raw, fps=10, progress=False)
    store = tmp_path / "store"
    counts = extract(ExtractRequest(raw, store, stride=6, max_side=0), progress=False)
    assert counts["extracted"] == 2
    fs = FrameStore(store)
    assert fs.size_px == (hm.W, hm.H)
    # frame f of headset0 was drawn with intensity (7 f) mod 256; mp4v is lossy: a few levels.
    for f in (0, 6, 30):
        img = fs.get(hm.SUBJECT, hm.SCENES[0], "headset0", f)
        assert abs(float(img.mean()) - (f * 7) % 256) < 6
    win = fs.window(hm.SUBJECT, hm.SCENES[0], 0, 7, 6)
    assert win.shape == (7, 2, hm.H, hm.W)
    # neighbours before frame 0 are clamped to frame 0
    assert np.array_equal(win[0], win[3])
    again = extract(ExtractRequest(raw, store, stride=6, max_side=0), progress=False)
    assert again["extracted"] == 0 and again["skipped"] == 2  # resumable


def test_extract_frame_past_the_end(mirror, tmp_path):
    root = _copy_mirror(mirror[0], tmp_path / "m")
    raw = tmp_path / "raw.parquet"
    ingest(root, root / "train_manifest.jsonl", raw, fps=10, progress=False)
    # a shorter video than its calibration claims
    import cv2

    v = root / "scenes" / hm.SUBJECT / hm.SCENES[0] / "headset0.mp4"
    vw = cv2.VideoWriter(str(v), cv2.VideoWriter_fourcc(*"mp4v"), 60, (hm.W, hm.H))
    for _ in range(10):
        vw.write(np.zeros((hm.H, hm.W, 3), np.uint8))
    vw.release()
    res = run_cli("extract", "--manifest", str(raw), "--out", str(tmp_path / "store"))
    assert (
        res.returncode == 2
        and "past the end of the video" in res.stderr
        and "headset0.mp4" in res.stderr
    )
    assert "Traceback" not in res.stderr
