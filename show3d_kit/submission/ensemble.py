"""Weighted averaging of prediction files (the paper's "fixed 50/50 ensemble of two expert systems").

Rules:

- Inputs are anything :func:`~show3d_kit.submission.readers.read_any_predictions`
  reads; they are aligned by ``sample_id`` whatever their row order. The output
  keeps the first file's order.
- All inputs must hold the same set of samples (the message says which are
  missing where) and the same ``frame`` and ``units`` in their metadata.
- Weights are non-negative, one per file, with a positive sum; default equal.
  They are normalised to sum to 1.
- Per sample and hand, the field is the weighted mean over the files that
  predict that hand, with their weights renormalised over those files. The hand
  is predicted when any file with a positive weight predicts it.
- The output's metadata records the inputs (path, sha256, weight, their ``made_by``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from show3d_kit.constants import HANDS
from show3d_kit.errors import KitError
from show3d_kit.provenance import file_sha256
from show3d_kit.submission.predfile import Predictions, make_predictions, save_predictions
from show3d_kit.submission.readers import read_any_predictions


def parse_weights(text: str | None, n: int) -> np.ndarray:
    """``"0.5,0.5"`` -> normalised weights; None -> equal."""
    if text is None or text == "":
        return np.full(n, 1.0 / n)
    try:
        w = np.asarray([float(x) for x in text.split(",")], dtype=np.float64)
    except ValueError:
        raise KitError(f"weights {text!r} are not comma-separated numbers") from None
    return normalise_weights(w, n)


def normalise_weights(weights: Any, n: int) -> np.ndarray:
    w = np.asarray(weights, dtype=np.float64)
    if w.shape != (n,):
        raise KitError(f"{w.size} weights given for {n} prediction files")
    if not np.isfinite(w).all() or (w < 0).any() or w.sum() <= 0:
        raise KitError(f"weights must be finite, non-negative and not all zero, got {w.tolist()}")
    return w / w.sum()


def ensemble_predictions(preds: list[Predictions], weights: Any, names: list[str]) -> Predictions:
    """The weighted ensemble (module docstring) of already loaded predictions."""
    if len(preds) < 1:
        raise KitError("ensemble needs at least one prediction file")
    w = normalise_weights(weights, len(preds))
    base = preds[0]
    for p, name in zip(preds[1:], names[1:]):
        for key in ("frame", "units"):
            if p.metadata.get(key) != base.metadata.get(key):
                raise KitError(
                    f"{key} is {p.metadata.get(key)!r} but {names[0]} has {base.metadata.get(key)!r}; refusing to average",
                    path=name,
                )
    base_ids = pd.Index(base.sample_ids)
    aligned: list[Predictions] = [base]
    for p, name in zip(preds[1:], names[1:]):
        rows = pd.Index(p.sample_ids).get_indexer(base.sample_ids)
        missing = base.sample_ids[rows < 0]
        extra = p.sample_ids[base_ids.get_indexer(p.sample_ids) < 0]
        if missing.size or extra.size:
            parts = []
            if missing.size:
                parts.append(
                    f"lacks {missing.size} samples of {names[0]} (e.g. {str(missing[0])!r})"
                )
            if extra.size:
                parts.append(f"has {extra.size} samples not in {names[0]} (e.g. {str(extra[0])!r})")
            raise KitError("different sample set: " + " and ".join(parts), path=name)
        aligned.append(p.take(rows))
    n = len(base)
    fields: dict[str, np.ndarray] = {}
    masks: dict[str, np.ndarray] = {}
    for hand in HANDS:
        acc = np.zeros((n, 21, 3))
        wsum = np.zeros(n)
        for p, wi in zip(aligned, w):
            if wi == 0:
                continue
            m = p.predicted(hand)
            acc[m] += wi * p.field(hand)[m]
            wsum[m] += wi
        masks[hand] = wsum > 0
        acc[masks[hand]] /= wsum[masks[hand], None, None]
        fields[hand] = acc
    meta = {
        "made_by": "ensemble",
        "frame": base.metadata.get("frame"),
        "units": base.metadata.get("units"),
        "ensemble": {
            "rule": "weighted mean per sample and hand over the files predicting it, weights renormalised",
            "inputs": [
                {"path": name, "weight": float(wi), "made_by": p.metadata.get("made_by")}
                for name, p, wi in zip(names, preds, w)
            ],
        },
    }
    return make_predictions(base.sample_ids, fields, masks, meta)


def ensemble_files(
    paths: list[str | Path], out_path: str | Path, weights: Any = None
) -> Predictions:
    """Read ``paths``, average them (module docstring) and write ``out_path`` (.npz) atomically."""
    if len(paths) < 1:
        raise KitError("ensemble needs at least one prediction file")
    w = (
        np.full(len(paths), 1.0 / len(paths))
        if weights is None
        else normalise_weights(weights, len(paths))
    )
    preds = [read_any_predictions(p) for p in paths]
    result = ensemble_predictions(preds, w, [str(p) for p in paths])
    for entry, p in zip(result.metadata["ensemble"]["inputs"], paths):
        entry["sha256"] = file_sha256(p)
    save_predictions(out_path, result)
    return result
