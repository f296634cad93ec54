"""The official reader's and evaluator's semantics, exactly (issue 11), and the kit's one reader of rows.

The official starter kit (read side by side, never imported here): its reader
strips each line and ``json.loads`` it as one object, ignoring other keys; its
evaluator walks the reference labels, so a prediction without a label is
ignored. The independent re-implementation below follows those two rules.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from show3d_kit.cli.main import cli
from show3d_kit.errors import KitError
from show3d_kit.evaluation.evaluate import evaluate
from show3d_kit.submission.frames import read_frame_list
from show3d_kit.submission.jsonl import parse_rows, scan_rows, write_rows
from tests.official_reference import KEYS, official_like
from tests.shared_paths import TEST_MANIFEST

HANDS = ("left", "right")


def _assert_official(result: dict, ref: dict) -> None:
    for key, metrics in ref.items():
        for name, value in metrics.items():
            assert result["fields"][key][name] == pytest.approx(value, abs=1e-6), (key, name)


def _fields(rng: np.random.Generator, n: int) -> dict[str, np.ndarray]:
    return {h: rng.normal(0, 80, (n, 21, 3)) for h in HANDS}


@pytest.mark.skipif(not TEST_MANIFEST.is_file(), reason="the official test manifest is not here")
def test_complete_test_submission_against_labels_without_untargeted_frames(tmp_path: Path) -> None:
    ids = read_frame_list(TEST_MANIFEST).sample_ids
    n = len(ids)
    rng = np.random.default_rng(5)
    gt = _fields(rng, n)
    has = {h: rng.random(n) < 0.8 for h in HANDS}
    keep = has["left"] | has["right"]  # labels.jsonl leaves out frames without a target
    labels = tmp_path / "labels.jsonl"
    write_rows(labels, ids[keep], {h: gt[h][keep] for h in HANDS}, {h: has[h][keep] for h in HANDS})
    pred = tmp_path / "predictions.jsonl"
    noisy = {h: gt[h] + rng.normal(0, 30, (n, 21, 3)) for h in HANDS}
    write_rows(pred, ids, noisy, {h: np.ones(n, bool) for h in HANDS})
    out = tmp_path / "m.json"
    r = CliRunner().invoke(
        cli, ["evaluate", str(pred), "--labels", str(labels), "--by", "none", "--json", str(out)]
    )
    assert r.exit_code == 0, r.output
    ignored = int((~keep).sum())
    assert f"ignored {ignored} of {n} predictions" in r.output
    result = json.loads(out.read_text())
    assert result["ignored_predictions"] == ignored
    _assert_official(result, official_like(labels, pred))
    strict = CliRunner().invoke(cli, ["evaluate", str(pred), "--labels", str(labels), "--strict"])
    assert strict.exit_code == 2 and "unknown sample_id" in strict.output
    with_manifest = CliRunner().invoke(
        cli,
        [
            "evaluate",
            str(pred),
            "--labels",
            str(labels),
            "--strict",
            "--manifest",
            str(TEST_MANIFEST),
        ],
    )
    assert with_manifest.exit_code == 0, with_manifest.output


def _small_set(tmp_path: Path, extra_key: bool = False) -> tuple[Path, Path, np.ndarray]:
    rng = np.random.default_rng(2)
    ids = np.asarray(
        [f"{s}/mug_drinking_0a1b:{12 * k:06d}" for s in ("AAA001", "BBB002") for k in range(8)]
    )
    n = len(ids)
    gt = _fields(rng, n)
    has = {h: rng.random(n) < 0.7 for h in HANDS}
    has["left"][:4] = True
    has["right"][8:12] = True
    keep = has["left"] | has["right"]
    labels = tmp_path / "labels.jsonl"
    write_rows(labels, ids[keep], {h: gt[h][keep] for h in HANDS}, {h: has[h][keep] for h in HANDS})
    pred = tmp_path / "predictions.jsonl"
    lines = []
    for i, sid in enumerate(ids.tolist()):
        row = {"sample_id": sid, **{KEYS[j]: (gt[h][i] + 5).tolist() for j, h in enumerate(HANDS)}}
        if extra_key:
            row["confidence"] = 0.5
        lines.append(json.dumps(row))
    pred.write_text("\n".join(lines) + "\n")
    return labels, pred, ids


def test_one_subjects_labels_and_extra_keys(tmp_path: Path) -> None:
    labels, pred, _ = _small_set(tmp_path, extra_key=True)
    res = evaluate(pred, labels, subjects=("BBB002",))
    _assert_official(res, official_like(labels, pred, {"BBB002"}))
    assert res["ignored_predictions"] == 8 + 8 - res["num_samples_matched"]
    with pytest.raises(KitError, match="no label of subject"):
        evaluate(pred, labels, subjects=("NOPE99",))
    sub = tmp_path / "bbb.jsonl"  # a labels file holding one subject's rows works the same
    sub.write_text("".join(s for s in open(labels) if "BBB002/" in s))
    assert (
        evaluate(pred, sub, by=())["fields"]
        == evaluate(pred, labels, subjects=("BBB002",), by=())["fields"]
    )


def _validate(tmp_path: Path, text: bytes, ids: np.ndarray) -> tuple[int, str]:
    manifest = tmp_path / "manifest.jsonl"
    manifest.write_text(
        "".join(
            json.dumps(
                {
                    "sample_id": s,
                    "subject_id": s.split("/")[0],
                    "scene_id": s.split("/")[1].split(":")[0],
                    "frame_index": int(s.rsplit(":")[1]),
                    "object_alias": "mug",
                }
            )
            + "\n"
            for s in ids.tolist()
        )
    )
    sub = tmp_path / "sub.jsonl"
    sub.write_bytes(text)
    r = CliRunner().invoke(cli, ["validate", str(sub), "--manifest", str(manifest)])
    return r.exit_code, r.output


def test_validate_refuses_what_the_official_reader_refuses(tmp_path: Path) -> None:
    _, pred, ids = _small_set(tmp_path)
    good = pred.read_bytes()
    lines = good.decode().splitlines()
    code, out = _validate(tmp_path, good, ids)
    assert code == 0 and "valid" in out, out
    cases = {
        "bom": ("\ufeff" + good.decode()).encode(),
        "two on one line": ("\n".join([lines[0] + " " + lines[1], *lines[2:]]) + "\n").encode(),
        "multi-line row": (
            "\n".join([lines[0].replace(', "right_to_object"', ',\n"right_to_object"'), *lines[1:]])
            + "\n"
        ).encode(),
    }
    needles = {
        "bom": "byte-order mark",
        "two on one line": "more than one",
        "multi-line row": "several lines",
    }
    for name, text in cases.items():
        with pytest.raises(json.JSONDecodeError):  # the official reader's own rule refuses it too
            for s in text.decode().splitlines():
                if s.strip():
                    json.loads(s.strip())
        code, out = _validate(tmp_path, text, ids)
        assert code == 1 and "INVALID" in out and needles[name] in out, (
            name,
            out,
        )  # a check that ran and failed


@pytest.mark.parametrize(
    "old,new,needle",
    [
        ("[[", "[[true, ", "read it as 1.0"),
        ("[[", '[["1.5", ', "would convert it"),
        ("[[", "[[NaN, ", "non-finite number NaN"),
        ('"right_to_object"', '"left_to_object"', "appears twice"),
    ],
    ids=["boolean", "string", "nan", "duplicate-key"],
)
def test_validate_refuses_what_the_official_reader_takes_quietly(
    tmp_path: Path, old: str, new: str, needle: str
) -> None:
    _, pred, ids = _small_set(tmp_path)
    lines = pred.read_text().splitlines()
    if old == "[[":  # keep the (21, 3) shape: replace the first number
        head, rest = lines[0].split("[[", 1)
        lines[0] = head + new + rest.split(", ", 1)[1]
    else:
        lines[0] = lines[0].replace(old, new)
    code, out = _validate(tmp_path, ("\n".join(lines) + "\n").encode(), ids)
    assert code == 1 and needle in out, out


def test_validate_warns_of_keys_it_does_not_read(tmp_path: Path) -> None:
    _, pred, ids = _small_set(tmp_path, extra_key=True)
    code, out = _validate(tmp_path, pred.read_bytes(), ids)
    assert code == 0 and "unknown key not read" in out and "'confidence' (16 rows" in out, out


@pytest.mark.parametrize(
    "old,new",
    [
        (", [", ", 5["),  # a number in a gap must not merge with its neighbour
        ("], [", "], 5 ["),
        ("[[", "[[, "),  # an empty slot
        ("], [", "[, ]"),
        ('"sample_id"', '"sample_1id"'),
        ('"right_to_object"', '"left_to_object"'),
        ("[[", "[[+"),
        ("[[", "[[NaN, "),
        (":000000", ':0"0000'),
    ],
)
def test_the_reader_refuses_numbers_that_move_or_merge(old: str, new: str) -> None:
    ids = np.asarray([f"AAA001/mug_x_00:{k:06d}" for k in range(3)])
    fields = {h: np.full((3, 21, 3), 12.5) for h in HANDS}
    lines = [
        json.dumps({"sample_id": s, **{k: fields[h][i].tolist() for k, h in zip(KEYS, HANDS)}})
        for i, s in enumerate(ids.tolist())
    ]
    lines[0] = lines[0].replace(old, new, 1)
    data = ("\n".join(lines) + "\n").encode()
    assert scan_rows(data, "x")[1], "the reader must refuse this case"
    with pytest.raises(KitError, match="line 1"):
        parse_rows(data, "x")


def test_a_number_cannot_move_from_one_field_to_another() -> None:
    """One field with a number too many and another with one too few: each field is checked alone."""
    ids = [f"AAA001/mug_x_00:{k:06d}" for k in range(3)]
    field = [[12.5, 12.5, 12.5]] * 21
    rows = [{"sample_id": s, "left_to_object": field, "right_to_object": None} for s in ids]
    lines = [json.dumps(r) for r in rows]
    lines[0] = lines[0].replace("], [", "]7, [", 1)  # a 64th number in the first field
    lines[1] = lines[1].replace("[[12.5, ", "[[, ", 1)  # a 62nd in the second
    data = ("\n".join(lines) + "\n").encode()
    problems = scan_rows(data, "x")[1]
    assert [p.split(": ")[1] for p in problems] == ["line 1", "line 2"], problems
