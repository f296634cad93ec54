"""package and validate: the real 20,042-frame test manifest, and every bad input."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from show3d_kit.cli.main import cli
from show3d_kit.submission.frames import read_frame_list
from show3d_kit.submission.jsonl import parse_rows, write_rows
from show3d_kit.submission.predfile import write_predictions
from show3d_kit.submission.validate import validate_submission
from tests.shared_paths import TEST_MANIFEST

HANDS = ("left", "right")


def _small_manifest(path: Path, n: int = 6) -> list[str]:
    ids = []
    with open(path, "w") as fh:
        for k in range(n):
            sid = f"BBL925/mug_drinking_0a1b:{12 * k:06d}"
            ids.append(sid)
            fh.write(
                json.dumps(
                    {
                        "frame_index": 12 * k,
                        "object_alias": "mug",
                        "sample_id": sid,
                        "scene_id": "mug_drinking_0a1b",
                        "subject_id": "BBL925",
                    }
                )
                + "\n"
            )
    return ids


def _preds(path: Path, ids, seed: int = 0, mask=None) -> dict:
    rng = np.random.default_rng(seed)
    n = len(ids)
    fields = {h: rng.normal(0, 60, (n, 21, 3)) for h in HANDS}
    write_predictions(
        path, ids, fields, mask or {h: np.ones(n, bool) for h in HANDS}, {"made_by": "test"}
    )
    return fields


@pytest.mark.skipif(not TEST_MANIFEST.is_file(), reason="the official test manifest is not here")
def test_real_manifest_package_validates(tmp_path: Path) -> None:
    frames = read_frame_list(TEST_MANIFEST)
    assert len(frames) == 20042
    order = np.random.default_rng(1).permutation(len(frames))  # row order of the npz is free
    fields = _preds(tmp_path / "p.npz", frames.sample_ids[order])
    out = tmp_path / "submissions" / "rand.zip"
    r = CliRunner().invoke(
        cli,
        [
            "package",
            str(tmp_path / "p.npz"),
            "--manifest",
            str(TEST_MANIFEST),
            "--out",
            str(out),
            "--view-mode",
            "single-view",
        ],
    )
    assert r.exit_code == 0, r.output
    with zipfile.ZipFile(out) as zf:
        assert zf.namelist() == ["predictions.jsonl"]
        rows = parse_rows(zf.read("predictions.jsonl"), "m")
    assert rows.sample_ids.tolist() == frames.sample_ids.tolist()
    inv = np.argsort(order)
    assert np.array_equal(rows.fields_mm["left"], fields["left"][inv])  # exact float64 round trip
    report = json.loads(out.with_suffix(".json").read_text())
    assert (
        report["frames"] == 20042
        and report["view_mode"] == "single-view"
        and report["external_data"] is False
    )
    assert report["expected_recall"] == {"left": 1.0, "right": 1.0}
    assert report["predictions"]["metadata"]["made_by"] == "test"
    assert len(report["sha256"]) == 64
    r = CliRunner().invoke(cli, ["validate", str(out), "--manifest", str(TEST_MANIFEST)])
    assert r.exit_code == 0, r.output
    assert "valid" in r.output


def _assert_refused(r, out: Path, *needles: str) -> None:
    assert r.exit_code != 0
    assert "Traceback" not in r.output
    assert not out.exists() and not out.with_suffix(".json").exists()
    assert not list(out.parent.glob(".*.tmp*"))
    for n in needles:
        assert n in r.output, r.output


def test_package_refuses_bad_input(tmp_path: Path) -> None:
    manifest = tmp_path / "test_manifest.jsonl"
    ids = _small_manifest(manifest)
    out = tmp_path / "sub" / "x.zip"
    out.parent.mkdir()
    runner = CliRunner()

    def run(pred: Path, *extra: str):
        return runner.invoke(
            cli,
            [
                "package",
                str(pred),
                "--manifest",
                str(manifest),
                "--out",
                str(out),
                *extra,
            ],
        )

    # NaN (a jsonl holding NaN: the reader refuses it, naming file and line)
    nan = tmp_path / "nan.jsonl"
    write_rows(
        nan, ids, {h: np.zeros((6, 21, 3)) for h in HANDS}, {h: np.ones(6, bool) for h in HANDS}
    )
    text = nan.read_text().splitlines()
    text[2] = text[2].replace("0.0", "NaN", 1)
    nan.write_text("\n".join(text) + "\n")
    r = run(nan)
    _assert_refused(r, out, str(nan), "line 3", "non-finite")
    assert len(r.output.strip().splitlines()) == 1

    # frames missing and a hand missing: every problem listed at once
    _preds(
        tmp_path / "few.npz",
        ids[:4],
        mask={"left": np.array([True, True, False, True]), "right": np.ones(4, bool)},
    )
    r = run(tmp_path / "few.npz")
    _assert_refused(
        r, out, "without a prediction: 2", ids[4], "left_to_object not predicted", ids[2]
    )

    # predictions of another manifest
    other = [s.replace("BBL925", "KHE522") for s in ids]
    _preds(tmp_path / "other.npz", other)
    r = run(tmp_path / "other.npz")
    _assert_refused(r, out, "another manifest", str(tmp_path / "other.npz"))
    assert len(r.output.strip().splitlines()) == 1

    # existing output refused unless --force
    _preds(tmp_path / "good.npz", ids)
    out.write_bytes(b"old")
    # a file the kit did not write is never replaced, --force or not
    for extra in ((), ("--force",)):
        r = run(tmp_path / "good.npz", *extra)
        assert r.exit_code == 2 and "not written by show3d-kit" in r.output
        assert out.read_bytes() == b"old"
    out.unlink()
    assert run(tmp_path / "good.npz").exit_code == 0
    first = out.read_bytes()
    r = run(tmp_path / "good.npz")
    assert r.exit_code != 0 and "already exists" in r.output and "--force" in r.output
    assert out.read_bytes() == first
    r = run(tmp_path / "good.npz", "--force")
    assert r.exit_code == 0, r.output
    assert zipfile.is_zipfile(out)
    # same predictions, same bytes (fixed member timestamp)
    first = out.read_bytes()
    r = run(tmp_path / "good.npz", "--force", "--external-data")
    assert out.read_bytes() == first
    assert json.loads(out.with_suffix(".json").read_text())["external_data"] is True


def test_validate_lists_every_problem(tmp_path: Path) -> None:
    manifest = tmp_path / "test_manifest.jsonl"
    ids = _small_manifest(manifest)
    ok = [[1.0, 2.0, 3.0]] * 21
    lines = [
        json.dumps({"sample_id": ids[0], "left_to_object": ok, "right_to_object": ok}),
        json.dumps({"sample_id": ids[0], "left_to_object": ok, "right_to_object": ok}),  # duplicate
        json.dumps(
            {"sample_id": ids[1], "left_to_object": ok[:20], "right_to_object": ok}
        ),  # (20, 3)
        json.dumps({"sample_id": ids[2], "left_to_object": ok, "right_to_object": ok}).replace(
            "1.0", "NaN", 1
        ),
        json.dumps(
            {"sample_id": "XXX000/nope_a_b:000000", "left_to_object": ok, "right_to_object": ok}
        ),
        json.dumps({"sample_id": ids[3], "left_to_object": ok, "right_to_object": None}),
        '{"sample_id": "truncated", "left_to_obj',
    ]
    jl = tmp_path / "predictions.jsonl"
    jl.write_text("\n".join(lines) + "\n")
    zp = tmp_path / "s.zip"
    with zipfile.ZipFile(zp, "w") as zf:
        zf.write(jl, "predictions.jsonl")
    for path in (jl, zp):
        rep = validate_submission(path, manifest)
        assert not rep["valid"]
        text = "\n".join(rep["problems"]) + "\n".join(
            e for v in rep["problems_all"].values() for e in v
        )
        for needle in (
            "line 2",
            "duplicate",
            "line 3",
            "(20, 3)",
            "line 4",
            "non-finite",
            "line 7",
            "XXX000/nope_a_b:000000",
            "right_to_object not predicted",
            ids[4],
            ids[5],
        ):
            assert needle in text, (needle, text)
    r = CliRunner().invoke(cli, ["validate", str(zp), "--manifest", str(manifest)])
    assert r.exit_code != 0 and "INVALID" in r.output and "Traceback" not in r.output
    r = CliRunner().invoke(cli, ["validate", str(zp), "--manifest", str(manifest), "--all"])
    assert r.output.count("problem:") >= 8
    # a valid but incomplete submission: warnings only with --allow-incomplete
    jl.unlink()  # written by hand above: the kit never overwrites a file it did not write
    write_rows(
        jl, ids[:5], {h: np.zeros((5, 21, 3)) for h in HANDS}, {h: np.ones(5, bool) for h in HANDS}
    )
    assert not validate_submission(jl, manifest)["valid"]
    r = CliRunner().invoke(
        cli, ["validate", str(jl), "--manifest", str(manifest), "--allow-incomplete"]
    )
    assert r.exit_code == 0 and "warning" in r.output


def test_validate_unsafe_zip(tmp_path: Path) -> None:
    manifest = tmp_path / "test_manifest.jsonl"
    _small_manifest(manifest)
    zp = tmp_path / "evil.zip"
    with zipfile.ZipFile(zp, "w") as zf:
        zf.writestr("../predictions.jsonl", b"{}")
    r = CliRunner().invoke(cli, ["validate", str(zp), "--manifest", str(manifest)])
    assert r.exit_code != 0 and "outside" in r.output and str(zp) in r.output
