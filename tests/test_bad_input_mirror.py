"""The bad-input sweep, mirrors: a damaged copy of the hand-written mirror is one `error:` line on
ingest; the mirror is read as the official starter kit's reader reads it (see test_bad_input.py)."""

from __future__ import annotations

import json
import os
import shutil
import struct
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from show3d_kit.data.official_mirror import read_calibration, read_hand_poses
from show3d_kit.errors import KitError
from tests import handmade_mirror as hm
from tests.bad_input_fixture import SCENE, assert_one_error, build_kit, invoke


@pytest.fixture(scope="module")
def kit(tmp_path_factory) -> dict[str, Path]:
    return build_kit(tmp_path_factory.mktemp("bad_mirror"))


def _ingest(mirror: Path, out: Path) -> list[object]:
    return ["ingest", "--root", mirror, "--manifest", mirror / "train_manifest.jsonl", "--out", out]


def _calibration(root: Path) -> Path:
    return root / "scenes" / hm.SUBJECT / SCENE / "camera_calibration" / "headset0.json"


def _hand_pose(root: Path) -> Path:
    return root / "hand_pose" / "v2" / "scenes" / hm.SUBJECT / SCENE / "hand_pose.json"


def _edit_json(path: Path, change: Callable[[dict], None]) -> None:
    doc = json.loads(path.read_text())
    change(doc)
    path.write_text(json.dumps(doc))


def _first_hand(doc: dict) -> dict:
    for entry in doc.values():
        for hand in entry["hand_poses"].values():
            if hand and hand.get("landmarks_3d_mm"):
                return hand
    raise AssertionError("no hand with landmarks")


def _transpose_landmarks(doc: dict) -> None:
    hand = _first_hand(doc)
    hand["landmarks_3d_mm"] = np.asarray(hand["landmarks_3d_mm"]).T.tolist()


def _set_calibration(key: str, text: str) -> Callable[[Path], None]:
    def damage(root: Path) -> None:
        path = _calibration(root)
        doc = json.loads(path.read_text())
        doc[key] = "@@"
        path.write_text(json.dumps(doc).replace('"@@"', text))

    return damage


def _glb_accessor(accessor: int, key: str, value: object) -> Callable[[Path], None]:
    """Damage the mug's GLB: accessor ``accessor`` (0 the indices, 1 the vertices) gets ``key``."""

    def damage(root: Path) -> None:
        path = root / "objects" / f"{hm.ALIAS}.glb"
        data = path.read_bytes()
        (js_len,) = struct.unpack_from("<I", data, 12)
        doc = json.loads(data[20 : 20 + js_len])
        doc["accessors"][accessor][key] = value
        js = json.dumps(doc).encode()
        js += b" " * (-len(js) % 4)
        rest = data[20 + js_len :]
        head = struct.pack("<4sII", b"glTF", 2, 20 + len(js) + len(rest))
        path.write_bytes(head + struct.pack("<II", len(js), 0x4E4F534A) + js + rest)

    return damage


def _synthesized_as_text(root: Path) -> None:
    def change(doc: dict) -> None:
        next(iter(doc["T_WorldFromCamera_by_index"].values()))["is_synthesized"] = "false"

    _edit_json(_calibration(root), change)


