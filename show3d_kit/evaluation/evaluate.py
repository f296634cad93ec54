"""The local leaderboard: score predictions against reference labels (docs/format.md "The metrics").

:func:`evaluate` is the one public function (the ``evaluate`` command calls it).

Matching rules, those of the official evaluator: it walks the reference labels
and looks each one up among the predictions by ``sample_id``. A label without
a prediction (or a hand without one) counts as missing; a prediction for a hand
without a target is not scored; a prediction whose ``sample_id`` has no label
is ignored (``labels.jsonl`` leaves out frames without a target, so a complete
test submission always has such rows) and counted in ``ignored_predictions``.
With ``strict`` such a prediction is an error instead, unless the frame is
known without a target: a row of the parquet manifest whose hands have no
target, or a frame of the optional ``manifest``. No prediction matching any
label is always an error (labels of another split). ``subjects`` restricts the
labels to those subjects (the official script's ``--subjects``).

Metrics that are not finite (a predicted value of ``1e308`` makes its joint
errors overflow to infinity, in the official evaluator too) are ``None`` in the
result, and ``non_finite_metrics`` names them with the reason, so that every
JSON written of the result is strict JSON (:mod:`show3d_kit.strict_json`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from show3d_kit.constants import FIELD_KEYS, HANDS
from show3d_kit.errors import KitError
from show3d_kit.evaluation.breakdowns import BREAKDOWNS, by_group, by_joint
from show3d_kit.evaluation.metrics import (
    ACC_KEYS,
    field_metrics,
    joint_errors_mm,
    paper_columns,
    summary,
    temporal_acc_m_s2,
)
from show3d_kit.evaluation.reference_labels import (
    LabelSet,
    read_labels,
    split_sample_ids,
    subset,
)
from show3d_kit.strict_json import finite_or_null
from show3d_kit.submission.ids import index_of
from show3d_kit.submission.predfile import Predictions

#: Why ``non_finite_metrics`` lists a metric (its value is null in the result).
NON_FINITE_REASON = (
    "not finite (infinite or NaN: predicted or reference values so large that an error "
    "overflows float64, as in the official evaluator); written as null, which is not zero"
)


def _recording_codes(subject: np.ndarray, scene: np.ndarray) -> np.ndarray:
    """An integer code per (subject, scene) pair: the recording of each frame."""
    _, subj = np.unique(subject, return_inverse=True)
    _, scn = np.unique(scene, return_inverse=True)
    return subj.astype(np.int64) * (int(scn.max(initial=0)) + 1) + scn


def _match(
    preds: Predictions,
    labels: LabelSet,
    *,
    strict: bool,
    known_ids: np.ndarray | None,
    pred_name: str,
) -> np.ndarray:
    """The label row of each prediction (``-1``: no label); refuses what the rules refuse."""
    rows = index_of(labels.sample_ids, preds.sample_ids)
    unmatched = rows < 0
    if not (~unmatched).any():
        raise KitError(
            f"none of its {len(preds)} samples is in the labels {labels.path} (labels of another split?)",
            path=pred_name,
        )
    if strict and unmatched.any():
        extra = preds.sample_ids[unmatched]
        if known_ids is not None:
            extra = extra[index_of(known_ids, extra) < 0]
        if extra.size:
            raise KitError(
                f"{extra.size} of its {len(preds)} sample_ids are not in the labels {labels.path} "
                f"(unknown sample_id {str(extra[0])!r}; --strict refuses them: labels of another split? "
                f"frames known without a target: pass the test manifest with --manifest)",
                path=pred_name,
            )
    return rows


def score(
    preds: Predictions,
    labels: LabelSet,
    *,
    by: tuple[str, ...] = BREAKDOWNS,
    known_ids: np.ndarray | None = None,
    pred_name: str = "predictions",
    strict: bool = False,
) -> dict[str, Any]:
    """The metrics dict of :func:`evaluate` for already loaded predictions and labels."""
    with np.errstate(over="ignore", invalid="ignore"):  # overflow: named in non_finite_metrics
        out = _score(preds, labels, by=by, known_ids=known_ids, pred_name=pred_name, strict=strict)
    out, non_finite = finite_or_null(out)
    if non_finite:
        out["non_finite_metrics"] = {"metrics": non_finite, "reason": NON_FINITE_REASON}
    return out


def _score(
    preds: Predictions,
    labels: LabelSet,
    *,
    by: tuple[str, ...],
    known_ids: np.ndarray | None,
    pred_name: str,
    strict: bool,
) -> dict[str, Any]:
    for b in by:
        if b not in BREAKDOWNS:
            raise KitError(f"unknown breakdown {b!r}; expected some of {', '.join(BREAKDOWNS)}")
    rows = _match(preds, labels, strict=strict, known_ids=known_ids, pred_name=pred_name)
    matched_pred = np.flatnonzero(rows >= 0)
    matched_rows = rows[matched_pred]
    n_matched = int(matched_pred.size)

    pred_row = np.full(len(labels), -1, dtype=np.int64)  # the prediction of each label row
    pred_row[matched_rows] = matched_pred
    fields: dict[str, dict[str, Any]] = {}
    has_target: dict[str, np.ndarray] = {}
    predicted_target: dict[str, np.ndarray] = {}
    errors: dict[str, np.ndarray] = {}
    for hand in HANDS:
        has_target[hand] = labels.has_target[hand]
        pt = has_target[hand] & (pred_row >= 0)
        pt[pt] = preds.predicted(hand)[pred_row[pt]]
        predicted_target[hand] = pt
        errors[hand] = joint_errors_mm(preds.field(hand)[pred_row[pt]], labels.fields_mm[hand][pt])
        fields[FIELD_KEYS[hand]] = field_metrics(errors[hand], int(has_target[hand].sum()))
    if not any(f["num_targets"] for f in fields.values()):
        raise KitError("the labels hold no target", path=labels.path)

    subj, scene, frame = split_sample_ids(preds.sample_ids, pred_name)
    acc = temporal_acc_m_s2(
        _recording_codes(subj, scene),
        frame,
        {h: preds.field(h) for h in HANDS},
        {h: preds.predicted(h) for h in HANDS},
    )
    acc_labels = temporal_acc_m_s2(
        _recording_codes(labels.subject_ids, labels.scene_ids),
        labels.frame_index,
        labels.fields_mm,
        labels.has_target,
    )
    out: dict[str, Any] = {
        "predictions": pred_name,
        "labels": labels.path,
        "num_samples": len(preds),
        "num_samples_matched": n_matched,
        "ignored_predictions": len(preds) - n_matched,
        "num_labels": len(labels),
        "fields": fields,
        **summary(fields),
        **{f"mean_{k}": _mean([f[k] for f in fields.values()]) for k in ACC_KEYS},
        "paper": paper_columns(fields),
        "acc_m_s2": acc["both"],
        "acc_m_s2_by_hand": {FIELD_KEYS[h]: acc[h] for h in HANDS},
        "labels_acc_m_s2": acc_labels["both"],
        "prediction_metadata": preds.metadata,
    }
    if "object" in by:
        out["by_object"] = by_group(labels.object_alias, has_target, predicted_target, errors)
    if "subject" in by:
        out["by_subject"] = by_group(labels.subject_ids, has_target, predicted_target, errors)
    if "joint" in by:
        out["by_joint"] = by_joint(has_target, errors)
    return out


def _mean(values: list[float | None]) -> float | None:
    have = [v for v in values if v is not None]
    return float(np.mean(have)) if have else None


def evaluate(
    pred_path: str | Path,
    labels_path: str | Path,
    *,
    by: tuple[str, ...] = BREAKDOWNS,
    manifest: str | Path | None = None,
    strict: bool = False,
    subjects: tuple[str, ...] | None = None,
) -> dict[str, Any]:
    """Score ``pred_path`` (.npz, predictions.jsonl or submission .zip) against ``labels_path``.

    ``labels_path`` is a labelled parquet manifest (raw, clean, train, eval) or a
    ``labels.jsonl``. Matching: the module docstring (``strict``, ``manifest``,
    ``subjects``). Returns the dict of ``docs/evaluate.md``: ``fields`` (per
    field ``ade_mm``, ``acc@10mm``, ``acc@50mm``, ``acc@100mm``, ``recall``,
    ``num_targets``, ``num_predicted``), ``mean_ade_mm``, ``mean_recall``,
    ``paper``, ``acc_m_s2``, ``ignored_predictions`` and the breakdowns
    ``by_object``, ``by_subject``, ``by_joint`` named in ``by``.
    """
    from show3d_kit.submission.readers import read_any_predictions

    preds = read_any_predictions(pred_path)
    labels = read_labels(labels_path)
    if subjects:
        keep = np.isin(labels.subject_ids, np.asarray(subjects, dtype=str))
        if not keep.any():
            raise KitError(
                f"no label of subject(s) {', '.join(subjects)} (the labels have "
                f"{', '.join(np.unique(labels.subject_ids)[:5].tolist())}, ...)",
                path=labels_path,
            )
        labels = subset(labels, keep)
    known = labels.sample_ids
    if manifest is not None:
        from show3d_kit.submission.frames import read_frame_list

        known = np.concatenate([known, read_frame_list(manifest).sample_ids])
    return score(preds, labels, by=by, known_ids=known, pred_name=str(pred_path), strict=strict)


# --------------------------------------------------------------------------
# the human table
# --------------------------------------------------------------------------


def _fmt(v: float | None, scale: float = 1.0, digits: int = 3) -> str:
    return "-" if v is None else f"{v * scale:.{digits}f}"


def format_table(result: dict[str, Any]) -> str:
    """A plain-text table of :func:`evaluate`'s result."""
    lines = [
        f"predictions: {result['predictions']}  ({result['num_samples']} samples, {result['num_samples_matched']} in labels, "
        f"{result['ignored_predictions']} without a label ignored)",
        f"labels:      {result['labels']}",
        "",
        f"{'field':<18}{'ADE mm':>9}{'acc@10':>8}{'acc@50':>8}{'acc@100':>9}{'recall':>8}  predicted/targets",
    ]
    for key, f in result["fields"].items():
        lines.append(
            f"{key:<18}{_fmt(f['ade_mm']):>9}{_fmt(f['acc@10mm']):>8}{_fmt(f['acc@50mm']):>8}"
            f"{_fmt(f['acc@100mm']):>9}{_fmt(f['recall']):>8}  {f['num_predicted']}/{f['num_targets']}"
        )
    lines.append(
        f"{'mean':<18}{_fmt(result['mean_ade_mm']):>9}{_fmt(result['mean_acc@10mm']):>8}{_fmt(result['mean_acc@50mm']):>8}"
        f"{_fmt(result['mean_acc@100mm']):>9}{_fmt(result['mean_recall']):>8}"
    )
    p = result["paper"]
    lines += [
        "",
        "paper (Table 1 columns): "
        f"Left {_fmt(p['left_ade_mm'])}  Right {_fmt(p['right_ade_mm'])}  Mean ADE {_fmt(p['mean_ade_mm'])} mm  "
        f"Acc@10 {_fmt(p['acc@10_percent'], digits=2)} % (pooled over both hands' joints)",
        f"temporal ACC: {_fmt(result['acc_m_s2'])} m/s^2 (labels: {_fmt(result['labels_acc_m_s2'])} m/s^2)",
    ]
    for b in BREAKDOWNS:
        table = result.get(f"by_{b}")
        if not table:
            continue
        lines += [
            "",
            f"{'by ' + b:<22}{'mean ADE':>9}{'left':>9}{'right':>9}{'acc@10':>8}{'recall':>8}{'targets':>9}",
        ]
        for name, e in table.items():
            lt, rt = e[FIELD_KEYS["left"]], e[FIELD_KEYS["right"]]
            acc10 = _mean([lt["acc@10mm"], rt["acc@10mm"]])
            lines.append(
                f"{name:<22}{_fmt(e['mean_ade_mm']):>9}{_fmt(lt['ade_mm']):>9}{_fmt(rt['ade_mm']):>9}"
                f"{_fmt(acc10):>8}{_fmt(e['mean_recall']):>8}{lt['num_targets'] + rt['num_targets']:>9}"
            )
    bad = result.get("non_finite_metrics")
    if bad:
        names = bad["metrics"]
        shown = ", ".join(names[:4]) + (f", ... {len(names) - 4} more" if len(names) > 4 else "")
        lines += ["", f"note: {len(names)} metric(s) shown as - are {bad['reason']}: {shown}"]
    return "\n".join(lines) + "\n"
