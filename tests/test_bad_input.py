"""The bad-input sweep: anything a user can get wrong is one `error:` line and exit 2, never a traceback.

Each case is (command line, expected substring) run through the CLI in-process
on a tiny hand-written mirror (tests/handmade_mirror.py), its raw.parquet and
frame store. The mirror cases damage a copy of the mirror first.
"""

from __future__ import annotations

import json
import os
import shutil
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from show3d_kit.cli.main import cli
from show3d_kit.constants import HANDS, NUM_JOINTS, make_sample_id
from show3d_kit.data.mirror import read_calibration, read_hand_poses
from show3d_kit.errors import KitError
from show3d_kit.submission.jsonl import write_rows
from show3d_kit.submission.predfile import write_predictions
from tests import handmade_mirror as hm

SCENE = hm.SCENES[0]
TRAIN_CONFIG = Path(__file__).resolve().parent.parent / "pipelines" / "train" / "smoke.toml"


def invoke(args: list[object]):
    return CliRunner().invoke(cli, [str(a) for a in args])


def assert_one_error(result, expected: str) -> str:
    """Exit 2, exactly one `error:` line holding ``expected``, no traceback."""
    assert result.exit_code == 2, (result.exit_code, result.output, result.exception)
    assert result.exception is None or isinstance(result.exception, SystemExit), result.exception
    assert "Traceback" not in result.output
    lines = [ln for ln in result.output.splitlines() if ln.lower().startswith("error:")]
    assert len(lines) == 1, result.output
    assert expected in lines[0], (expected, lines[0])
    return lines[0]


def _corrupt_deflate(path: Path) -> None:
    """Overwrite bytes in the middle of the first member's deflate stream."""
    data = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as zf:
        info = zf.infolist()[0]
    start = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra)
    mid = start + info.compress_size // 2
    data[mid : mid + 64] = bytes(range(64))
    path.write_bytes(bytes(data))


@pytest.fixture(scope="module")
def kit(tmp_path_factory) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("bad_input")
    mirror = base / "mirror"
    hm.write(mirror)
    raw = base / "raw.parquet"
    res = invoke(
        ["ingest", "--root", mirror, "--manifest", mirror / "train_manifest.jsonl"]
        + ["--out", raw, "--fps", 10]
    )
    assert res.exit_code == 0, res.output
    store = base / "store"
    res = invoke(["extract", "--manifest", raw, "--out", store, "--max-side", 32])
    assert res.exit_code == 0, res.output
    files = base / "files"
    files.mkdir()
    (files / "latin1.toml").write_bytes("epochs = 1  # caf\xe9\n".encode("latin-1"))
    (files / "latin1.jsonl").write_bytes('{"sample_id": "caf\xe9"}\n'.encode("latin-1"))
    (files / "a_folder").mkdir()
    (files / "not_a_folder").write_text("x")
    torch.save({"hello": 1}, files / "no_content.pt")
    (files / "empty.pt").write_bytes(b"")
    ids = [make_sample_id(hm.SUBJECT, SCENE, f) for f in range(0, 60, 6)]
    fields = {h: np.ones((len(ids), NUM_JOINTS, 3)) * 5.0 for h in HANDS}
    masks = {h: np.ones(len(ids), dtype=bool) for h in HANDS}
    write_rows(files / "predictions.jsonl", ids, fields, masks)
    frames = [
        {"sample_id": i, "subject_id": hm.SUBJECT, "scene_id": SCENE, "frame_index": f}
        | {"object_alias": hm.ALIAS}
        for i, f in zip(ids, range(0, 60, 6))
    ]
    (files / "test_manifest.jsonl").write_text("".join(json.dumps(r) + "\n" for r in frames))
    with zipfile.ZipFile(files / "deflate.zip", "w", zipfile.ZIP_DEFLATED) as zf:
        zf.write(files / "predictions.jsonl", "predictions.jsonl")
    _corrupt_deflate(files / "deflate.zip")
    write_predictions(files / "plain.npz", ids, fields, masks, {"variant": "x"})
    with zipfile.ZipFile(files / "plain.npz") as src:
        members = {i.filename: src.read(i) for i in src.infolist()}
    with zipfile.ZipFile(files / "deflate.npz", "w", zipfile.ZIP_DEFLATED) as dst:
        for name in sorted(members, key=lambda n: -len(members[n])):
            dst.writestr(name, members[name])
    _corrupt_deflate(files / "deflate.npz")
    digits = "9" * 5000  # more digits than Python parses as an int (ValueError)
    row = {"sample_id": "x", "subject_id": hm.SUBJECT, "scene_id": SCENE, "object_alias": hm.ALIAS}
    (files / "huge_int.jsonl").write_text(json.dumps(row)[:-1] + f', "frame_index": {digits}}}\n')
    (files / "float_frame.jsonl").write_text(json.dumps({**row, "frame_index": 1.5}) + "\n")
    return {"mirror": mirror, "raw": raw, "store": store, "files": files, "base": base}


