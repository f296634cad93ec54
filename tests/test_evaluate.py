"""evaluate / labels / baseline: file formats, an independent re-implementation, bad input via the CLI."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from show3d_kit.cli.main import cli
from show3d_kit.constants import make_sample_id
from show3d_kit.data.schema import write_manifest
from show3d_kit.errors import KitError
from show3d_kit.evaluation.evaluate import evaluate
from show3d_kit.evaluation.reference_labels import read_labels, split_sample_ids, write_labels
from show3d_kit.submission.jsonl import write_rows
from show3d_kit.submission.predfile import write_predictions
from tests.official_reference import official_like

HANDS = ("left", "right")


def make_frames(n_scenes: int = 2, per_scene: int = 6) -> list[tuple[str, str, int]]:
    out = []
    for s in range(n_scenes):
        subject = ["AAA001", "BBB002"][s % 2]
        scene = ["mug_drinking_0a1b", "vase_moving_9f9f"][s % 2] + f"{s}"
        out += [(subject, scene, 12 * k) for k in range(per_scene)]
    return out


def make_manifest(
    path: Path, frames: list[tuple[str, str, int]], fields: dict, has: dict, kind: str = "eval"
) -> None:
    """A minimal valid parquet manifest of ``kind`` with the given labels."""
    n = len(frames)
    eye = np.eye(4).reshape(-1)
    cols: dict = {
        "sample_id": [make_sample_id(*f) for f in frames],
        "subject_id": [f[0] for f in frames],
        "scene_id": [f[1] for f in frames],
        "object_alias": [f[1].split("_")[0] for f in frames],
        "frame_index": [f[2] for f in frames],
        "is_untracked": [False] * n,
        "object_confidence": [0.9] * n,
        "object_R_world_from_object": [np.eye(3).reshape(-1)] * n,
        "object_t_world_mm": [np.zeros(3)] * n,
        "clip_id": [f"{f[0]}/{f[1]}#0" for f in frames],
    }
    for cam in ("cam0", "cam1"):
        cols.update(
            {
                f"{cam}_fx_px": [500.0] * n,
                f"{cam}_fy_px": [500.0] * n,
                f"{cam}_cx_px": [512.0] * n,
                f"{cam}_cy_px": [640.0] * n,
                f"{cam}_width_px": [1024] * n,
                f"{cam}_height_px": [1280] * n,
                f"{cam}_T_world_from_cam_mm": [eye] * n,
                f"{cam}_is_synthesized": [False] * n,
            }
        )
    for h in HANDS:
        cols[f"{h}_confidence"] = [0.9] * n
        cols[f"{h}_landmarks_world_mm"] = [np.zeros(63)] * n
        cols[f"{h}_to_object_mm"] = [
            fields[h][i].reshape(-1) if has[h][i] else None for i in range(n)
        ]
    df = pd.DataFrame(cols)
    write_manifest(df, path, kind, view_rule="headset0")


@pytest.fixture()
def data(tmp_path: Path) -> dict:
    rng = np.random.default_rng(3)
    frames = make_frames()
    n = len(frames)
    ids = np.asarray([make_sample_id(*f) for f in frames])
    gt = {h: rng.normal(0, 50, (n, 21, 3)) for h in HANDS}
    has = {h: rng.random(n) < 0.8 for h in HANDS}
    has["left"][0] = True
    has["right"][0] = False
    has["left"][1] = has["right"][1] = False  # a frame of the manifest without any target
    pred = {h: gt[h] + rng.normal(0, 15, (n, 21, 3)) for h in HANDS}
    mask = {h: rng.random(n) < 0.9 for h in HANDS}
    manifest = tmp_path / "eval.parquet"
    make_manifest(manifest, frames, gt, has)
    labels_jsonl = tmp_path / "labels.jsonl"
    write_labels(manifest, labels_jsonl)
    npz = tmp_path / "p.npz"
    write_predictions(npz, ids, pred, mask, {"made_by": "test"})
    jl = tmp_path / "predictions.jsonl"
    write_rows(jl, ids, pred, mask)
    zp = tmp_path / "sub.zip"
    with zipfile.ZipFile(zp, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.write(jl, "predictions.jsonl")
    return dict(
        tmp=tmp_path,
        ids=ids,
        gt=gt,
        has=has,
        pred=pred,
        mask=mask,
        manifest=manifest,
        labels=labels_jsonl,
        npz=npz,
        jsonl=jl,
        zip=zp,
        frames=frames,
    )


def test_all_formats_agree_with_reference(data: dict) -> None:
    ref = official_like(data["labels"], data["jsonl"])
    assert (
        evaluate(data["npz"], data["manifest"], manifest=None)["fields"]["left_to_object"][
            "num_targets"
        ]
        > 0
    )
    results = [
        evaluate(p, lab, manifest=data["manifest"])
        for p in (data["npz"], data["jsonl"], data["zip"])
        for lab in (data["manifest"], data["labels"])
    ]
    for res in results:
        for key, expect in ref.items():
            for name, v in expect.items():
                assert res["fields"][key][name] == pytest.approx(v, abs=1e-6), (key, name)
        assert res["fields"] == results[0]["fields"]
        assert res["by_object"] == results[0]["by_object"]
    assert set(results[0]["by_object"]) == {"mug", "vase"}
    assert set(results[0]["by_subject"]) == {"AAA001", "BBB002"}
    assert len(results[0]["by_joint"]) == 21
    assert results[0]["acc_m_s2"] > 0


def test_labels_roundtrip_exact(data: dict) -> None:
    lab = read_labels(data["labels"])
    idx = {s: i for i, s in enumerate(data["ids"].tolist())}
    rows = np.asarray([idx[s] for s in lab.sample_ids.tolist()])
    for h in HANDS:
        assert (lab.has_target[h] == data["has"][h][rows]).all()
        m = lab.has_target[h]
        assert np.array_equal(
            lab.fields_mm[h][m], data["gt"][h][rows][m]
        )  # repr round-trips float64
    # one line per frame with at least one target
    n_lines = sum(1 for _ in open(data["labels"]))
    assert n_lines == int((data["has"]["left"] | data["has"]["right"]).sum())


def test_json_output_keys(data: dict) -> None:
    out = data["tmp"] / "m.json"
    r = CliRunner().invoke(
        cli, ["evaluate", str(data["npz"]), "--labels", str(data["manifest"]), "--json", str(out)]
    )
    assert r.exit_code == 0, r.output
    res = json.loads(out.read_text())
    assert set(res["fields"]) == {"left_to_object", "right_to_object"}
    assert set(res["fields"]["left_to_object"]) == {
        "ade_mm",
        "acc@10mm",
        "acc@50mm",
        "acc@100mm",
        "recall",
        "num_targets",
        "num_predicted",
    }
    for k in (
        "mean_ade_mm",
        "mean_recall",
        "paper",
        "acc_m_s2",
        "by_object",
        "by_subject",
        "by_joint",
    ):
        assert k in res
    assert "ADE mm" in r.output


def test_baselines(data: dict) -> None:
    runner = CliRunner()
    for kind in ("zeros", "train-mean"):
        out = data["tmp"] / f"{kind}.npz"
        r = runner.invoke(
            cli,
            [
                "baseline",
                "--kind",
                kind,
                "--train",
                str(data["manifest"]),
                "--manifest",
                str(data["manifest"]),
                "--out",
                str(out),
            ],
        )
        assert r.exit_code == 0, r.output
        res = evaluate(out, data["manifest"])
        for f in res["fields"].values():
            assert f["recall"] == 1.0
    zeros = evaluate(data["tmp"] / "zeros.npz", data["manifest"])
    m = data["has"]["left"]
    expect = np.linalg.norm(data["gt"]["left"][m], axis=-1).mean()
    assert zeros["fields"]["left_to_object"]["ade_mm"] == pytest.approx(expect)
    mean = evaluate(data["tmp"] / "train-mean.npz", data["manifest"])
    mu = data["gt"]["left"][m].mean(axis=0)
    assert mean["fields"]["left_to_object"]["ade_mm"] == pytest.approx(
        np.linalg.norm(data["gt"]["left"][m] - mu, axis=-1).mean()
    )


# --------------------------------------------------------------------------
# bad input: one clear line naming the file, non-zero exit, no traceback
# --------------------------------------------------------------------------


def _row(sid: str, left="ok", right=None) -> str:
    field = [[1.0, 2.0, 3.0]] * 21
    d = {
        "sample_id": sid,
        "left_to_object": field if left == "ok" else left,
        "right_to_object": right,
    }
    return json.dumps(d)


def _run_eval(pred: Path, labels: Path, *extra: str) -> tuple[int, str]:
    r = CliRunner().invoke(cli, ["evaluate", str(pred), "--labels", str(labels), *extra])
    return r.exit_code, r.output


def _assert_clean_failure(code: int, output: str, name: str, *needles: str) -> None:
    assert code != 0
    assert "Traceback" not in output
    lines = [line for line in output.strip().splitlines() if line]
    assert len(lines) == 1, output
    assert name in lines[0], output
    for needle in needles:
        assert needle in lines[0], output


@pytest.mark.parametrize(
    "content,needle",
    [
        (lambda ids: _row(ids[0]).replace("1.0", "NaN", 1) + "\n", "non-finite"),
        (lambda ids: _row(ids[0]).replace("1.0", "Infinity", 1) + "\n", "non-finite"),
        (lambda ids: _row(ids[0], left=[[1.0, 2.0, 3.0]] * 20) + "\n", "(20, 3)"),
        (lambda ids: _row(ids[0]) + "\n" + _row(ids[0]) + "\n", "duplicate"),
        (lambda ids: _row(ids[0]) + "\n" + _row(ids[1])[:-40] + "\n", "line 2"),
        (lambda ids: "", "empty"),
        (
            lambda ids: _row(ids[0]) + "\n" + _row("AAA001/mug_x_00:999999") + "\n",
            "unknown sample_id",
        ),
        (lambda ids: _row("ZZZ999/other_scene_00:000000") + "\n", "another split"),
    ],
    ids=["nan", "inf", "shape20", "duplicate", "truncated", "empty", "unknown", "other-split"],
)
def test_bad_jsonl(data: dict, content, needle: str) -> None:
    bad = data["tmp"] / "bad.jsonl"
    bad.write_text(content(data["ids"].tolist()))
    code, out = _run_eval(
        bad, data["labels"], *(["--strict"] if needle == "unknown sample_id" else [])
    )
    _assert_clean_failure(code, out, str(bad), needle)


def test_zip_without_root_member(data: dict) -> None:
    zp = data["tmp"] / "nested.zip"
    with zipfile.ZipFile(zp, "w") as zf:
        zf.write(data["jsonl"], "sub/predictions.jsonl")
    _assert_clean_failure(*_run_eval(zp, data["labels"]), str(zp), "root")


@pytest.mark.parametrize("member", ["../x", "/abs/predictions.jsonl", "a/../../x"])
def test_zip_member_outside(data: dict, member: str) -> None:
    zp = data["tmp"] / "evil.zip"
    with zipfile.ZipFile(zp, "w") as zf:
        zf.write(data["jsonl"], "predictions.jsonl")
        zf.writestr(zipfile.ZipInfo(member), b"x")
    _assert_clean_failure(*_run_eval(zp, data["labels"]), str(zp), "outside")


def test_zip_bomb(data: dict) -> None:
    zp = data["tmp"] / "bomb.zip"
    with zipfile.ZipFile(zp, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("predictions.jsonl", b" " * (20 << 20))  # 20 MiB of spaces: ratio ~1000:1
    _assert_clean_failure(*_run_eval(zp, data["labels"]), str(zp), "zip bomb")


def test_zip_bomb_declared_size(data: dict) -> None:
    from show3d_kit.errors import KitError
    from show3d_kit.submission.zipfile_safe import read_submission_member

    with pytest.raises(KitError, match="exceeds the limit"):
        read_submission_member(data["zip"], max_bytes=100)


def test_bad_npz(data: dict) -> None:
    bad = data["tmp"] / "bad.npz"
    bad.write_bytes(b"not a zip")
    _assert_clean_failure(*_run_eval(bad, data["labels"]), str(bad))


def test_prediction_for_manifest_frame_without_target_is_fine(data: dict) -> None:
    # Frame 0 has no right target; frames without any target are in the parquet manifest only.
    res = evaluate(data["npz"], data["manifest"])
    assert res["num_samples"] == len(data["ids"])
    with pytest.raises(Exception, match="unknown sample_id"):
        evaluate(data["npz"], data["labels"], strict=True)
    res2 = evaluate(data["npz"], data["labels"], manifest=data["manifest"], strict=True)
    assert res2["fields"] == res["fields"]
    res3 = evaluate(data["npz"], data["labels"])  # the official rule: ignored, counted
    assert res3["fields"] == res["fields"]
    assert res3["ignored_predictions"] == 1 and res["ignored_predictions"] == 0


def test_labels_edited_in_place_are_read_anew(data: dict) -> None:
    """No parsed-labels cache (issue 20): labels edited in place, with their size and mtime
    put back, give the edited file's scores, as the official evaluator would."""
    import os

    labels = data["labels"]
    before = evaluate(data["jsonl"], labels, by=())["fields"]
    stat = labels.stat()
    text = labels.read_text()
    row = json.loads(text.splitlines()[0])
    key = "left_to_object" if row["left_to_object"] is not None else "right_to_object"
    old = json.dumps(row[key][0][0])
    at = 1 if old.startswith("-") else 0  # its first digit, another non-zero one: same size
    new = old[:at] + ("9" if old[at] != "9" else "8") + old[at + 1 :]
    labels.write_text(text.replace(old, new, 1))
    os.utime(labels, ns=(stat.st_atime_ns, stat.st_mtime_ns))
    assert labels.stat().st_size == stat.st_size
    after = evaluate(data["jsonl"], labels, by=())["fields"]
    assert after != before
    ref = official_like(labels, data["jsonl"])
    for k, metrics in ref.items():
        for name, value in metrics.items():
            assert after[k][name] == pytest.approx(value, abs=1e-9), (k, name)


