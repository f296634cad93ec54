"""The official metrics (docs/format.md "The metrics"), in one place.

Per field (``left_to_object``, ``right_to_object``), over the frames that have a
target for that hand:

- ``ade_mm``: sum of the per-joint L2 errors / number of joints, over the targets
  that were predicted (a mean pooled over joints, not a mean of per-frame means);
- ``acc@10mm``, ``acc@50mm``, ``acc@100mm``: fraction of those joints with error
  <= the threshold (:data:`show3d_kit.constants.ACC_THRESHOLDS_MM`);
- ``recall``: predicted targets / targets;
- ``mean_ade_mm``, ``mean_recall``: unweighted mean over the fields that have a value.

A field without targets has no values (``None``); a field with targets of which
none was predicted has recall 0 and no ADE. The paper's Table 1 columns
(:func:`paper_columns`) and the starter kit's temporal ACC
(:func:`temporal_acc_sums`) are here too.

Everything is computed from *sums* (error sum, joint count, joints within each
threshold, predicted targets, targets), so a breakdown by group is the same
formula on the group's sums.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from show3d_kit.constants import ACC_THRESHOLDS_MM, FIELD_KEYS, HANDS, MM_PER_M, VIDEO_FPS


def acc_key(threshold_mm: float) -> str:
    """``acc@10mm`` for 10.0."""
    return f"acc@{threshold_mm:g}mm"


ACC_KEYS: tuple[str, ...] = tuple(acc_key(t) for t in ACC_THRESHOLDS_MM)


def joint_errors_mm(pred_mm: np.ndarray, gt_mm: np.ndarray) -> np.ndarray:
    """``(M, 21)`` L2 error of every joint, mm."""
    diff = np.asarray(pred_mm, dtype=np.float64) - np.asarray(gt_mm, dtype=np.float64)
    return np.sqrt(np.einsum("...k,...k->...", diff, diff))


@dataclasses.dataclass
class FieldSums:
    """The sums behind one field's metrics, for ``G`` groups (arrays of shape ``(G,)``)."""

    error_sum_mm: np.ndarray
    num_joints: np.ndarray
    within: dict[float, np.ndarray]
    num_predicted: np.ndarray
    num_targets: np.ndarray


def field_sums(
    errors_mm: np.ndarray,
    group_of_predicted: np.ndarray | None = None,
    group_of_targets: np.ndarray | None = None,
    num_groups: int = 1,
) -> FieldSums:
    """Sums of ``errors_mm`` (``(M, J)``: the errors of the predicted targets) by group.

    ``group_of_predicted`` (M,) gives each predicted target's group and
    ``group_of_targets`` (T,) each target's, in ``0..num_groups-1``. Without
    them there is one group; set ``num_targets`` of the result yourself then
    (as :func:`field_metrics` does).
    """
    errors_mm = np.asarray(errors_mm, dtype=np.float64)
    m, j = errors_mm.shape
    gp = (
        np.zeros(m, dtype=np.int64)
        if group_of_predicted is None
        else np.asarray(group_of_predicted, dtype=np.int64)
    )
    gt = (
        np.zeros(0, dtype=np.int64)
        if group_of_targets is None
        else np.asarray(group_of_targets, dtype=np.int64)
    )
    g = num_groups
    return FieldSums(
        error_sum_mm=np.bincount(gp, weights=errors_mm.sum(axis=1), minlength=g),
        num_joints=np.bincount(gp, minlength=g) * j,
        within={
            t: np.bincount(gp, weights=(errors_mm <= t).sum(axis=1), minlength=g)
            for t in ACC_THRESHOLDS_MM
        },
        num_predicted=np.bincount(gp, minlength=g),
        num_targets=np.bincount(gt, minlength=g),
    )


def metrics_of_sums(s: FieldSums, g: int = 0) -> dict[str, Any]:
    """One field's metrics (the keys of the module docstring) for group ``g``."""
    nj = int(s.num_joints[g])
    nt = int(s.num_targets[g])
    npred = int(s.num_predicted[g])
    out: dict[str, Any] = {"ade_mm": float(s.error_sum_mm[g] / nj) if nj else None}
    for t, key in zip(ACC_THRESHOLDS_MM, ACC_KEYS):
        out[key] = float(s.within[t][g] / nj) if nj else None
    out["recall"] = float(npred / nt) if nt else None
    out["num_targets"] = nt
    out["num_predicted"] = npred
    return out