MIRROR_CASES: list[tuple[str, Callable[[Path], None], str]] = [
    (
        "synthesized-as-text",
        _synthesized_as_text,
        "is_synthesized is 'false', expected true or false",
    ),
    (
        "landmarks-3x21",
        lambda r: _edit_json(_hand_pose(r), _transpose_landmarks),
        "expected shape (21, 3), got (3, 21)",
    ),
    (
        "landmarks-20x3",
        lambda r: _edit_json(
            _hand_pose(r), lambda d: _first_hand(d).update(landmarks_3d_mm=[[0.0] * 3] * 20)
        ),
        "got (20, 3)",
    ),
    (
        "landmarks-strings",
        lambda r: _edit_json(
            _hand_pose(r), lambda d: _first_hand(d).update(landmarks_3d_mm=[["1"] * 3] * 21)
        ),
        "expected numbers",
    ),
    (
        "confidence-bool",
        lambda r: _edit_json(_hand_pose(r), lambda d: _first_hand(d).update(confidence=True)),
        "confidence is True",
    ),
    ("fx-nan", _set_calibration("fx", "NaN"), "fx is nan, expected a finite number > 0"),
    ("fx-zero", _set_calibration("fx", "0"), "fx is 0, expected a finite number > 0"),
    ("fy-negative", _set_calibration("fy", "-30.0"), "fy is -30.0, expected a finite number > 0"),
    ("fx-string", _set_calibration("fx", '"30"'), "fx is '30', expected a number"),
    ("fx-400-digits", _set_calibration("fx", "9" * 400), "fx is too large"),
    ("cx-infinite", _set_calibration("cx", "Infinity"), "cx is inf"),
    (
        "width-float",
        _set_calibration("ImageSizeX", "32.5"),
        "ImageSizeX is 32.5, expected a positive integer",
    ),
    (
        "calibration-5000-digits",
        _set_calibration("cy", "9" * 5000),
        "camera calibration is not valid JSON",
    ),
    (
        "calibration-not-utf8",
        lambda r: _calibration(r).write_bytes(b'{"fx": "\xe9"}'),
        "camera calibration is unreadable",
    ),
    (
        "frame-key-leading-zero",
        lambda r: _edit_json(_hand_pose(r), lambda d: d.update({"0006": d.pop("6")})),
        "frame key '0006' is not a frame index",
    ),
    (
        "glb-corrupt",
        lambda r: (r / "objects" / f"{hm.ALIAS}.glb").write_bytes(b"glTF\x02\0\0\0" + b"\xff" * 40),
        "mug.glb: corrupt GLB",
    ),
    # counts that lie (issue 20): -1 read as "the rest of the buffer", 0 crashed in cKDTree
    (
        "glb-count-negative",
        _glb_accessor(1, "count", -1),
        "mug.glb: corrupt GLB: accessor 1's count is -1",
    ),
    (
        "glb-count-zero",
        _glb_accessor(1, "count", 0),
        "mug.glb: corrupt GLB: accessor 1 holds no elements",
    ),
    (
        "glb-count-overrun",
        _glb_accessor(1, "count", 10**6),
        "mug.glb: corrupt GLB: accessor 1 (count 1000000) needs",
    ),
    (
        "glb-indices-zero",
        _glb_accessor(0, "count", 0),
        "mug.glb: corrupt GLB: accessor 0 holds no elements",
    ),
    ("glb-offset-negative", _glb_accessor(1, "byteOffset", -12), "accessor 1's byteOffset is -12"),
]


@pytest.mark.parametrize("case", MIRROR_CASES, ids=[c[0] for c in MIRROR_CASES])
def test_bad_mirror_is_one_clear_line(kit, tmp_path: Path, case) -> None:
    _, damage, expected = case
    root = tmp_path / "m"
    shutil.copytree(kit["mirror"], root)
    damage(root)
    out = tmp_path / "raw.parquet"
    assert_one_error(invoke(_ingest(root, out)), expected)
    assert not out.exists() and not list(tmp_path.glob(".raw.parquet*"))


def test_empty_landmarks_read_as_the_official_reader_reads_them(kit, tmp_path: Path) -> None:
    """``landmarks_3d_mm: []`` is no landmarks there (size 0: the hand is not valid): no target."""
    root = tmp_path / "m"
    shutil.copytree(kit["mirror"], root)
    _edit_json(_hand_pose(root), lambda d: _first_hand(d).update(landmarks_3d_mm=[]))
    poses = read_hand_poses(_hand_pose(root))
    empty = [p for frame in poses.values() for p in frame.values() if p.landmarks_world_mm is None]
    reference = read_hand_poses(_hand_pose(kit["mirror"]))
    before = [
        p for frame in reference.values() for p in frame.values() if p.landmarks_world_mm is None
    ]
    assert len(empty) == len(before) + 1
    res = invoke(_ingest(root, tmp_path / "raw.parquet"))
    assert res.exit_code == 0, res.output


def test_calibration_reader_refuses_non_positive_focal_lengths(kit, tmp_path: Path) -> None:
    path = tmp_path / "c.json"
    doc = json.loads(_calibration(kit["mirror"]).read_text())
    path.write_text(json.dumps(doc))
    assert read_calibration(path).fx_px == doc["fx"]
    doc["fy"] = 0.0
    path.write_text(json.dumps(doc))
    with pytest.raises(KitError, match="fy is 0.0"):
        read_calibration(path)


def test_ingest_output_has_the_umask_mode(kit, tmp_path: Path) -> None:
    old = os.umask(0o022)
    try:
        res = invoke(_ingest(kit["mirror"], tmp_path / "raw.parquet"))
    finally:
        os.umask(old)
    assert res.exit_code == 0, res.output
    assert (tmp_path / "raw.parquet").stat().st_mode & 0o777 == 0o644


def test_ingest_never_overwrites_a_users_file(kit, tmp_path: Path) -> None:
    mine = tmp_path / "raw.parquet"
    mine.write_text("my own table")
    assert_one_error(invoke(_ingest(kit["mirror"], mine)), "not written by show3d-kit")
    assert mine.read_text() == "my own table"
    again = tmp_path / "kit.parquet"
    assert invoke(_ingest(kit["mirror"], again)).exit_code == 0
    assert invoke(_ingest(kit["mirror"], again)).exit_code == 0  # its own output is replaced
