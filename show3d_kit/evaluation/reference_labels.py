"""Reference labels: read them from a parquet manifest or a ``labels.jsonl``; write ``labels.jsonl``.

``labels.jsonl`` is the starter kit's reference-label format (docs/format.md
"The label rule": label rows look like submission rows): one line per frame with at
least one target, ``{"sample_id", "left_to_object": 21x3 or null,
"right_to_object": 21x3 or null}``, ``null`` for a hand without a target,
numbers written as their shortest round-trip text (they read back as the same
float64). It is read by the kit's one reader of rows
(:mod:`show3d_kit.submission.jsonl`), every time: there is no cache of parsed
labels (one could serve other scores than the file's).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from show3d_kit.constants import HANDS, object_alias_of_scene
from show3d_kit.errors import KitError
from show3d_kit.submission.jsonl import parse_rows, write_rows


@dataclasses.dataclass(frozen=True)
class LabelSet:
    """Frames with their reference fields; ``has_target[hand]`` False where a hand has no target."""

    sample_ids: np.ndarray
    subject_ids: np.ndarray
    scene_ids: np.ndarray
    frame_index: np.ndarray
    object_alias: np.ndarray
    fields_mm: dict[str, np.ndarray]
    has_target: dict[str, np.ndarray]
    path: str
    source_kind: str  # "parquet" or "jsonl"

    def __len__(self) -> int:
        return int(self.sample_ids.shape[0])


def split_sample_ids(
    ids: np.ndarray, path: str | Path
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(subject, scene, frame_index)`` of official sample ids, each cut as ``str`` cuts it
    (the frame after the last ``:``, the subject before the first ``/``); a malformed one
    raises. A loop of ``str.rpartition``: half the time of numpy's string functions, whose
    per-row slicing needs a matrix of code points before numpy 2.3."""
    subjects, scenes, frames = [], [], []
    for sid in np.asarray(ids).astype(str).reshape(-1).tolist():
        head, colon, digits = sid.rpartition(":")
        subject, slash, scene = head.partition("/")
        if not (colon and slash and subject and scene and len(digits) >= 6 and digits.isdigit()):
            raise KitError(
                f"sample_id {sid!r} is not '<subject>/<scene>:<frame, 6 digits>'", path=path
            )
        if ":" in scene:
            raise KitError(
                f"sample_id {sid!r} has more than one ':' (its scene holds one)", path=path
            )
        subjects.append(subject)
        scenes.append(scene)
        frames.append(digits)
    frame_index = np.asarray(frames, dtype=str).astype(np.int64)
    return np.asarray(subjects, dtype=str), np.asarray(scenes, dtype=str), frame_index


def subset(labels: LabelSet, keep: np.ndarray) -> LabelSet:
    """The labels of the rows where ``keep`` is True."""
    return dataclasses.replace(
        labels,
        sample_ids=labels.sample_ids[keep],
        subject_ids=labels.subject_ids[keep],
        scene_ids=labels.scene_ids[keep],
        frame_index=labels.frame_index[keep],
        object_alias=labels.object_alias[keep],
        fields_mm={h: v[keep] for h, v in labels.fields_mm.items()},
        has_target={h: v[keep] for h, v in labels.has_target.items()},
    )


def _aliases(scenes: np.ndarray) -> np.ndarray:
    uniq, inv = np.unique(scenes, return_inverse=True)
    return np.asarray([object_alias_of_scene(s) for s in uniq.tolist()], dtype=str)[inv]


def read_labels(path: str | Path) -> LabelSet:
    """Labels of a parquet manifest with labels (raw, clean, train, eval) or of a ``labels.jsonl``."""
    path = Path(path)
    if not path.is_file():
        raise KitError("labels not found", path=path)
    if path.suffix.lower() == ".parquet":
        from show3d_kit.data.schema import LABELLED_KINDS, labels_of, read_manifest

        df = read_manifest(path, LABELLED_KINDS)
        labels = labels_of(df)
        return LabelSet(
            sample_ids=df["sample_id"].to_numpy().astype(str),
            subject_ids=df["subject_id"].to_numpy().astype(str),
            scene_ids=df["scene_id"].to_numpy().astype(str),
            frame_index=df["frame_index"].to_numpy().astype(np.int64),
            object_alias=df["object_alias"].to_numpy().astype(str),
            fields_mm={h: labels[h][0] for h in HANDS},
            has_target={h: labels[h][1] for h in HANDS},
            path=str(path),
            source_kind="parquet",
        )
    rows = parse_rows(path.read_bytes(), path)
    subj, scene, frame = split_sample_ids(rows.sample_ids, path)
    return LabelSet(
        sample_ids=rows.sample_ids,
        subject_ids=subj,
        scene_ids=scene,
        frame_index=frame,
        object_alias=_aliases(scene),
        fields_mm=rows.fields_mm,
        has_target=rows.present,
        path=str(path),
        source_kind="jsonl",
    )


def write_labels(manifest_path: str | Path, out_path: str | Path) -> dict[str, int]:
    """Write ``labels.jsonl`` (module docstring) of a labelled parquet manifest, atomically.

    Returns counts: ``frames`` written and targets per hand.
    """
    from show3d_kit.data.schema import LABELLED_KINDS, labels_of, read_manifest

    df = read_manifest(manifest_path, LABELLED_KINDS)
    labels = labels_of(df)
    keep = np.zeros(len(df), dtype=bool)
    for hand in HANDS:
        keep |= labels[hand][1]
    if not keep.any():
        raise KitError(
            "no frame of the manifest has a target; no labels to write", path=manifest_path
        )
    ids = df["sample_id"].to_numpy().astype(str)[keep]
    write_rows(
        out_path,
        ids,
        {h: labels[h][0][keep] for h in HANDS},
        {h: labels[h][1][keep] for h in HANDS},
    )
    counts = {"frames": int(keep.sum())}
    counts.update({f"{h}_targets": int(labels[h][1].sum()) for h in HANDS})
    return counts
