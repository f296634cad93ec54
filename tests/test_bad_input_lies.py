"""Inputs that lie (issue 20): manifests with nulls or NaN where every row needs a number, one
NaN landmark (kept by ingest, rejected by clean), a 0-row raw manifest, training on the
evaluation side of a split, a weights path leaving its package, a zip with a symbolic link.
(The GLB accessor counts that lie are cases of tests/test_bad_input_mirror.py.)"""

from __future__ import annotations

import json
import shutil
import stat
import zipfile
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from show3d_kit.data.schema import read_manifest, write_manifest
from show3d_kit.datasets.field_dataset import check_train_side
from show3d_kit.errors import KitError
from show3d_kit.models.encoders.weights import resolve_weights_path
from show3d_kit.submission.validate import validate_submission
from show3d_kit.submission.zipfile_safe import special_member_kind
from tests import handmade_mirror as hm
from tests.bad_input_fixture import TRAIN_CONFIG, assert_one_error, build_kit, invoke


@pytest.fixture(scope="module")
def kit(tmp_path_factory) -> dict[str, Path]:
    return build_kit(tmp_path_factory.mktemp("lies"))


def _with_column(raw: Path, out: Path, name: str, change) -> Path:
    """``raw`` written again with column ``name``'s values passed through ``change`` (a list)."""
    table = pq.read_table(raw)
    i = table.schema.get_field_index(name)
    values = change(table.column(name).to_pylist())
    field = table.schema.field(i).with_nullable(True)  # the file itself may say anything
    table = table.set_column(i, field, pa.array(values, type=field.type))
    pq.write_table(table, out)
    return out


@pytest.mark.parametrize(
    "name,change,expected",
    [
        (
            "cam0_fx_px",
            lambda v: [None] + v[1:],
            "column 'cam0_fx_px' is null in 1 row(s), the first sample_id",
        ),
        ("cam0_fx_px", lambda v: v[:2] + [float("nan")] + v[3:], "'cam0_fx_px' holds a non-finite"),
        ("cam1_cy_px", lambda v: [float("inf")] * len(v), "'cam1_cy_px' holds a non-finite"),
        (
            "cam1_T_world_from_cam_mm",
            lambda v: [v[0][:5] + [None] + v[0][6:]] + v[1:],
            "'cam1_T_world_from_cam_mm' holds a non-finite number (NaN or infinite, or a null",
        ),
        ("frame_index", lambda v: v[:-1] + [None], "column 'frame_index' is null in 1 row(s)"),
    ],
    ids=["null-fx", "nan-fx", "inf-cy", "null-in-T", "null-frame"],
)
def test_a_manifest_with_nulls_or_nan_where_every_row_needs_a_number(
    kit, tmp_path: Path, name: str, change, expected: str
) -> None:
    bad = _with_column(kit["raw"], tmp_path / "bad.parquet", name, change)
    with pytest.raises(KitError, match="^" + str(bad).replace(".", r"\.") + ": "):
        read_manifest(bad)
    args = ["clean", bad, "--out", tmp_path / "c.parquet"]
    assert_one_error(invoke(args + ["--out-rejected", tmp_path / "r.parquet"]), expected)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.parquet"]


def test_nullable_columns_may_hold_nan_for_clean_to_find(kit, tmp_path: Path) -> None:
    """A NaN in a landmark is not a schema error: clean reports it (next test)."""

    def nan_first(v: list) -> list:
        first = next(i for i, x in enumerate(v) if x is not None)
        return v[:first] + [[float("nan")] + v[first][1:]] + v[first + 1 :]

    path = _with_column(kit["raw"], tmp_path / "ok.parquet", "left_landmarks_world_mm", nan_first)
    assert len(read_manifest(path)) == len(read_manifest(kit["raw"]))


def test_one_nan_landmark_is_kept_by_ingest_and_rejected_by_clean(kit, tmp_path: Path) -> None:
    root = tmp_path / "m"
    shutil.copytree(kit["mirror"], root)
    scene = hm.SCENES[1]
    pose = root / "hand_pose" / "v2" / "scenes" / hm.SUBJECT / scene / "hand_pose.json"
    doc = json.loads(pose.read_text())
    df = read_manifest(kit["raw"])
    has_left = df["left_to_object_mm"].notna() & (df["scene_id"] == scene)
    key = str(int(df[has_left]["frame_index"].iloc[0]))  # a frame whose left hand has a target
    doc[key]["hand_poses"]["0"]["landmarks_3d_mm"][3][1] = float("nan")
    pose.write_text(json.dumps(doc))  # json writes NaN, as a mirror that lies would
    raw = tmp_path / "raw.parquet"
    result = invoke(
        ["ingest", "--root", root, "--manifest", root / "train_manifest.jsonl", "--out", raw]
        + ["--fps", 10]
    )
    assert result.exit_code == 0, result.output
    assert "non-finite landmarks  1 hands" in result.output
    assert len(read_manifest(raw)) == len(read_manifest(kit["raw"]))  # every frame kept
    summary = tmp_path / "summary.json"
    result = invoke(
        ["clean", raw, "--out", tmp_path / "c.parquet", "--out-rejected"]
        + [tmp_path / "r.parquet", "--summary", summary]
    )
    assert result.exit_code == 0, result.output
    rejected = pq.read_table(tmp_path / "r.parquet").to_pandas()  # a row per (frame, scope)
    sid = f"{hm.SUBJECT}/{scene}:{int(key):06d}"
    row = rejected[(rejected["sample_id"] == sid) & (rejected["reject_scope"] == "left")]
    assert len(row) == 1, rejected[["sample_id", "reject_scope"]]
    assert "non_finite_landmarks" in list(row["reject_reasons"].iloc[0])
    assert json.loads(summary.read_text())["by_reason"]["non_finite_landmarks"] == 1