def _ingest(mirror: Path, out: Path, *extra: object) -> list[object]:
    return [
        "ingest",
        "--root",
        mirror,
        "--manifest",
        mirror / "train_manifest.jsonl",
        "--out",
        out,
        *extra,
    ]


def _train(k: dict[str, Path], *extra: object) -> list[object]:
    return ["train", "--variant", "dino_direct", "--config", TRAIN_CONFIG, "--train", k["raw"]] + [
        "--store",
        k["store"],
        "--out",
        k["base"] / "runs" / "r",
        *extra,
    ]


def _predict(k: dict[str, Path], *extra: object) -> list[object]:
    return ["predict", "--checkpoint", k["files"] / "no_content.pt", "--manifest", k["raw"]] + [
        "--store",
        k["store"],
        "--out",
        k["base"] / "p.npz",
        *extra,
    ]


# (id, args builder, expected substring of the error line)
CLI_CASES: list[tuple[str, Callable[[dict[str, Path]], list[object]], str]] = [
    ("fps-0", lambda k: _ingest(k["mirror"], k["base"] / "o.parquet", "--fps", "0"), "'--fps'"),
    (
        "fps-nan",
        lambda k: _ingest(k["mirror"], k["base"] / "o.parquet", "--fps", "nan"),
        "not a finite number",
    ),
    (
        "fps-inf",
        lambda k: _ingest(k["mirror"], k["base"] / "o.parquet", "--fps", "inf"),
        "not a finite number",
    ),
    (
        "fps-negative",
        lambda k: _ingest(k["mirror"], k["base"] / "o.parquet", "--fps", "-10"),
        "'--fps'",
    ),
    (
        "fps-7",
        lambda k: _ingest(k["mirror"], k["base"] / "o.parquet", "--fps", "7"),
        "does not divide",
    ),
    ("ingest-out-folder", lambda k: _ingest(k["mirror"], k["files"] / "a_folder"), "is a folder"),
    (
        "ingest-out-read-only",
        lambda k: _ingest(k["mirror"], Path("/sys/raw.parquet")),
        "cannot write in /sys",
    ),
    (
        "ingest-out-under-file",
        lambda k: _ingest(k["mirror"], k["files"] / "not_a_folder" / "o.parquet"),
        "is not a folder",
    ),
    (
        "ingest-out-is-manifest",
        lambda k: _ingest(k["mirror"], k["mirror"] / "train_manifest.jsonl"),
        "same file as the input --manifest",
    ),
    (
        "manifest-not-utf8",
        lambda k: [
            "ingest",
            "--root",
            k["mirror"],
            "--manifest",
            k["files"] / "latin1.jsonl",
            "--out",
            k["base"] / "o.parquet",
        ],
        "not UTF-8",
    ),
    (
        "manifest-huge-int",
        lambda k: [
            "ingest",
            "--root",
            k["mirror"],
            "--manifest",
            k["files"] / "huge_int.jsonl",
            "--out",
            k["base"] / "o.parquet",
        ],
        "line 1: not valid JSON",
    ),
    (
        "manifest-float-frame",
        lambda k: [
            "ingest",
            "--root",
            k["mirror"],
            "--manifest",
            k["files"] / "float_frame.jsonl",
            "--out",
            k["base"] / "o.parquet",
        ],
        "frame_index 1.5",
    ),
    (
        "clean-out-is-raw",
        lambda k: [
            "clean",
            k["raw"],
            "--out-clean",
            k["raw"],
            "--out-rejected",
            k["base"] / "r.parquet",
        ],
        "same file as the input RAW",
    ),
    (
        "clean-two-outs",
        lambda k: [
            "clean",
            k["raw"],
            "--out-clean",
            k["base"] / "c.parquet",
            "--out-rejected",
            k["base"] / "c.parquet",
        ],
        "--out-clean and --out-rejected are the same file",
    ),
    (
        "clean-config-not-utf8",
        lambda k: [
            "clean",
            k["raw"],
            "--out-clean",
            k["base"] / "c.parquet",
            "--out-rejected",
            k["base"] / "r.parquet",
            "--config",
            k["files"] / "latin1.toml",
        ],
        "not UTF-8",
    ),
    (
        "clean-config-folder",
        lambda k: [
            "clean",
            k["raw"],
            "--out-clean",
            k["base"] / "c.parquet",
            "--out-rejected",
            k["base"] / "r.parquet",
            "--config",
            k["files"] / "a_folder",
        ],
        "is a folder",
    ),
    (
        "clean-not-parquet",
        lambda k: [
            "clean",
            k["files"] / "latin1.jsonl",
            "--out-clean",
            k["base"] / "c.parquet",
            "--out-rejected",
            k["base"] / "r.parquet",
        ],
        "not a readable parquet",
    ),
    (
        "split-out-is-input",
        lambda k: ["split", k["base"] / "train.parquet", "--out-dir", k["base"]],
        "same file as the input CLEAN",
    ),
    (
        "split-check-stride-0",
        lambda k: ["split-check", k["raw"], k["raw"], "--stride", "0"],
        "'--stride'",
    ),
    (
        "extract-window-0",
        lambda k: ["extract", "--manifest", k["raw"], "--out", k["base"] / "s2", "--window", "0"],
        "'--window'",
    ),
    (
        "extract-stride-0",
        lambda k: ["extract", "--manifest", k["raw"], "--out", k["base"] / "s2", "--stride", "0"],
        "'--stride'",
    ),
    (
        "extract-max-side-4",
        lambda k: ["extract", "--manifest", k["raw"], "--out", k["base"] / "s2", "--max-side", "4"],
        "at least 16",
    ),
    (
        "extract-workers--1",
        lambda k: ["extract", "--manifest", k["raw"], "--out", k["base"] / "s2", "--workers", "-1"],
        "'--workers'",
    ),
    (
        "extract-into-mirror",
        lambda k: ["extract", "--manifest", k["raw"], "--out", k["mirror"] / "scenes"],
        "not an output of show3d-kit",
    ),
    ("set-epochs.x", lambda k: _train(k, "--set", "epochs.x=1"), "epochs is a value, not a table"),
    (
        "set-negative-lr",
        lambda k: _train(k, "--set", "lr_head=-1e-4"),
        "lr_head = -0.0001 is out of range: expected >= 0",
    ),
    (
        "set-nan-clip",
        lambda k: _train(k, "--set", "grad_clip_norm=nan"),
        "grad_clip_norm: expected a finite number",
    ),
    (
        "set-min-lr-fraction",
        lambda k: _train(k, "--set", "min_lr_fraction=1.5"),
        "expected in [0, 1]",
    ),
    (
        "set-model-dropout",
        lambda k: _train(k, "--set", "model.dropout=1"),
        "dropout = 1.0 is out of range: expected in [0, 1)",
    ),
    (
        "set-model-size",
        lambda k: _train(k, "--set", "model.input_size_px=[0, 8]"),
        "input_size_px = 0 is out of range",
    ),
    ("set-huge-int", lambda k: _train(k, "--set", "lr_head=" + "9" * 400), "too large"),
    (
        "train-config-not-utf8",
        lambda k: [
            "train",
            "--variant",
            "dino_direct",
            "--config",
            k["files"] / "latin1.toml",
            "--train",
            k["raw"],
            "--store",
            k["store"],
            "--out",
            k["base"] / "runs" / "r",
        ],
        "not UTF-8",
    ),
    ("train-workers--1", lambda k: _train(k, "--workers", "-1"), "'--workers'"),
    (
        "train-weights-no-content",
        lambda k: _train(
            k,
            "--weights",
            k["files"] / "no_content.pt",
            "--set",
            "global_batch=2",
            "--set",
            "micro_batch=2",
        ),
        "no_content.pt",
    ),
    (
        "train-into-mirror",
        lambda k: [
            "train",
            "--variant",
            "dino_direct",
            "--config",
            TRAIN_CONFIG,
            "--train",
            k["raw"],
            "--store",
            k["store"],
            "--out",
            k["mirror"],
            "--set",
            "global_batch=2",
            "--set",
            "micro_batch=2",
        ],
        "not an output of show3d-kit",
    ),
    ("predict-batch-0", lambda k: _predict(k, "--batch-size", "0"), "'--batch-size'"),
    ("predict-workers--1", lambda k: _predict(k, "--workers", "-1"), "'--workers'"),
    ("predict-no-content", lambda k: _predict(k), "no_content.pt"),
    (
        "predict-empty-checkpoint",
        lambda k: [
            "predict",
            "--checkpoint",
            k["files"] / "empty.pt",
            "--manifest",
            k["raw"],
            "--store",
            k["store"],
            "--out",
            k["base"] / "p.npz",
        ],
        "empty.pt",
    ),
    (
        "predict-out-is-manifest",
        lambda k: [
            "predict",
            "--checkpoint",
            k["files"] / "empty.pt",
            "--manifest",
            k["raw"],
            "--store",
            k["store"],
            "--out",
            k["raw"],
        ],
        "same file as the input --manifest",
    ),
    (
        "evaluate-labels-not-utf8",
        lambda k: ["evaluate", k["files"] / "plain.npz", "--labels", k["files"] / "latin1.jsonl"],
        "latin1.jsonl: line 1",
    ),
    (
        "evaluate-deflate-zip",
        lambda k: [
            "evaluate",
            k["files"] / "deflate.zip",
            "--labels",
            k["files"] / "predictions.jsonl",
        ],
        "deflate.zip",
    ),
    (
        "evaluate-deflate-npz",
        lambda k: [
            "evaluate",
            k["files"] / "deflate.npz",
            "--labels",
            k["files"] / "predictions.jsonl",
        ],
        "deflate.npz",
    ),
    (
        "evaluate-json-is-pred",
        lambda k: [
            "evaluate",
            k["files"] / "plain.npz",
            "--labels",
            k["files"] / "predictions.jsonl",
            "--json",
            k["files"] / "plain.npz",
        ],
        "same file as the input PRED",
    ),
    (
        "validate-deflate-zip",
        lambda k: [
            "validate",
            k["files"] / "deflate.zip",
            "--manifest",
            k["files"] / "test_manifest.jsonl",
        ],
        "deflate.zip",
    ),
    (
        "ensemble-deflate-npz",
        lambda k: ["ensemble", k["files"] / "deflate.npz", "--out", k["base"] / "e.npz"],
        "deflate.npz",
    ),
    (
        "ensemble-out-is-input",
        lambda k: [
            "ensemble",
            k["files"] / "plain.npz",
            k["files"] / "plain.npz",
            "--out",
            k["files"] / "plain.npz",
        ],
        "same file as the input INPUTS",
    ),
    (
        "package-out-is-input",
        lambda k: [
            "package",
            "--predictions",
            k["files"] / "deflate.zip",
            "--manifest",
            k["raw"],
            "--out",
            k["files"] / "deflate.zip",
        ],
        "same file as the input --predictions",
    ),
    (
        "report-frames--1",
        lambda k: [
            "report",
            "--results",
            k["base"],
            "--eval",
            k["raw"],
            "--store",
            k["store"],
            "--out",
            k["base"] / "rep",
            "--frames",
            "-1",
        ],
        "'--frames'",
    ),
    (
        "report-out-holds-inputs",
        lambda k: [
            "report",
            "--results",
            k["base"] / "results",
            "--eval",
            k["raw"],
            "--store",
            k["store"],
            "--out",
            k["base"],
        ],
        "lies inside it",
    ),
    (
        "synth-workers-0",
        lambda k: ["synth", "--out", k["base"] / "syn", "--workers", "0"],
        "'--workers'",
    ),
    (
        "synth-config-not-utf8",
        lambda k: ["synth", "--out", k["base"] / "syn", "--config", k["files"] / "latin1.toml"],
        "not UTF-8",
    ),
    (
        "synth-force-on-mirror",
        lambda k: ["synth", "--out", k["mirror"], "--force"],
        "not an output of show3d-kit",
    ),
    (
        "finetune-min-targets-0",
        lambda k: [
            "finetune",
            "--base",
            k["files"] / "no_content.pt",
            "--all-objects",
            "--min-targets",
            "0",
            "--train",
            k["raw"],
            "--store",
            k["store"],
            "--out",
            k["base"] / "ft",
        ],
        "'--min-targets'",
    ),
]


@pytest.mark.parametrize("case", CLI_CASES, ids=[c[0] for c in CLI_CASES])
def test_bad_cli_input_is_one_clear_line(kit, case) -> None:
    _, build, expected = case
    before = sorted(p.name for p in kit["mirror"].rglob("*"))
    assert_one_error(invoke(build(kit)), expected)
    assert sorted(p.name for p in kit["mirror"].rglob("*")) == before  # the mirror untouched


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
        "landmarks-nan",
        lambda r: _edit_json(
            _hand_pose(r),
            lambda d: _first_hand(d)["landmarks_3d_mm"][0].__setitem__(0, float("nan")),
        ),
        "holds a non-finite number",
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
