"""Tests of ``show3d-kit split`` and ``split-check`` on small hand-made clean manifests."""

from __future__ import annotations

import json
import zlib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from show3d_kit.clean.split import (
    SplitConfig,
    check_split,
    hash_unit,
    load_split_config,
    split_manifest,
)
from show3d_kit.constants import make_sample_id
from show3d_kit.data.schema import read_manifest, write_manifest
from show3d_kit.errors import KitError
from tests.manifest_rows import frame_columns, hand_columns, official_camera

STEP = 6  # 10 fps sampling of the 60 fps video


def make_rows(subject: str, scene: str, n_frames: int, rng: np.random.Generator) -> list[dict]:
    """Rows of one recording; each hand has a target with probability 0.8 (geometry is irrelevant here)."""
    rows = []
    for k in range(n_frames):
        f = k * STEP
        row = frame_columns(
            subject,
            scene,
            f,
            R_world_from_object=np.eye(3),
            t_world_mm=np.array([0.0, 0.0, 400.0]),
            object_confidence=0.9,
        )
        for cam in ("cam0", "cam1"):
            row |= official_camera(cam, T_world_from_cam_mm=np.eye(4))
        for hand in ("left", "right"):
            row |= hand_columns(
                hand,
                confidence=0.9,
                landmarks_world_mm=rng.normal(size=63) + 300.0,
                to_object_mm=rng.normal(size=63) if rng.random() < 0.8 else None,
            )
        rows.append(row)
    return rows


RECORDINGS = [
    ("AAA001", "mug_drink_0001", 150),
    ("AAA001", "box_open_0002", 120),
    ("BBB002", "mug_pour_0003", 160),
    ("BBB002", "ball_throw_0004", 140),
    ("CCC003", "box_close_0005", 130),
    ("CCC003", "ball_roll_0006", 150),
]


def make_df(recordings=RECORDINGS) -> pd.DataFrame:
    rows = []
    for (
        subject,
        scene,
        n,
    ) in recordings:  # each recording its own generator: adding one changes no other
        rows += make_rows(subject, scene, n, np.random.default_rng(zlib.crc32(scene.encode())))
    return pd.DataFrame(rows)


def write_clean(df: pd.DataFrame, path: Path) -> Path:
    write_manifest(df, path, "clean", view_rule="headset0")
    return path


def n_targets(df: pd.DataFrame) -> int:
    return int(df["left_to_object_mm"].notna().sum() + df["right_to_object_mm"].notna().sum())


@pytest.fixture(scope="module")
def clean_path(tmp_path_factory) -> Path:
    return write_clean(make_df(), tmp_path_factory.mktemp("split") / "clean.parquet")


