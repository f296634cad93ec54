"""Recording an entry: a prediction file scored on a labels file, kept with what a paired
bootstrap needs later (``evaluate --record``, ``leaderboard add``).

An entry is keyed by the sha256 of its predictions and of its labels: recording the same
predictions on the same labels again finds the entry that is there (one entry), and a
labels file changed in place (other bytes) is other labels. Everything of an entry is
written in one transaction (:meth:`~show3d_kit.leaderboard.db.Database.transaction`): a
process killed half-way leaves nothing of it.

The group sums are those of ``compare``
(:func:`show3d_kit.evaluation.compare.group_error_sums`) on the entry's own predicted
targets, for each grouping the labels allow (``clip`` when they carry clip ids, and
``recording``); two entries that predict the same targets (the same ``targets_sha256``)
are then paired on exactly the targets ``compare`` would pair them on.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import hashlib
import math
from pathlib import Path
from typing import Any

import numpy as np

from show3d_kit import strict_json
from show3d_kit.constants import HANDS
from show3d_kit.errors import KitError
from show3d_kit.leaderboard.db import Database
from show3d_kit.provenance import file_sha256

#: The metrics of ``evaluate``'s result that are not stored as metrics (not numbers of the score).
_NOT_METRICS = ("prediction_metadata", "predictions", "labels", "non_finite_metrics", "by_")


@dataclasses.dataclass(frozen=True)
class GroupSums:
    """One grouping's sums of one entry: ``groups`` (G,) names; per hand (G,) arrays."""

    groups: np.ndarray
    error_sum_mm: dict[str, np.ndarray]
    num_joints: dict[str, np.ndarray]


@dataclasses.dataclass(frozen=True)
class Entry:
    """Everything recorded of one prediction file on one labels file."""

    entry_id: str
    name: str
    predictions_sha256: str
    labels_sha256: str
    predictions_path: str
    labels_path: str
    num_labels: int
    provenance: dict[str, Any]
    targets_sha256: str
    headline: dict[str, float | None]
    metrics: dict[str, float | None]
    sums: dict[str, GroupSums]  # grouping -> sums


@dataclasses.dataclass(frozen=True)
class Recorded:
    entry_id: str
    name: str
    new: bool  # False: the same predictions on the same labels were there already


def entry_id_of(predictions_sha256: str, labels_sha256: str) -> str:
    return hashlib.sha256(f"{predictions_sha256}:{labels_sha256}".encode()).hexdigest()[:16]


def now_utc() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


def flat_metrics(result: dict[str, Any], prefix: str = "") -> dict[str, float | None]:
    """Every number of ``evaluate``'s result (breakdowns and metadata left out), dotted names."""
    out: dict[str, float | None] = {}
    for key, value in result.items():
        if not prefix and key.startswith(_NOT_METRICS):
            continue
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out |= flat_metrics(value, f"{name}.")
        elif value is None or (isinstance(value, (int, float)) and not isinstance(value, bool)):
            out[name] = None if value is None else float(value)
    return out


