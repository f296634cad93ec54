"""An independent evaluator with the official starter kit's semantics (read side by side,
never imported): it walks the reference labels (a prediction without a label is ignored),
reading both files one stripped line at a time with ``json.loads``. The tests compare the
kit's ``evaluate`` with it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

KEYS = ("left_to_object", "right_to_object")


def official_like(labels_path: Path, pred_path: Path, subjects: set[str] | None = None) -> dict:
    """Walk the labels; look each up among the predictions (json.loads a stripped line at a time)."""
    labels = [json.loads(s) for s in open(labels_path) if s.strip()]
    if subjects:
        labels = [r for r in labels if r["sample_id"].split("/")[0] in subjects]
    preds = {}
    for s in open(pred_path):
        if s.strip():
            d = json.loads(s.strip())
            preds[d["sample_id"]] = d
    out = {}
    for key in KEYS:
        errs, targets, predicted = [], 0, 0
        for lab in labels:
            if lab.get(key) is None:
                continue
            targets += 1
            p = preds.get(lab["sample_id"], {}).get(key)
            if p is None:
                continue
            predicted += 1
            errs.append(np.linalg.norm(np.asarray(p) - np.asarray(lab[key]), axis=1))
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