@pytest.fixture(scope="module")
def clip_split(clean_path: Path, tmp_path_factory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("clip")
    report = split_manifest(clean_path, out, SplitConfig(holdout_fraction=0.3))
    return out, report


def test_clip_split_counts_add_up(clean_path: Path, clip_split) -> None:
    out, report = clip_split
    df = read_manifest(clean_path, "clean")
    train = read_manifest(out / "train.parquet", "train")
    evals = read_manifest(out / "eval.parquet", "eval")
    assert report["input_targets"] == n_targets(df)
    assert report["train"]["targets"] == n_targets(train) and report["eval"][
        "targets"
    ] == n_targets(evals)
    assert (
        report["train"]["targets"] + report["eval"]["targets"]
        == report["input_targets"] - report["dropped_targets"]
    )
    assert report["dropped_targets"] > 0 and report["eval"]["targets"] > 0
    assert (
        report["train"]["frames"] == len(train)
        and report["train"]["clips"] == train["clip_id"].nunique()
    )
    assert (
        json.loads((out / "split_report.json").read_text())["eval"]["targets"]
        == report["eval"]["targets"]
    )
    # every written frame has a target; the sides follow the seeded hash of the clip
    assert (train["left_to_object_mm"].notna() | train["right_to_object_mm"].notna()).all()
    for side, part in ((False, train), (True, evals)):
        assert all((hash_unit(0, c) < 0.3) == side for c in part["clip_id"])
    assert (
        train["frame_index"] // 120 == train["clip_id"].str.rsplit("#", n=1).str[1].astype(int)
    ).all()


def test_clip_split_windows_stay_on_their_side(clip_split) -> None:
    out, _ = clip_split
    train = read_manifest(out / "train.parquet", "train")
    evals = read_manifest(out / "eval.parquet", "eval")
    eval_frames = {
        (r.subject_id, r.scene_id, f)
        for r in evals.itertuples()
        for f in range(r.frame_index // 120 * 120, r.frame_index // 120 * 120 + 120)
    }
    for r in train.itertuples():
        for k in range(-3, 4):
            assert (r.subject_id, r.scene_id, r.frame_index + 6 * k) not in eval_frames
    assert check_split(out / "train.parquet", out / "eval.parquet") == []


def test_determinism(clean_path: Path, clip_split, tmp_path: Path) -> None:
    out, report = clip_split
    split_manifest(clean_path, tmp_path, SplitConfig(holdout_fraction=0.3))
    for kind in ("train", "eval"):
        a = read_manifest(out / f"{kind}.parquet", kind)["sample_id"].tolist()
        b = read_manifest(tmp_path / f"{kind}.parquet", kind)["sample_id"].tolist()
        assert a == b
    other = split_manifest(clean_path, tmp_path / "s1", SplitConfig(holdout_fraction=0.3, seed=1))
    assert (
        other["eval"]["targets"] != report["eval"]["targets"]
        or other["eval"]["clips"] != report["eval"]["clips"]
    )


def test_adding_recordings_moves_no_clip(clip_split, tmp_path: Path) -> None:
    out, _ = clip_split
    more = (
        RECORDINGS[:3]
        + [("DDD004", "mug_stir_0007", 200)]
        + RECORDINGS[3:]
        + [("EEE005", "box_lift_0008", 90)]
    )
    df = make_df(more)
    bigger = split_manifest(
        write_clean(df, tmp_path / "more.parquet"), tmp_path, SplitConfig(holdout_fraction=0.3)
    )
    for kind in ("train", "eval"):
        old = read_manifest(out / f"{kind}.parquet", kind)
        new = read_manifest(tmp_path / f"{kind}.parquet", kind)
        assert set(old["clip_id"]) <= set(new["clip_id"])
        assert set(old["sample_id"]) <= set(new["sample_id"])
    assert bigger["input_targets"] > 0


def test_check_fails_on_overlapping_pair(clip_split, tmp_path: Path) -> None:
    out, _ = clip_split
    train = read_manifest(out / "train.parquet", "train")
    evals = read_manifest(out / "eval.parquet", "eval")
    # an eval frame copied into the training file
    leak = evals.iloc[[0]].copy()
    write_manifest(
        pd.concat([train, leak], ignore_index=True),
        tmp_path / "train.parquet",
        "train",
        view_rule="headset0",
        provenance=train.attrs["provenance"],
    )
    problems = check_split(tmp_path / "train.parquet", out / "eval.parquet")
    assert any(f"sample {leak['sample_id'].iloc[0]} is in both files" in p for p in problems)
    assert any(f"clip {leak['clip_id'].iloc[0]} is in both files" in p for p in problems)
    assert any("window frame(s)" in p for p in problems)
    # a training frame of a training clip whose window reaches into the next (eval) clip
    starts = sorted({(r.subject_id, r.scene_id, r.frame_index // 120) for r in evals.itertuples()})
    subject, scene, c = next(
        (s, sc, c) for s, sc, c in starts if c >= 1 and hash_unit(0, f"{s}/{sc}#{c - 1:05d}") >= 0.3
    )
    near = train.iloc[[0]].copy()
    near["subject_id"], near["scene_id"] = subject, scene
    near["frame_index"] = c * 120 - 6
    near["sample_id"] = make_sample_id(subject, scene, c * 120 - 6)
    near["clip_id"] = f"{subject}/{scene}#{c - 1:05d}"
    kept = train[train["sample_id"] != near["sample_id"].iloc[0]]
    write_manifest(
        pd.concat([kept, near], ignore_index=True),
        tmp_path / "t2.parquet",
        "train",
        view_rule="headset0",
        provenance=train.attrs["provenance"],
    )
    problems = check_split(tmp_path / "t2.parquet", out / "eval.parquet")
    assert (
        f"train sample {near['sample_id'].iloc[0]}: window frame(s) {c * 120}, {c * 120 + 6}, {c * 120 + 12} "
        "inside eval clips or eval windows"
    ) in problems
    # its window also reaches the eval targets' windows: those are listed too, nothing else
    assert all(
        "window frame(s)" in p and (near["sample_id"].iloc[0] in p or p.startswith("eval sample"))
        for p in problems
    )
    # the CLI lists the problems and exits non-zero
    from show3d_kit.cli.main import cli

    res = CliRunner().invoke(
        cli, ["split-check", str(tmp_path / "t2.parquet"), str(out / "eval.parquet")]
    )
    assert res.exit_code == 1 and "window frame(s)" in res.output
    res = CliRunner().invoke(
        cli, ["split-check", str(out / "train.parquet"), str(out / "eval.parquet")]
    )
    assert res.exit_code == 0 and "no overlap" in res.output


@pytest.mark.parametrize("by,holdout", [("subject", ("BBB002",)), ("object", ("mug", "ball"))])
def test_subject_and_object_splits_hold_out_exactly(
    clean_path: Path, tmp_path: Path, by: str, holdout
) -> None:
    report = split_manifest(clean_path, tmp_path, SplitConfig(by=by, holdout=holdout))
    col = "subject_id" if by == "subject" else "object_alias"
    train = read_manifest(tmp_path / "train.parquet", "train")
    evals = read_manifest(tmp_path / "eval.parquet", "eval")
    df = read_manifest(clean_path, "clean")
    assert set(evals[col]) == set(holdout) and not set(train[col]) & set(holdout)
    assert report["dropped_targets"] == 0
    assert report["train"]["targets"] + report["eval"]["targets"] == n_targets(df)
    assert check_split(tmp_path / "train.parquet", tmp_path / "eval.parquet") == []
    # a shared subject / object is reported
    leak = train.iloc[[0]].copy()
    leak[col] = evals[col].iloc[0]
    write_manifest(
        pd.concat([train, leak.assign(sample_id="Z/z:000000")], ignore_index=True),
        tmp_path / "t.parquet",
        "train",
        view_rule="headset0",
        provenance=train.attrs["provenance"],
    )
    assert any(
        f"{by} {evals[col].iloc[0]} is in both files" in p
        for p in check_split(tmp_path / "t.parquet", tmp_path / "eval.parquet")
    )


def test_bad_input_is_one_kit_error(clean_path: Path, clip_split, tmp_path: Path) -> None:
    out, _ = clip_split
    with pytest.raises(KitError, match="expected one of clean, train"):
        split_manifest(out / "eval.parquet", tmp_path, SplitConfig())
    with pytest.raises(KitError, match="not in the manifest: NOPE"):
        split_manifest(clean_path, tmp_path, SplitConfig(by="subject", holdout=("NOPE",)))
    cfg = tmp_path / "s.toml"
    cfg.write_text('by = "clip"\nclip_len = 60\n')
    with pytest.raises(KitError, match="clip_len"):
        load_split_config(cfg)
    cfg.write_text('by = "scene"\n')
    with pytest.raises(KitError, match="scene"):
        load_split_config(cfg)
    with pytest.raises(KitError, match="expected one of eval"):
        check_split(out / "train.parquet", out / "train.parquet")


def test_a_train_side_splits_again_into_a_validation_carve_out(clip_split, tmp_path: Path) -> None:
    """Issue 23: the science table's settings are chosen on clips carved from the train side."""
    out, _ = clip_split
    train = read_manifest(out / "train.parquet", "train")
    split_manifest(out / "train.parquet", tmp_path, SplitConfig(holdout_fraction=0.5, seed=1))
    fit = read_manifest(tmp_path / "train.parquet", "train")
    val = read_manifest(tmp_path / "eval.parquet", "eval")
    # rows whose window crosses into the other side's clips are dropped, as in any clip split
    assert len(fit) and len(val) and len(fit) + len(val) <= len(train)
    assert not set(fit["clip_id"]) & set(val["clip_id"])
    assert set(fit["clip_id"]) | set(val["clip_id"]) <= set(train["clip_id"])
    assert set(fit["sample_id"]) | set(val["sample_id"]) <= set(train["sample_id"])
    assert check_split(tmp_path / "train.parquet", tmp_path / "eval.parquet") == []


def test_cli_split(clean_path: Path, tmp_path: Path) -> None:
    from show3d_kit.cli.main import cli

    res = CliRunner().invoke(
        cli,
        [
            "split",
            str(clean_path),
            "--out",
            str(tmp_path),
            "--config",
            "pipelines/split.toml",
            "--by",
            "subject",
            "--holdout",
            "AAA001,CCC003",
            "--seed",
            "3",
        ],
    )
    assert res.exit_code == 0, res.output
    assert "held out: AAA001, CCC003" in res.output
    assert set(read_manifest(tmp_path / "eval.parquet", "eval")["subject_id"]) == {
        "AAA001",
        "CCC003",
    }
    res = CliRunner().invoke(
        cli, ["split", str(clean_path), "--out", str(tmp_path), "--holdout", "AAA001"]
    )
    assert res.exit_code == 2 and "error:" in res.output


@pytest.mark.train
def test_each_side_knows_it_is_a_side_and_train_refuses_the_eval_one(clip_split) -> None:
    """The side is in the file (its kind), not in its name: a renamed eval.parquet is still
    the eval side, and ``train`` refuses it (unless --allow-eval-side)."""
    from show3d_kit.data.schema import manifest_metadata
    from show3d_kit.datasets.field_dataset import check_train_side

    out, _ = clip_split
    assert manifest_metadata(out / "train.parquet")["kind"] == "train"
    assert manifest_metadata(out / "eval.parquet")["kind"] == "eval"
    check_train_side(out / "train.parquet")
    with pytest.raises(KitError, match="is the evaluation side of a split"):
        check_train_side(out / "eval.parquet")
    check_train_side(out / "eval.parquet", allow_eval_side=True)