def field_metrics(errors_mm: np.ndarray, num_targets: int) -> dict[str, Any]:
    """Metrics of one field from the ``(M, 21)`` errors of its predicted targets and its target count."""
    s = field_sums(errors_mm)
    s.num_targets = np.asarray([int(num_targets)])
    return metrics_of_sums(s)


def _mean_of(values: list[float | None]) -> float | None:
    have = [v for v in values if v is not None]
    return float(np.mean(have)) if have else None


def summary(fields: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """``mean_ade_mm`` and ``mean_recall``: unweighted means over the fields that have a value."""
    return {
        "mean_ade_mm": _mean_of([f["ade_mm"] for f in fields.values()]),
        "mean_recall": _mean_of([f["recall"] for f in fields.values()]),
    }


def paper_columns(fields: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The JSSR paper's Table 1 columns (tab:block-ablation): Left, Right, Mean ADE (mm), Acc@10 (%).

    Mean ADE is the unweighted mean of the two fields' ADE (as ``mean_ade_mm``;
    the paper's rows satisfy Mean = (Left + Right) / 2). Acc@10 is pooled over
    both hands' predicted joints: joints within 10 mm / all predicted joints, in %.
    """
    left, right = fields[FIELD_KEYS["left"]], fields[FIELD_KEYS["right"]]
    key10 = acc_key(10.0)
    joints = 0
    within = 0.0
    for f in (left, right):
        if f["ade_mm"] is not None:
            nj = f["num_predicted"] * 21
            joints += nj
            within += f[key10] * nj
    return {
        "left_ade_mm": left["ade_mm"],
        "right_ade_mm": right["ade_mm"],
        "mean_ade_mm": _mean_of([left["ade_mm"], right["ade_mm"]]),
        "acc@10_percent": 100.0 * within / joints if joints else None,
    }


def temporal_acc_sums(
    recording: np.ndarray,
    frame_index: np.ndarray,
    field_mm: np.ndarray,
    mask: np.ndarray,
    fps: float = VIDEO_FPS,
) -> tuple[float, int]:
    """``(sum of |a| in m/s^2, count)`` of the temporal ACC of one hand's field (docs/format.md "The metrics").

    The frames of ``mask`` are sorted by (recording, frame index). Each run of
    three *consecutive* frames of one recording with equal frame-index steps
    ``s = f1 - f0 = f2 - f1 > 0`` gives, per joint, the second difference
    ``a = (x2 - 2 x1 + x0) / (s / fps)^2`` (mm/s^2, divided by 1000 for m/s^2);
    ACC is the mean of ``|a|`` over joints and runs. ``count`` is the number of
    joint terms, so hands (or groups) pool by summing. ``recording`` may be
    names or integer codes (faster: no string sort).
    """
    idx = np.flatnonzero(np.asarray(mask, dtype=bool))
    if idx.size < 3:
        return 0.0, 0
    rec = np.asarray(recording)[idx]
    if rec.dtype.kind not in "iu":
        rec = np.unique(rec, return_inverse=True)[1]
    fr = np.asarray(frame_index, dtype=np.int64)[idx]
    order = np.lexsort((fr, rec))
    rec, fr = rec[order], fr[order]
    x = np.asarray(field_mm, dtype=np.float64)[idx[order]]
    d1 = fr[1:-1] - fr[:-2]
    d2 = fr[2:] - fr[1:-1]
    ok = (rec[:-2] == rec[1:-1]) & (rec[1:-1] == rec[2:]) & (d1 == d2) & (d1 > 0)
    if not ok.any():
        return 0.0, 0
    k = np.flatnonzero(ok)
    dt_s = d1[k] / float(fps)
    second = (x[k + 2] - 2.0 * x[k + 1] + x[k]) / (dt_s[:, None, None] ** 2) / MM_PER_M
    mag = np.sqrt(np.einsum("...k,...k->...", second, second))
    return float(mag.sum()), int(mag.size)


def temporal_acc_m_s2(
    recording: np.ndarray,
    frame_index: np.ndarray,
    fields_mm: dict[str, np.ndarray],
    masks: dict[str, np.ndarray],
    fps: float = VIDEO_FPS,
) -> dict[str, float | None]:
    """Temporal ACC (m/s^2) per hand and pooled over both hands (``"both"``)."""
    out: dict[str, float | None] = {}
    total, count = 0.0, 0
    for hand in HANDS:
        s, c = temporal_acc_sums(recording, frame_index, fields_mm[hand], masks[hand], fps)
        out[hand] = s / c if c else None
        total += s
        count += c
    out["both"] = total / count if count else None
    return out
