"""Per-joint errors of one prediction set and their breakdowns (by joint, by object, CDF).

The error of a joint is the official per-joint L2 error
(:func:`show3d_kit.evaluation.metrics.joint_errors_mm`, docs/format.md "The metrics"),
over the targets that were predicted. The breakdowns pool both hands' predicted
joints (a joint of the left hand and one of the right hand weigh the same);
the headline columns are the official ones (:func:`~show3d_kit.evaluation.metrics.paper_columns`,
``tab:block-ablation``), recomputed on the evaluation manifest.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from show3d_kit.constants import ACC_THRESHOLDS_MM, FIELD_KEYS, HANDS, JOINT_NAMES, NUM_JOINTS
from show3d_kit.evaluation.metrics import field_metrics, field_sums, joint_errors_mm, paper_columns
from show3d_kit.report.inputs import EvalSet, PredictionSet


@dataclasses.dataclass(frozen=True)
class VariantErrors:
    """Errors of one prediction set: per hand, the eval rows of its predicted targets and their (M, 21) errors."""

    name: str
    rows: dict[str, np.ndarray]
    errors_mm: dict[str, np.ndarray]
    num_targets: dict[str, int]

    def pooled(self) -> np.ndarray:
        """``(M_left + M_right, 21)``: both hands' errors."""
        return np.concatenate([self.errors_mm[h] for h in HANDS], axis=0)


def variant_errors(ev: EvalSet, ps: PredictionSet) -> VariantErrors:
    """Per-joint L2 errors (mm) of ``ps`` on the targets of ``ev`` it predicted."""
    rows, errors, targets = {}, {}, {}
    for hand in HANDS:
        has = ev.has_target[hand]
        r = np.flatnonzero(has & ps.predicted[hand])
        rows[hand] = r
        errors[hand] = joint_errors_mm(ps.fields_mm[hand][r], ev.gt_mm[hand][r]).reshape(
            -1, NUM_JOINTS
        )
        targets[hand] = int(has.sum())
    return VariantErrors(name=ps.name, rows=rows, errors_mm=errors, num_targets=targets)


def headline(ve: VariantErrors) -> dict[str, Any]:
    """The paper's columns (Left, Right, Mean ADE, Acc@10 %) and the recall of each hand."""
    fields = {FIELD_KEYS[h]: field_metrics(ve.errors_mm[h], ve.num_targets[h]) for h in HANDS}
    out = paper_columns(fields)
    for hand in HANDS:
        out[f"{hand}_recall"] = fields[FIELD_KEYS[hand]]["recall"]
    return out


def ade_per_joint(ve: VariantErrors) -> dict[str, Any]:
    """Mean error of each joint (:data:`JOINT_NAMES` order), pooled over both hands and per hand."""

    def means(err: np.ndarray) -> list[float | None]:
        if err.shape[0] == 0:
            return [None] * NUM_JOINTS
        return [float(v) for v in err.mean(axis=0)]

    return {
        "joints": list(JOINT_NAMES),
        "both_mm": means(ve.pooled()),
        **{f"{hand}_mm": means(ve.errors_mm[hand]) for hand in HANDS},
        "num_hands": {hand: int(ve.errors_mm[hand].shape[0]) for hand in HANDS},
    }


def ade_per_object(ev: EvalSet, ve: VariantErrors) -> dict[str, Any]:
    """ADE of each object (``object_alias``), pooled over both hands' predicted joints."""
    aliases = ev.df["object_alias"].to_numpy().astype(str)
    objects = sorted(set(aliases.tolist()))
    group = np.searchsorted(np.asarray(objects), aliases)
    g = len(objects)
    err_sum = np.zeros(g)
    joints = np.zeros(g, dtype=np.int64)
    predicted = np.zeros(g, dtype=np.int64)
    targets = np.zeros(g, dtype=np.int64)
    for hand in HANDS:
        s = field_sums(
            ve.errors_mm[hand],
            group_of_predicted=group[ve.rows[hand]],
            group_of_targets=group[ev.has_target[hand]],
            num_groups=g,
        )
        err_sum += s.error_sum_mm
        joints += s.num_joints
        predicted += s.num_predicted
        targets += s.num_targets
    return {
        "objects": objects,
        "ade_mm": [float(err_sum[i] / joints[i]) if joints[i] else None for i in range(g)],
        "num_predicted_hands": predicted.tolist(),
        "num_target_hands": targets.tolist(),
    }


def error_cdf(ve: VariantErrors, grid_mm: np.ndarray) -> dict[str, Any]:
    """Fraction of pooled predicted joints with error <= each grid value, and a few quantiles."""
    err = np.sort(ve.pooled().reshape(-1))
    n = int(err.size)
    frac = np.searchsorted(err, grid_mm, side="right") / n if n else None
    return {
        "num_joints": n,
        "grid_mm": [float(x) for x in grid_mm],
        "fraction": [float(x) for x in frac] if frac is not None else [None] * len(grid_mm),
        "within_mm": {
            f"{t:g}": (float(np.mean(err <= t)) if n else None) for t in ACC_THRESHOLDS_MM
        },
        "quantiles_mm": {
            f"p{q}": (float(np.quantile(err, q / 100.0)) if n else None)
            for q in (25, 50, 75, 90, 95)
        },
    }
