"""ensemble: alignment by sample_id, weights, the partial-hand rule, refusals."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from show3d_kit.cli.main import cli
from show3d_kit.errors import KitError
from show3d_kit.submission.ensemble import ensemble_files
from show3d_kit.submission.predfile import read_predictions, write_predictions

N = 8
IDS = np.asarray([f"AAA001/mug_x_01:{12 * i:06d}" for i in range(N)])


def _write(path: Path, seed: int, order=None, meta=None, mask=None) -> dict:
    rng = np.random.default_rng(seed)
    fields = {h: rng.normal(0, 50, (N, 21, 3)) for h in ("left", "right")}
    masks = mask or {h: np.ones(N, bool) for h in ("left", "right")}
    order = np.arange(N) if order is None else np.asarray(order)
    write_predictions(
        path,
        IDS[order],
        {h: f[order] for h, f in fields.items()},
        {h: m[order] for h, m in masks.items()},
        meta or {"made_by": f"seed{seed}"},
    )
    return fields


def test_self_ensemble_is_identity(tmp_path: Path) -> None:
    _write(tmp_path / "a.npz", 1)
    e = ensemble_files([tmp_path / "a.npz", tmp_path / "a.npz"], tmp_path / "e.npz")
    a = read_predictions(tmp_path / "a.npz")
    assert np.array_equal(e.left_to_object_mm, a.left_to_object_mm)
    assert np.array_equal(
        read_predictions(tmp_path / "e.npz").right_to_object_mm, a.right_to_object_mm
    )


def test_weights_one_zero_give_first_and_row_order_does_not_matter(tmp_path: Path) -> None:
    fa = _write(tmp_path / "a.npz", 1)
    fb = _write(tmp_path / "b.npz", 2, order=np.random.default_rng(0).permutation(N))
    r = CliRunner().invoke(
        cli,
        [
            "ensemble",
            str(tmp_path / "a.npz"),
            str(tmp_path / "b.npz"),
            "--input-weights",
            "1,0",
            "--out",
            str(tmp_path / "e.npz"),
        ],
    )
    assert r.exit_code == 0, r.output
    e = read_predictions(tmp_path / "e.npz")
    assert np.array_equal(e.left_to_object_mm, fa["left"])
    e2 = ensemble_files([tmp_path / "a.npz", tmp_path / "b.npz"], tmp_path / "e2.npz", [0.25, 0.75])
    assert e2.sample_ids.tolist() == IDS.tolist()
    assert np.allclose(e2.right_to_object_mm, 0.25 * fa["right"] + 0.75 * fb["right"])
    inputs = e2.metadata["ensemble"]["inputs"]
    assert [i["weight"] for i in inputs] == [0.25, 0.75]
    assert all(len(i["sha256"]) == 64 for i in inputs)


def test_partial_hands_renormalise(tmp_path: Path) -> None:
    mask_b = {"left": np.ones(N, bool), "right": np.ones(N, bool)}
    mask_b["left"][3] = False
    mask_a = {"left": np.ones(N, bool), "right": np.ones(N, bool)}
    mask_a["right"][5] = False
    mask_b["right"][5] = False
    fa = _write(tmp_path / "a.npz", 1, mask=mask_a)
    fb = _write(tmp_path / "b.npz", 2, mask=mask_b)
    e = ensemble_files([tmp_path / "a.npz", tmp_path / "b.npz"], tmp_path / "e.npz", [0.5, 0.5])
    assert np.array_equal(e.left_to_object_mm[3], fa["left"][3])  # only a predicts it: its value
    assert np.allclose(e.left_to_object_mm[2], 0.5 * (fa["left"][2] + fb["left"][2]))
    assert e.left_predicted.all()
    assert not e.right_predicted[5] and e.right_predicted.sum() == N - 1


def test_refusals(tmp_path: Path) -> None:
    _write(tmp_path / "a.npz", 1)
    # A file claiming another frame (written by hand: the writer itself refuses it).
    with np.load(tmp_path / "a.npz") as z:
        arrays = dict(z)
    arrays["metadata"] = np.asarray(json.dumps({"frame": "world", "units": "mm", "made_by": "x"}))
    np.savez(tmp_path / "same.npz", **arrays)
    from show3d_kit.submission.ensemble import ensemble_predictions

    a = read_predictions(tmp_path / "a.npz")
    b = read_predictions(tmp_path / "same.npz")
    object.__setattr__(b, "metadata", {**b.metadata, "frame": "cam0"})
    with pytest.raises(KitError, match="frame is 'cam0'"):
        ensemble_predictions([a, b], [0.5, 0.5], ["a.npz", "b.npz"])
    # Different sample sets, named.
    fewer = tmp_path / "fewer.npz"
    write_predictions(
        fewer,
        IDS[:-1],
        {h: np.zeros((N - 1, 21, 3)) for h in ("left", "right")},
        {h: np.ones(N - 1, bool) for h in ("left", "right")},
        {"made_by": "x"},
    )
    r = CliRunner().invoke(
        cli, ["ensemble", str(tmp_path / "a.npz"), str(fewer), "--out", str(tmp_path / "e.npz")]
    )
    assert (
        r.exit_code != 0
        and "different sample set" in r.output
        and IDS[-1] in r.output
        and "Traceback" not in r.output
    )
    assert not (tmp_path / "e.npz").exists()
    r = CliRunner().invoke(
        cli,
        [
            "ensemble",
            str(tmp_path / "a.npz"),
            "--input-weights",
            "1,2",
            "--out",
            str(tmp_path / "e.npz"),
        ],
    )
    assert r.exit_code != 0 and "weights" in r.output