def test_a_raw_manifest_of_no_rows_is_refused_by_clean(kit, tmp_path: Path) -> None:
    empty = tmp_path / "empty.parquet"
    df = read_manifest(kit["raw"])
    write_manifest(df.iloc[:0], empty, "raw", view_rule="headset0")
    args = ["clean", empty, "--out", tmp_path / "c.parquet"]
    result = invoke(args + ["--out-rejected", tmp_path / "r.parquet"])
    assert_one_error(result, "holds no frames (0 rows): nothing to clean")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty.parquet"]


def test_train_on_the_eval_side_is_refused_unless_asked(kit, tmp_path: Path) -> None:
    df = read_manifest(kit["raw"])
    df["clip_id"] = df["subject_id"] + "/" + df["scene_id"] + "#0"
    side = tmp_path / "train.parquet"  # the name says train; the split said eval
    write_manifest(df, side, "eval", view_rule="headset0")
    args = ["train", "--variant", "dino_direct", "--config", TRAIN_CONFIG, "--train", side]
    args += ["--store", kit["store"], "--out", tmp_path / "run"]
    line = assert_one_error(invoke(args), "is the evaluation side of a split (kind 'eval')")
    assert "--allow-eval-side" in line and not (tmp_path / "run").exists()
    check_train_side(side, allow_eval_side=True)  # asked for: no refusal
    write_manifest(df, tmp_path / "t.parquet", "train", view_rule="headset0")
    check_train_side(tmp_path / "t.parquet")  # the train side passes


@pytest.mark.parametrize(
    "spec",
    [
        "package:show3d_kit/../show3d_kit/constants.py",
        "package:show3d_kit/data/../../README.md",
        "package:show3d_kit//etc/passwd",
        "package:show3d_kit/./constants.py",
        "package:../x/y.pth",
    ],
)
def test_a_package_weights_path_never_leaves_its_package(spec: str) -> None:
    with pytest.raises(KitError, match="expected package:<module>/<path of a file inside it>"):
        resolve_weights_path(spec)


def test_a_package_weights_path_inside_it_resolves() -> None:
    path = resolve_weights_path("package:show3d_kit/data/glb.py")
    assert path.is_file() and path.name == "glb.py"


def _zip_with_link(path: Path, rows: bytes) -> None:
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("predictions.jsonl", rows)
        link = zipfile.ZipInfo("notes.txt")
        link.create_system = 3
        link.external_attr = (stat.S_IFLNK | 0o777) << 16
        zf.writestr(link, "../../../../etc/passwd")


def test_a_zip_with_a_symbolic_link_member_is_refused(kit, tmp_path: Path) -> None:
    bad = tmp_path / "sub.zip"
    _zip_with_link(bad, (kit["files"] / "predictions.jsonl").read_bytes())
    report = validate_submission(bad, kit["files"] / "test_manifest.jsonl")
    assert not report["valid"]
    assert any("'notes.txt' is a symbolic link" in p for p in report["problems"]), report
    result = invoke(["validate", bad, "--manifest", kit["files"] / "test_manifest.jsonl"])
    assert result.exit_code == 1 and "symbolic link" in result.output, result.output


def test_package_writes_plain_files_only(kit, tmp_path: Path) -> None:
    out = tmp_path / "a.zip"
    result = invoke(
        ["package", kit["files"] / "plain.npz", "--manifest"]
        + [kit["files"] / "test_manifest.jsonl", "--out", out]
    )
    assert result.exit_code == 0, result.output
    with zipfile.ZipFile(out) as zf:
        assert [special_member_kind(i) for i in zf.infolist()] == [None]
        assert not stat.S_ISLNK(zf.infolist()[0].external_attr >> 16)
    assert validate_submission(out, kit["files"] / "test_manifest.jsonl")["valid"]


def test_special_member_kinds() -> None:
    info = zipfile.ZipInfo("x")
    for mode, kind in [
        (0, None),
        (stat.S_IFREG | 0o644, None),
        (stat.S_IFDIR | 0o755, None),
        (stat.S_IFLNK | 0o777, "a symbolic link"),
        (stat.S_IFIFO | 0o644, "a FIFO"),
    ]:
        info.external_attr = mode << 16
        assert special_member_kind(info) == kind