def test_sample_ids_split_as_python_slices_them() -> None:
    """``split_sample_ids`` cuts each id as Python's ``str.partition`` would, non-ASCII
    subjects and scenes of different lengths included (its slicing needs no numpy 2.3)."""
    ids = [
        "SUB000/ball0_play_0000:000174",
        "X/y:000001",
        "Zoë/tasse€_𝄞:1234567",
        "a_much_longer_subject_name/s:000042",
    ]
    subject, scene, frame = split_sample_ids(np.asarray(ids), "ids")
    for i, sid in enumerate(ids):
        head, _, digits = sid.rpartition(":")
        subj, _, scn = head.partition("/")
        assert (subject[i], scene[i], frame[i]) == (subj, scn, int(digits))
    with pytest.raises(KitError, match="'A/b:12'"):
        split_sample_ids(np.asarray(["X/y:000001", "A/b:12"]), "ids")
    for bad in ("/y:000001", "X/:000001", "X:000001", "X/y000001", "X/y:00001x"):
        with pytest.raises(KitError, match="is not '<subject>/<scene>:<frame, 6 digits>'"):
            split_sample_ids(np.asarray(["X/y:000001", bad]), "ids")
    with pytest.raises(KitError, match="'X/y:z:000001' has more than one ':'"):
        split_sample_ids(np.asarray(["X/y:z:000001"]), "ids")
    subject, scene, frame = split_sample_ids(np.zeros(0, dtype=str), "ids")
    assert subject.shape == scene.shape == frame.shape == (0,) and frame.dtype == np.int64
