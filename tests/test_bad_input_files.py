"""The bad-input sweep, files: corrupt deflate streams, foreign or empty checkpoints, non-UTF-8
text, integers Python cannot parse, non-integer format_version and frame_index (see test_bad_input.py)."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.bad_input_fixture import assert_one_error, build_kit, run_template

INGEST_FROM = "ingest --root {mirror} --out {base}/o.parquet --manifest {files}/"
TRAIN = "train --variant dino_direct --config {train_config} --train {raw} --store {store}"
SMALL_BATCH = " --set global_batch=2 --set micro_batch=2"
PREDICT = "predict --manifest {raw} --store {store} --out {base}/p.npz --checkpoint {files}/"
FINETUNE = "finetune --object mug --train {raw} --store {store} --out {base}/ft --base {files}/"
EVALUATE = "evaluate --labels {files}/predictions.jsonl {files}/"
VALIDATE = "validate {files}/predictions.jsonl --manifest {files}/"

CASES: list[tuple[str, str, str]] = [
    # text that is not UTF-8, JSON that Python cannot parse, frame indices that are not integers
    ("manifest-not-utf8", INGEST_FROM + "latin1.jsonl", "line 1: not UTF-8"),
    ("manifest-huge-int", INGEST_FROM + "huge_int.jsonl", "line 1: not valid JSON"),
    ("manifest-float-frame", INGEST_FROM + "float_frame.jsonl", "frame_index 1.5"),
    ("manifest-long-frame", INGEST_FROM + "long_frame.jsonl", "frame_index 1" + "0" * 30 + " is"),
    (
        "clean-not-parquet",
        "clean {files}/latin1.jsonl --out {base}/c.parquet --out-rejected {base}/r.parquet",
        "not a readable parquet",
    ),
    (
        "labels-not-utf8",
        "evaluate {files}/plain.npz --labels {files}/latin1.jsonl",
        "latin1.jsonl: line 1",
    ),
    *[
        (f"test-manifest-{name}", VALIDATE + f"{name}.jsonl", "line 1: frame_index")
        for name in ("float_frame", "text_frame", "bool_frame", "long_frame")
    ],
    # checkpoints that are not the kit's, or are the kit's tag without its content
    (
        "train-weights-no-content",
        TRAIN + " --out {base}/r --init-checkpoint {files}/no_content.pt" + SMALL_BATCH,
        "no_content.pt: not a show3d-kit checkpoint",
    ),
    ("predict-no-content", PREDICT + "no_content.pt", "no_content.pt: not a show3d-kit"),
    ("predict-empty-checkpoint", PREDICT + "empty.pt", "empty.pt: not a readable"),
    ("predict-tag-only", PREDICT + "tag_only.pt", "checkpoint without its content: 'variant'"),
    ("finetune-tag-only", FINETUNE + "tag_only.pt", "checkpoint without its content"),
    # corrupt deflate streams, format_version that is not an integer
    ("evaluate-deflate-zip", EVALUATE + "deflate.zip", "deflate.zip"),
    ("evaluate-deflate-npz", EVALUATE + "deflate.npz", "deflate.npz"),
    (
        "validate-deflate-zip",
        "validate {files}/deflate.zip --manifest {files}/test_manifest.jsonl",
        "deflate.zip",
    ),
    ("ensemble-deflate-npz", "ensemble {files}/deflate.npz --out {base}/e.npz", "deflate.npz"),
    (
        "format-version-text",
        EVALUATE + "version_text.npz",
        "format_version is '1' (<U1), expected an integer",
    ),
    (
        "format-version-float",
        "ensemble {files}/version_float.npz --out {base}/e.npz",
        "format_version is 1.5 (float64), expected an integer",
    ),
]


@pytest.fixture(scope="module")
def kit(tmp_path_factory) -> dict[str, Path]:
    return build_kit(tmp_path_factory.mktemp("bad_files"))


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_bad_file_is_one_clear_line(kit, case) -> None:
    name, template, expected = case
    # validate's subject is the submission: an unreadable one fails the check (exit 1, README
    # "Exit codes"); a bad manifest beside it is bad input (2).
    code = 1 if name == "validate-deflate-zip" else 2
    assert_one_error(run_template(template, kit), expected, exit_code=code)