def _targets_sha256(masks: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    for hand in HANDS:
        h.update(hand.encode())
        h.update(np.packbits(masks[hand].astype(bool)).tobytes())
    return h.hexdigest()


def build_entry(
    name: str,
    preds: Any,
    labels: Any,
    result: dict[str, Any],
    pred_path: str | Path,
    labels_path: str | Path,
) -> Entry:
    """The entry of loaded ``preds`` scored (``result``: ``evaluate``'s) on loaded ``labels``."""
    from show3d_kit.evaluation.compare import (
        clip_ids_of,
        group_error_sums,
        group_names,
        predicted_targets,
    )

    if not name.strip():
        raise KitError("--record / --name: an entry needs a non-empty name")
    masks = {h: predicted_targets(preds, labels, h) for h in HANDS}
    clips = clip_ids_of(labels_path, labels.sample_ids)
    sums: dict[str, GroupSums] = {}
    for grouping in ("clip", "recording") if clips is not None else ("recording",):
        _, names = group_names(labels, grouping, clips)
        groups, codes = np.unique(names.astype(str), return_inverse=True)
        err, joints = {}, {}
        for hand in HANDS:
            with np.errstate(over="ignore", invalid="ignore"):
                err[hand], joints[hand] = group_error_sums(
                    preds, labels, hand, codes, len(groups), masks[hand]
                )
            if not np.isfinite(err[hand]).all():
                raise KitError(
                    "its errors are not finite (predicted values too large for float64): "
                    "not recorded",
                    path=pred_path,
                )
        sums[grouping] = GroupSums(groups, err, joints)
    paper = result["paper"]
    pred_sha, labels_sha = file_sha256(pred_path), file_sha256(labels_path)
    return Entry(
        entry_id=entry_id_of(pred_sha, labels_sha),
        name=name.strip(),
        predictions_sha256=pred_sha,
        labels_sha256=labels_sha,
        predictions_path=str(pred_path),
        labels_path=str(labels_path),
        num_labels=len(labels),
        provenance=dict(preds.metadata),
        targets_sha256=_targets_sha256(masks),
        headline={
            "left_ade_mm": paper["left_ade_mm"],
            "right_ade_mm": paper["right_ade_mm"],
            "mean_ade_mm": result["mean_ade_mm"],
            "acc10_percent": paper["acc@10_percent"],
            "mean_recall": result["mean_recall"],
        },
        metrics=flat_metrics(result),
        sums=sums,
    )


def _finite(v: float | None) -> float | None:
    return None if v is None or not math.isfinite(v) else float(v)


def _write_group_sums(db: Database, entry: Entry) -> None:
    """The group sums of ``entry`` (inside its transaction)."""
    rows = []
    for grouping, s in entry.sums.items():
        for hand in HANDS:
            for i, group in enumerate(s.groups.tolist()):
                rows.append(
                    (
                        entry.entry_id,
                        grouping,
                        hand,
                        i,
                        group,
                        float(s.error_sum_mm[hand][i]),
                        float(s.num_joints[hand][i]),
                    )
                )
    db.executemany(
        "INSERT INTO group_sums (entry_id, grouping, hand, group_index, group_name, "
        "error_sum_mm, num_joints) VALUES (?, ?, ?, ?, ?, ?, ?)",
        rows,
    )


def _write_entry(db: Database, entry: Entry) -> None:
    if not db.execute("SELECT 1 FROM labels WHERE labels_sha256 = ?", (entry.labels_sha256,)):
        db.execute(
            "INSERT INTO labels (labels_sha256, path, num_labels, first_seen_utc) "
            "VALUES (?, ?, ?, ?)",
            (entry.labels_sha256, entry.labels_path, entry.num_labels, now_utc()),
        )
    h = entry.headline
    db.execute(
        "INSERT INTO entries (entry_id, name, recorded_utc, predictions_sha256, labels_sha256, "
        "predictions_path, labels_path, provenance, targets_sha256, left_ade_mm, right_ade_mm, "
        "mean_ade_mm, acc10_percent, mean_recall) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
        (
            entry.entry_id,
            entry.name,
            now_utc(),
            entry.predictions_sha256,
            entry.labels_sha256,
            entry.predictions_path,
            entry.labels_path,
            strict_json.dumps(strict_json.finite_or_null(entry.provenance)[0], default=str),
            entry.targets_sha256,
            *(_finite(h[k]) for k in ("left_ade_mm", "right_ade_mm", "mean_ade_mm")),
            _finite(h["acc10_percent"]),
            _finite(h["mean_recall"]),
        ),
    )
    db.executemany(
        "INSERT INTO metrics (entry_id, metric, value) VALUES (?, ?, ?)",
        [(entry.entry_id, k, _finite(v)) for k, v in sorted(entry.metrics.items())],
    )
    _write_group_sums(db, entry)


def record_entry(db: Database, entry: Entry) -> Recorded:
    """Write ``entry`` in one transaction, unless the same predictions on the same labels are
    there already (then that entry is the answer, its name unchanged)."""
    with db.transaction():
        rows = db.execute(
            "SELECT entry_id, name FROM entries WHERE predictions_sha256 = ? AND labels_sha256 = ?",
            (entry.predictions_sha256, entry.labels_sha256),
        )
        if rows:
            return Recorded(str(rows[0][0]), str(rows[0][1]), new=False)
        _write_entry(db, entry)
    return Recorded(entry.entry_id, entry.name, new=True)


def score_entry(
    name: str,
    pred_path: str | Path,
    labels_path: str | Path,
    *,
    by: tuple[str, ...] = (),
    manifest: str | Path | None = None,
    strict: bool = False,
) -> tuple[dict[str, Any], Entry]:
    """``evaluate``'s result of ``pred_path`` on ``labels_path`` and the entry to record of it
    (nothing is written: a bad input is refused before the database is opened)."""
    from show3d_kit.evaluation.evaluate import score
    from show3d_kit.evaluation.reference_labels import read_labels
    from show3d_kit.submission.readers import read_any_predictions

    preds = read_any_predictions(pred_path)
    labels = read_labels(labels_path)
    known = labels.sample_ids
    if manifest is not None:
        from show3d_kit.submission.frames import read_frame_list

        known = np.concatenate([known, read_frame_list(manifest).sample_ids])
    result = score(preds, labels, by=by, known_ids=known, pred_name=str(pred_path), strict=strict)
    return result, build_entry(name, preds, labels, result, pred_path, labels_path)
