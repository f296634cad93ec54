"""The kit's prediction .npz: round trip and every check of the reader."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from show3d_kit.errors import KitError
from show3d_kit.submission.predfile import read_predictions, write_predictions

IDS = ["AAA001/mug_x_01:000000", "AAA001/mug_x_01:000012", "AAA001/mug_x_01:000024"]


def _arrays(n: int = 3):
    rng = np.random.default_rng(0)
    fields = {h: rng.normal(0, 50, (n, 21, 3)) for h in ("left", "right")}
    mask = {"left": np.array([True, False, True]), "right": np.ones(n, bool)}
    return fields, mask


def test_roundtrip(tmp_path: Path) -> None:
    fields, mask = _arrays()
    meta = {
        "made_by": "test",
        "variant": "full_jssr",
        "checkpoint_sha256": "ab" * 32,
        "config": {"lr": 1e-4},
    }
    write_predictions(tmp_path / "p.npz", IDS, fields, mask, meta)
    p = read_predictions(tmp_path / "p.npz")
    assert p.sample_ids.tolist() == IDS
    assert (
        p.metadata["frame"] == "world"
        and p.metadata["units"] == "mm"
        and p.metadata["config"] == {"lr": 1e-4}
    )
    assert np.array_equal(p.left_to_object_mm[mask["left"]], fields["left"][mask["left"]])
    assert np.isnan(p.left_to_object_mm[1]).all()  # not predicted -> NaN in the file
    assert p.left_predicted.tolist() == [True, False, True]
    assert p.right_to_object_mm.dtype == np.float64
    assert not list(tmp_path.glob(".*tmp*"))


def test_non_predicted_nan_is_fine_predicted_nan_is_not(tmp_path: Path) -> None:
    fields, mask = _arrays()
    fields["left"][1] = np.nan
    write_predictions(tmp_path / "ok.npz", IDS, fields, mask, {"made_by": "t"})
    fields["left"][0, 3, 1] = np.inf
    with pytest.raises(KitError, match=r"AAA001/mug_x_01:000000.*not finite"):
        write_predictions(tmp_path / "bad.npz", IDS, fields, mask, {"made_by": "t"})
    assert not (tmp_path / "bad.npz").exists()


def _write_raw(path: Path, **override) -> None:
    fields, mask = _arrays()
    arrays = {
        "format": np.asarray("show3d_kit.predictions"),
        "format_version": np.asarray(1),
        "sample_ids": np.asarray(IDS),
        "metadata": np.asarray(json.dumps({"frame": "world", "units": "mm", "made_by": "x"})),
        "left_to_object_mm": fields["left"],
        "right_to_object_mm": fields["right"],
        "left_predicted": mask["left"],
        "right_predicted": mask["right"],
    }
    arrays.update(override)
    arrays = {k: v for k, v in arrays.items() if v is not None}
    np.savez(path, **arrays)


@pytest.mark.parametrize(
    "override,needle",
    [
        ({"left_to_object_mm": np.zeros((3, 20, 3))}, "shape"),
        ({"left_to_object_mm": np.zeros((3, 21, 3), np.float32)}, "float64"),
        ({"right_predicted": np.ones(3, np.int8)}, "bool"),
        ({"sample_ids": np.asarray([IDS[0], IDS[0], IDS[2]])}, "duplicate"),
        (
            {"metadata": np.asarray(json.dumps({"frame": "cam0", "units": "mm", "made_by": "x"}))},
            "world frame",
        ),
        (
            {"metadata": np.asarray(json.dumps({"frame": "world", "units": "m", "made_by": "x"}))},
            "millimetres",
        ),
        ({"metadata": np.asarray("{oops")}, "not JSON"),
        ({"right_predicted": None}, "missing"),
        (
            {
                "sample_ids": np.asarray([], dtype="<U5"),
                "left_to_object_mm": np.zeros((0, 21, 3)),
                "right_to_object_mm": np.zeros((0, 21, 3)),
                "left_predicted": np.zeros(0, bool),
                "right_predicted": np.zeros(0, bool),
            },
            "no predictions",
        ),
    ],
    ids=[
        "shape",
        "dtype",
        "mask-dtype",
        "duplicate",
        "frame",
        "units",
        "meta-json",
        "missing",
        "empty",
    ],
)
def test_reader_rejects(tmp_path: Path, override: dict, needle: str) -> None:
    path = tmp_path / "p.npz"
    _write_raw(path, **override)
    with pytest.raises(KitError, match=needle) as err:
        read_predictions(path)
    assert str(path) in str(err.value)


def test_reader_nan_where_predicted_names_sample(tmp_path: Path) -> None:
    fields, _ = _arrays()
    fields["right"][2, 0, 0] = np.nan
    path = tmp_path / "p.npz"
    _write_raw(path, right_to_object_mm=fields["right"])
    with pytest.raises(KitError, match=r"mug_x_01:000024.*not finite"):
        read_predictions(path)


def test_reader_not_npz(tmp_path: Path) -> None:
    path = tmp_path / "p.npz"
    path.write_text("hello")
    with pytest.raises(KitError, match="not a readable"):
        read_predictions(path)
    with pytest.raises(KitError, match="not found"):
        read_predictions(tmp_path / "nope.npz")


def test_jsonl_suffix_writes_official_rows_and_others_are_refused(tmp_path: Path) -> None:
    from show3d_kit.submission.readers import read_any_predictions

    rng = np.random.default_rng(4)
    fields = {h: rng.normal(0, 40, (len(IDS), 21, 3)) for h in ("left", "right")}
    mask = {h: np.ones(len(IDS), bool) for h in ("left", "right")}
    mask["right"][0] = False
    out = tmp_path / "x.jsonl"
    write_predictions(out, IDS, fields, mask, {"made_by": "t"})
    first = out.read_text().splitlines()[0]
    assert first.startswith('{"sample_id":') and '"right_to_object":null' in first
    back = read_any_predictions(out)
    assert np.array_equal(back.left_to_object_mm, fields["left"])
    assert back.right_predicted.tolist() == mask["right"].tolist()
    with pytest.raises(KitError, match="must end in .npz or .jsonl"):
        write_predictions(tmp_path / "x.csv", IDS, fields, mask, {"made_by": "t"})
    assert not (tmp_path / "x.csv").exists()
