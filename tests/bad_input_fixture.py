"""The bad-input sweep's shared material: a tiny hand-written mirror (tests/handmade_mirror.py),
its raw.parquet and frame store, a folder of bad files, and the one-error-line assertion."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import torch
from click.testing import CliRunner

from show3d_kit.cli.main import cli
from show3d_kit.constants import HANDS, NUM_JOINTS, make_sample_id
from show3d_kit.submission.jsonl import write_rows
from show3d_kit.submission.predfile import write_predictions
from tests import handmade_mirror as hm

SCENE = hm.SCENES[0]
TRAIN_CONFIG = Path(__file__).resolve().parent.parent / "pipelines" / "train" / "smoke.toml"


def invoke(args: list[object]):
    return CliRunner().invoke(cli, [str(a) for a in args])


def assert_one_error(result, expected: str, exit_code: int = 2) -> str:
    """Exit 2 (bad input; ``exit_code`` 1 where a check ran and failed), exactly one `error:`
    line holding ``expected``, no traceback."""
    assert result.exit_code == exit_code, (result.exit_code, result.output, result.exception)
    assert result.exception is None or isinstance(result.exception, SystemExit), result.exception
    assert "Traceback" not in result.output
    lines = [ln for ln in result.output.splitlines() if ln.lower().startswith("error:")]
    assert len(lines) == 1, result.output
    assert expected in lines[0], (expected, lines[0])
    return lines[0]


def corrupt_deflate(path: Path) -> None:
    """Overwrite bytes in the middle of the first member's deflate stream."""
    data = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as zf:
        info = zf.infolist()[0]
    start = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra)
    mid = start + info.compress_size // 2
    data[mid : mid + 64] = bytes(range(64))
    path.write_bytes(bytes(data))


def build_kit(base: Path) -> dict[str, Path]:
    """The tiny mirror, its raw.parquet and store, and a folder of bad files, under ``base``."""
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
    torch.save({"format": "show3d-kit-checkpoint", "version": 1}, files / "tag_only.pt")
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
    corrupt_deflate(files / "deflate.zip")
    write_predictions(files / "plain.npz", ids, fields, masks, {"variant": "x"})
    with zipfile.ZipFile(files / "plain.npz") as src:
        members = {i.filename: src.read(i) for i in src.infolist()}
    with zipfile.ZipFile(files / "deflate.npz", "w", zipfile.ZIP_DEFLATED) as dst:
        for name in sorted(members, key=lambda n: -len(members[n])):
            dst.writestr(name, members[name])
    corrupt_deflate(files / "deflate.npz")
    with np.load(files / "plain.npz") as npz:
        arrays = {k: npz[k] for k in npz.files}
    for name, version in (("version_text", np.asarray("1")), ("version_float", np.asarray(1.5))):
        np.savez(files / f"{name}.npz", **{**arrays, "format_version": version})
    digits = "9" * 5000  # more digits than Python parses as an int (ValueError)
    row = {"sample_id": "x", "subject_id": hm.SUBJECT, "scene_id": SCENE, "object_alias": hm.ALIAS}
    (files / "huge_int.jsonl").write_text(json.dumps(row)[:-1] + f', "frame_index": {digits}}}\n')
    (files / "float_frame.jsonl").write_text(json.dumps({**row, "frame_index": 1.5}) + "\n")
    for name, fi in (("text_frame", "6"), ("bool_frame", True), ("long_frame", 10**30)):
        sid = make_sample_id(hm.SUBJECT, SCENE, 1 if fi is True else 6)
        doc = {**row, "sample_id": sid, "frame_index": fi}
        (files / f"{name}.jsonl").write_text(json.dumps(doc) + "\n")
    return {"mirror": mirror, "raw": raw, "store": store, "files": files, "base": base}


def run_template(template: str, kit: dict[str, Path]) -> object:
    """Run a command line written with {mirror}, {raw}, {store}, {files}, {base}, {train_config}."""
    args = template.format(**kit, train_config=TRAIN_CONFIG).split()
    return invoke(args)
