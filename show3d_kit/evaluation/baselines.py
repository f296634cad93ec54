"""Reference predictors (docs/format.md "Reference numbers": zeros, the train-mean field).

- ``zeros``: every field is 0 (both hands, every frame);
- ``train-mean``: per hand and per joint, the mean of the training manifest's
  world-frame fields over its targets, the same for every frame.

Both hands are always predicted. The frames are those of a test manifest
(``.jsonl``) or of any parquet manifest.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from show3d_kit.constants import HANDS, NUM_JOINTS
from show3d_kit.data.schema import LABELLED_KINDS, labels_of, read_manifest
from show3d_kit.errors import KitError
from show3d_kit.provenance import file_sha256
from show3d_kit.submission.frames import read_frame_list
from show3d_kit.submission.predfile import Predictions, write_predictions

BASELINE_KINDS: tuple[str, ...] = ("zeros", "train-mean")
#: The row name of each baseline in tables and plots.
BASELINE_ROW_NAMES: dict[str, str] = {
    "zeros": "Zeros (reference)",
    "train-mean": "Training mean (reference)",
}


def baseline_key(kind: str) -> str:
    """A baseline's name in file names and table keys (``zeros``, ``train_mean``)."""
    return kind.replace("-", "_")


def baseline_variant(kind: str) -> str:
    """The ``variant`` a baseline's prediction file carries (``baseline_zeros``, ...)."""
    return f"baseline_{baseline_key(kind)}"


def train_mean_fields_mm(train_path: str | Path) -> dict[str, np.ndarray]:
    """``{hand: (21, 3)}``: the mean training field of each hand and joint, world mm."""
    df = read_manifest(train_path, LABELLED_KINDS)
    out: dict[str, np.ndarray] = {}
    for hand, (field, has) in labels_of(df).items():
        if not has.any():
            raise KitError(f"no {hand} target in the training manifest", path=train_path)
        out[hand] = field[has].mean(axis=0)
    return out


def write_baseline(
    kind: str, manifest_path: str | Path, out_path: str | Path, train_path: str | Path | None = None
) -> Predictions:
    """Write the ``kind`` baseline's predictions for the frames of ``manifest_path`` to ``out_path`` (.npz)."""
    if kind not in BASELINE_KINDS:
        raise KitError(f"unknown baseline {kind!r}; expected one of {', '.join(BASELINE_KINDS)}")
    frames = read_frame_list(manifest_path)
    n = len(frames)
    meta: dict = {
        "made_by": f"baseline:{kind}",
        "variant": baseline_variant(kind),
        "manifest": {"path": str(manifest_path), "sha256": file_sha256(manifest_path)},
    }
    if kind == "zeros":
        per_hand = {h: np.zeros((NUM_JOINTS, 3)) for h in HANDS}
    else:
        if train_path is None:
            raise KitError("the train-mean baseline needs --train TRAIN.parquet")
        per_hand = train_mean_fields_mm(train_path)
        meta["train"] = {"path": str(train_path), "sha256": file_sha256(train_path)}
    fields = {h: np.broadcast_to(per_hand[h], (n, NUM_JOINTS, 3)).copy() for h in HANDS}
    masks = {h: np.ones(n, dtype=bool) for h in HANDS}
    return write_predictions(out_path, frames.sample_ids, fields, masks, meta)


def write_reference_baselines(
    eval_manifest: str | Path, train_manifest: str | Path, out_dir: Path
) -> dict[str, Path]:
    """Every baseline's predictions for the frames of ``eval_manifest``, written to
    ``out_dir/<baseline_key>.npz``; ``kind -> path``, in :data:`BASELINE_KINDS` order."""
    paths: dict[str, Path] = {}
    for kind in BASELINE_KINDS:
        paths[kind] = out_dir / f"{baseline_key(kind)}.npz"
        write_baseline(kind, eval_manifest, paths[kind], train_path=train_manifest)
    return paths
