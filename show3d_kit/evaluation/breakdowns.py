"""Breakdowns of the official metrics (docs/format.md "The metrics") by object, subject and joint.

Each entry has the top level's structure: ``{"left_to_object": {...},
"right_to_object": {...}, "mean_ade_mm", "mean_recall"}``, computed with the
same formulas (:mod:`show3d_kit.evaluation.metrics`) on the group's frames
(object, subject) or on one joint's errors (joint; recall there is the field's).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from show3d_kit.constants import FIELD_KEYS, HANDS, JOINT_NAMES
from show3d_kit.evaluation.metrics import field_sums, metrics_of_sums, summary

BREAKDOWNS: tuple[str, ...] = ("object", "subject", "joint")


def _entry(per_field: dict[str, dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = dict(per_field)
    out.update(summary(per_field))
    return out


def by_group(
    group_names: np.ndarray,
    has_target: dict[str, np.ndarray],
    predicted_target: dict[str, np.ndarray],
    errors_mm: dict[str, np.ndarray],
) -> dict[str, dict[str, Any]]:
    """Metrics per value of ``group_names`` (one name per label row).

    ``has_target[hand]`` and ``predicted_target[hand]`` are (N,) masks over the
    label rows; ``errors_mm[hand]`` is ``(M, 21)`` for the rows of ``predicted_target`` in order.
    """
    names, codes = np.unique(np.asarray(group_names).astype(str), return_inverse=True)
    sums = {
        hand: field_sums(
            errors_mm[hand], codes[predicted_target[hand]], codes[has_target[hand]], len(names)
        )
        for hand in HANDS
    }
    out: dict[str, dict[str, Any]] = {}
    for g, name in enumerate(names.tolist()):
        if not any(int(sums[h].num_targets[g]) for h in HANDS):
            continue
        out[name] = _entry({FIELD_KEYS[h]: metrics_of_sums(sums[h], g) for h in HANDS})
    return out


def by_joint(
    has_target: dict[str, np.ndarray], errors_mm: dict[str, np.ndarray]
) -> dict[str, dict[str, Any]]:
    """Metrics per joint (:data:`show3d_kit.constants.JOINT_NAMES`), pooled over that joint's errors only."""
    out: dict[str, dict[str, Any]] = {}
    for j, name in enumerate(JOINT_NAMES):
        per_field = {}
        for hand in HANDS:
            s = field_sums(errors_mm[hand][:, j : j + 1])
            s.num_targets = np.asarray([int(has_target[hand].sum())])
            per_field[FIELD_KEYS[hand]] = metrics_of_sums(s)
        out[name] = _entry(per_field)
    return out
