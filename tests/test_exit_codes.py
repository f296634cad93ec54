"""Exit codes (show3d_kit/exit_codes.py, README "Exit codes"): 0 ok, 1 a check that ran and
failed (validate, split-check, clean-score), 2 bad input or usage."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
from click.testing import CliRunner

from show3d_kit.cli.main import cli
from show3d_kit.constants import HANDS
from show3d_kit.data.schema import read_manifest, write_manifest
from show3d_kit.errors import KitError
from show3d_kit.exit_codes import BAD_INPUT, CHECK_FAILED, OK
from show3d_kit.split import SplitConfig, split_manifest
from show3d_kit.submission.jsonl import write_rows
from tests import test_clean, test_split
from tests.test_submission import _small_manifest


def _run(*args: str) -> int:
    return CliRunner().invoke(cli, list(args)).exit_code


def test_the_three_codes() -> None:
    assert (OK, CHECK_FAILED, BAD_INPUT) == (0, 1, 2)
    assert KitError("x").exit_code == BAD_INPUT


def test_usage_errors_are_bad_input(tmp_path: Path) -> None:
    assert _run("no-such-command") == BAD_INPUT
    assert _run("validate", "--no-such-option") == BAD_INPUT
    assert _run("validate", str(tmp_path / "x.zip")) == BAD_INPUT  # --manifest missing
    assert _run("split-check", str(tmp_path / "absent.parquet"), str(tmp_path / "b")) == BAD_INPUT


def test_validate(tmp_path: Path) -> None:
    manifest = tmp_path / "test_manifest.jsonl"
    ids = _small_manifest(manifest)
    jl = tmp_path / "predictions.jsonl"
    n = len(ids)
    write_rows(
        jl, ids, {h: np.zeros((n, 21, 3)) for h in HANDS}, {h: np.ones(n, bool) for h in HANDS}
    )
    assert _run("validate", str(jl), "--manifest", str(manifest)) == OK
    write_rows(
        jl,
        ids[:-1],
        {h: np.zeros((n - 1, 21, 3)) for h in HANDS},
        {h: np.ones(n - 1, bool) for h in HANDS},
    )
    assert _run("validate", str(jl), "--manifest", str(manifest)) == CHECK_FAILED
    assert (
        _run("validate", str(tmp_path / "absent.zip"), "--manifest", str(manifest)) == CHECK_FAILED
    )
    bad_manifest = tmp_path / "bad.jsonl"
    bad_manifest.write_text("{not json\n")
    assert _run("validate", str(jl), "--manifest", str(bad_manifest)) == BAD_INPUT


def test_split_check(tmp_path: Path) -> None:
    clean = test_split.write_clean(test_split.make_df(), tmp_path / "clean.parquet")
    out = tmp_path / "split"
    split_manifest(clean, out, SplitConfig(holdout_fraction=0.3))
    train, evals = out / "train.parquet", out / "eval.parquet"
    assert _run("split-check", str(train), str(evals)) == OK
    df = read_manifest(train, "train")
    leaked = tmp_path / "leaked.parquet"
    write_manifest(
        pd.concat([df, read_manifest(evals, "eval").iloc[[0]]], ignore_index=True),
        leaked,
        "train",
        view_rule="headset0",
        provenance=df.attrs["provenance"],
    )
    assert _run("split-check", str(leaked), str(evals)) == CHECK_FAILED
    assert _run("split-check", str(evals), str(evals)) == BAD_INPUT  # EVAL given as TRAIN


def test_clean_score(tmp_path: Path) -> None:
    df = test_clean.make_df()
    test_clean._jump(df)
    raw = test_clean.write_raw(df, tmp_path / "raw.parquet")
    rejected = tmp_path / "r.parquet"
    args = ["--out", str(tmp_path / "c.parquet"), "--out-rejected", str(rejected)]
    assert _run("clean", str(raw), *args) == OK
    entry = {"subject_id": "SUB000", "scene_id": "x", "scope": "right", "kind": "temporal_jump"}
    planted = [
        {**entry, "sample_id": df.at[test_clean.MID, "sample_id"], "frame_index": 90},
        {**entry, "sample_id": df.at[3, "sample_id"], "frame_index": int(df.at[3, "frame_index"])},
    ]
    truth = tmp_path / "truth.json"
    truth.write_text(json.dumps({"inconsistencies": planted}))  # recall 1/2, precision 1
    score = ["clean-score", "--rejected", str(rejected), "--truth", str(truth), "--raw", str(raw)]
    assert _run(*score) == OK
    assert _run(*score, "--min-precision", "1.0", "--min-recall", "0.5") == OK
    assert _run(*score, "--min-recall", "0.6") == CHECK_FAILED
    assert _run(*score, "--min-recall", "1.5") == BAD_INPUT
    truth.write_text('{"nope": []}')
    assert _run(*score) == BAD_INPUT
