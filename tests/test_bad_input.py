"""The bad-input sweep: anything a user can get wrong is one `error:` line and exit 2, never a traceback.

Each case is (id, command line, expected substring of the error line), run through
the CLI in-process on a tiny hand-written mirror, its raw.parquet and frame store
(tests/bad_input_fixture.py). Here: options, config values and outputs; corrupt and
foreign files are in test_bad_input_files.py, damaged mirrors in test_bad_input_mirror.py.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.bad_input_fixture import assert_one_error, build_kit, run_template

INGEST = "ingest --root {mirror} --manifest {mirror}/train_manifest.jsonl"
CLEAN = "clean {raw} --out {base}/c.parquet --out-rejected {base}/r.parquet"
EXTRACT = "extract --manifest {raw} --out {base}/s2"
TRAIN = "train --variant dino_direct --config {train_config} --train {raw} --store {store}"
TRAIN_RUN = TRAIN + " --out {base}/runs/r"
SMALL_BATCH = " --set global_batch=2 --set micro_batch=2"
PREDICT = "predict --checkpoint {files}/no_content.pt --manifest {raw} --store {store}"
REPORT = "report --eval {raw} --store {store}"

CASES: list[tuple[str, str, str]] = [
    # numbers given as options
    ("fps-0", INGEST + " --out {base}/o.parquet --fps 0", "'--fps'"),
    ("fps-nan", INGEST + " --out {base}/o.parquet --fps nan", "not a finite number"),
    ("fps-inf", INGEST + " --out {base}/o.parquet --fps inf", "not a finite number"),
    ("fps-negative", INGEST + " --out {base}/o.parquet --fps -10", "'--fps'"),
    ("fps-7", INGEST + " --out {base}/o.parquet --fps 7", "does not divide"),
    ("extract-window-0", EXTRACT + " --window 0", "'--window'"),
    ("extract-stride-0", EXTRACT + " --stride 0", "'--stride'"),
    ("extract-max-side-4", EXTRACT + " --max-side 4", "at least 16"),
    ("extract-workers--1", EXTRACT + " --workers -1", "'--workers'"),
    ("split-check-stride-0", "split-check {raw} {raw} --stride 0", "'--stride'"),
    ("train-workers--1", TRAIN_RUN + " --workers -1", "'--workers'"),
    ("predict-batch-0", PREDICT + " --out {base}/p.npz --batch-size 0", "'--batch-size'"),
    ("predict-workers--1", PREDICT + " --out {base}/p.npz --workers -1", "'--workers'"),
    ("report-frames--1", REPORT + " --results {base} --out {base}/rep --frames -1", "'--frames'"),
    ("synth-workers-0", "synth --out {base}/syn --workers 0", "'--workers'"),
    (
        "finetune-min-targets-0",
        "finetune --base {files}/no_content.pt --all-objects --min-targets 0 --train {raw} "
        "--store {store} --out {base}/ft",
        "'--min-targets'",
    ),
    # config values and overrides
    ("set-epochs.x", TRAIN_RUN + " --set epochs.x=1", "epochs is a value, not a table"),
    ("set-negative-lr", TRAIN_RUN + " --set lr_head=-1e-4", "lr_head = -0.0001 is out of range"),
    ("set-nan-clip", TRAIN_RUN + " --set grad_clip_norm=nan", "grad_clip_norm: expected a finite"),
    ("set-min-lr-fraction", TRAIN_RUN + " --set min_lr_fraction=1.5", "expected in [0, 1]"),
    ("set-model-dropout", TRAIN_RUN + " --set model.dropout=1", "expected in [0, 1)"),
    ("set-model-size", TRAIN_RUN + " --set model.input_size_px=[0,8]", "input_size_px = 0 is out"),
    ("set-huge-number", TRAIN_RUN + " --set lr_head=" + "9" * 400, "too large"),
    ("train-config-not-utf8", TRAIN_RUN.replace("{train_config}", "{files}/latin1.toml"), "UTF-8"),
    ("clean-config-not-utf8", CLEAN + " --config {files}/latin1.toml", "not UTF-8"),
    ("clean-config-folder", CLEAN + " --config {files}/a_folder", "is a folder"),
    ("synth-config-not-utf8", "synth --out {base}/syn --config {files}/latin1.toml", "not UTF-8"),
    # outputs: a folder, a read-only folder, an input, another output, someone else's folder
    ("ingest-out-folder", INGEST + " --out {files}/a_folder", "is a folder"),
    ("ingest-out-read-only", INGEST + " --out /sys/raw.parquet", "cannot write in /sys"),
    ("ingest-out-under-file", INGEST + " --out {files}/not_a_folder/o.parquet", "is not a folder"),
    (
        "ingest-out-is-manifest",
        INGEST + " --out {mirror}/train_manifest.jsonl",
        "same file as the input --manifest",
    ),
    (
        "clean-out-is-raw",
        "clean {raw} --out {raw} --out-rejected {base}/r.parquet",
        "same file as the input RAW",
    ),
    (
        "clean-two-outs",
        "clean {raw} --out {base}/c.parquet --out-rejected {base}/c.parquet",
        "--out and --out-rejected are the same file",
    ),
    (
        "split-out-is-input",
        "split {base}/train.parquet --out {base}",
        "same file as the input CLEAN",
    ),
    ("extract-into-mirror", "extract --manifest {raw} --out {mirror}/scenes", "not an output of"),
    ("train-into-mirror", TRAIN + " --out {mirror}" + SMALL_BATCH, "not an output of show3d-kit"),
    (
        "predict-out-is-manifest",
        PREDICT + " --out {raw}",
        "same file as the input --manifest",
    ),
    (
        "evaluate-json-is-pred",
        "evaluate {files}/plain.npz --labels {files}/predictions.jsonl --json {files}/plain.npz",
        "same file as the input PRED",
    ),
    (
        "ensemble-out-is-input",
        "ensemble {files}/plain.npz {files}/plain.npz --out {files}/plain.npz",
        "same file as the input INPUTS",
    ),
    (
        "package-out-is-input",
        "package {files}/deflate.zip --manifest {raw} --out {files}/deflate.zip",
        "same file as the input PREDICTIONS",
    ),
    (
        "report-out-holds-inputs",
        REPORT + " --results {base}/results --out {base}",
        "lies inside it",
    ),
    (
        "report-out-holds-a-pred",
        REPORT + " --results {mirror} --out {files} --pred mine={files}/plain.npz",
        "the input --pred mine",
    ),
    ("synth-force-on-mirror", "synth --out {mirror} --force", "not an output of show3d-kit"),
    ("synth-out-is-a-file", "synth --out {files}/not_a_folder", "is a file, expected a folder"),
    ("extract-out-is-a-file", "extract --manifest {raw} --out {files}/not_a_folder", "is a file"),
    ("train-out-is-a-file", TRAIN + " --out {files}/not_a_folder" + SMALL_BATCH, "is a file"),
    (
        "evaluate-json-is-a-folder",
        "evaluate {files}/plain.npz --labels {files}/predictions.jsonl --json {files}/a_folder",
        "a_folder: is a folder, expected a file path",
    ),
]


@pytest.fixture(scope="module")
def kit(tmp_path_factory) -> dict[str, Path]:
    return build_kit(tmp_path_factory.mktemp("bad_input"))


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_bad_cli_input_is_one_clear_line(kit, case) -> None:
    _, template, expected = case
    before = sorted(p.name for p in kit["mirror"].rglob("*"))
    assert_one_error(run_template(template, kit), expected)
    assert sorted(p.name for p in kit["mirror"].rglob("*")) == before  # the mirror untouched
