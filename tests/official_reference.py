"""An independent evaluator with the official starter kit's semantics (read side by side,
never imported): it reads both files as UTF-8 text one line at a time (``\\n``, ``\\r\\n``,
``\\r``), strips each line, skips an empty one and ``json.loads`` the rest as one object; a
field is ``np.asarray(value, dtype=float64)`` and must be N x 3; a sample_id twice is an
error. It walks the reference labels (a prediction without a label is ignored). The tests
compare the kit's ``evaluate`` and its reader with it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

KEYS = ("left_to_object", "right_to_object")


def read_official_like(path: Path) -> dict[str, dict]:
    """``{sample_id: {key: (N, 3) float64 or None}}`` as the official reader reads them;
    raises (ValueError, TypeError, UnicodeDecodeError) where it refuses the file."""
    rows: dict[str, dict] = {}
    with open(path, encoding="utf-8") as fh:
        for line in fh:
            stripped = line.strip()
            if not stripped:
                continue
            raw = json.loads(stripped)
            if not isinstance(raw, dict):
                raise ValueError("not a JSON object")
            sid = raw.get("sample_id")
            if not isinstance(sid, str) or not sid:
                raise ValueError("no sample_id")
            if sid in rows:
                raise ValueError(f"duplicate sample_id {sid}")
            fields = {}
            for key in KEYS:
                value = raw.get(key)
                if value is not None:
                    arr = np.asarray(value, dtype=np.float64)
                    if arr.ndim != 2 or arr.shape[1] != 3:
                        raise ValueError(f"expected an Nx3 array, got {arr.shape}")
                    value = arr
                fields[key] = value
            rows[sid] = fields
    return rows


def official_like(labels_path: Path, pred_path: Path, subjects: set[str] | None = None) -> dict:
    """Walk the labels; look each up among the predictions (the official metrics)."""
    labels = read_official_like(labels_path)
    if subjects:
        labels = {s: r for s, r in labels.items() if s.split("/")[0] in subjects}
    preds = read_official_like(pred_path)
    out = {}
    for key in KEYS:
        errs, targets, predicted = [], 0, 0
        for sid, lab in labels.items():
            if lab.get(key) is None:
                continue
            targets += 1
            p = preds.get(sid, {}).get(key)
            if p is None:
                continue
            predicted += 1
            if p.shape != lab[key].shape:
                raise ValueError(f"prediction shape {p.shape} does not match {lab[key].shape}")
            errs.append(np.linalg.norm(p - lab[key], axis=1))
        e = np.concatenate(errs)
        out[key] = {
            "ade_mm": e.mean(),
            "acc@10mm": (e <= 10).mean(),
            "acc@50mm": (e <= 50).mean(),
            "acc@100mm": (e <= 100).mean(),
            "recall": predicted / targets,
            "num_targets": targets,
        }
    return out
