"""The kit's prediction file (``.npz``): what ``predict``, ``baseline`` and ``ensemble`` write.

One file holds the predicted interaction fields (docs/format.md "The label rule") of a
set of frames, in the **world frame, millimetres**, with a per-hand mask.
It is a plain numpy ``.npz`` (no pickles) with these arrays:

=======================  =================  ====================================================
key                      dtype, shape       meaning
=======================  =================  ====================================================
``format``               str, ()            ``"show3d_kit.predictions"``
``format_version``       int64, ()          ``1``
``sample_ids``           str (``<U``), (N,) ``<subject>/<scene>:<frame, 6 digits>``, unique
``left_to_object_mm``    float64, (N,21,3)  left field, world mm; NaN where not predicted
``right_to_object_mm``   float64, (N,21,3)  right field, world mm; NaN where not predicted
``left_predicted``       bool, (N,)         the left hand of that frame is predicted
``right_predicted``      bool, (N,)         the right hand of that frame is predicted
``metadata``             str (JSON), ()     what made it; at least ``"frame": "world"``,
                                            ``"units": "mm"`` and ``"made_by"`` (e.g. the
                                            variant, checkpoint hash, config, inputs)
=======================  =================  ====================================================

A hand that is not predicted holds NaN in the file, so that it can never pass
for a prediction; every predicted value must be finite. The reader checks all of
this and raises one :class:`~show3d_kit.errors.KitError` naming the file (and the
sample) on the first problem.
"""

from __future__ import annotations

import dataclasses
import json
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from show3d_kit import strict_json
from show3d_kit.atomic import atomic_path
from show3d_kit.constants import HANDS, NUM_JOINTS
from show3d_kit.errors import KitError

FORMAT_NAME = "show3d_kit.predictions"
FORMAT_VERSION = 1
FRAME = "world"
UNITS = "mm"


def field_key(hand: str) -> str:
    """The npz key of a hand's field: ``left_to_object_mm``."""
    return f"{hand}_to_object_mm"


def mask_key(hand: str) -> str:
    """The npz key of a hand's mask: ``left_predicted``."""
    return f"{hand}_predicted"


@dataclasses.dataclass(frozen=True)
class Predictions:
    """Predicted fields of N frames, world mm (see the module docstring)."""

    sample_ids: np.ndarray
    left_to_object_mm: np.ndarray
    right_to_object_mm: np.ndarray
    left_predicted: np.ndarray
    right_predicted: np.ndarray
    metadata: dict[str, Any]

    def __len__(self) -> int:
        return int(self.sample_ids.shape[0])

    def field(self, hand: str) -> np.ndarray:
        """``(N, 21, 3)`` world mm of ``hand`` (NaN where not predicted)."""
        return getattr(self, field_key(hand))

    def predicted(self, hand: str) -> np.ndarray:
        """``(N,)`` bool mask of ``hand``."""
        return getattr(self, mask_key(hand))

    def index(self) -> dict[str, int]:
        """``{sample_id: row}``."""
        return {s: i for i, s in enumerate(self.sample_ids.tolist())}

    def take(self, rows: np.ndarray) -> Predictions:
        """The predictions of ``rows`` (indices), in that order."""
        rows = np.asarray(rows, dtype=np.int64)
        return Predictions(
            sample_ids=self.sample_ids[rows],
            left_to_object_mm=self.left_to_object_mm[rows],
            right_to_object_mm=self.right_to_object_mm[rows],
            left_predicted=self.left_predicted[rows],
            right_predicted=self.right_predicted[rows],
            metadata=dict(self.metadata),
        )


def make_predictions(
    sample_ids: Any,
    fields_mm: dict[str, np.ndarray],
    predicted: dict[str, np.ndarray],
    metadata: dict[str, Any] | None = None,
    *,
    path: str | Path | None = None,
) -> Predictions:
    """Check and normalise arrays into :class:`Predictions` (NaN where not predicted).

    ``metadata`` gets ``"frame": "world"`` and ``"units": "mm"`` when absent and
    ``"made_by": "unknown"`` when absent; other frames or units are refused.
    """
    ids = np.asarray(sample_ids)
    if ids.ndim != 1:
        raise KitError(f"sample_ids must be 1-D, got shape {ids.shape}", path=path)
    if ids.size == 0:
        ids = ids.astype("<U1")
    if ids.dtype.kind not in "UO":
        raise KitError(f"sample_ids must be strings, got dtype {ids.dtype}", path=path)
    ids = ids.astype(str)
    n = ids.shape[0]
    meta = dict(metadata or {})
    meta.setdefault("frame", FRAME)
    meta.setdefault("units", UNITS)
    meta.setdefault("made_by", "unknown")
    check_metadata(meta, path)
    out: dict[str, np.ndarray] = {}
    for hand in HANDS:
        if hand not in fields_mm or hand not in predicted:
            raise KitError(f"no {hand} field or mask given", path=path)
        field = np.array(fields_mm[hand], dtype=np.float64, copy=True)
        mask = np.asarray(predicted[hand])
        if field.shape != (n, NUM_JOINTS, 3):
            raise KitError(
                f"{hand} field has shape {field.shape}, expected ({n}, {NUM_JOINTS}, 3)", path=path
            )
        if mask.shape != (n,) or mask.dtype != np.bool_:
            raise KitError(
                f"{hand} mask must be a ({n},) bool array, got {mask.dtype} {mask.shape}", path=path
            )
        bad = mask & ~np.isfinite(field).all(axis=(1, 2))
        if bad.any():
            raise KitError(
                f"{hand} field is not finite although predicted",
                path=path,
                where=f"sample {str(ids[bad][0])!r}",
            )
        field[~mask] = np.nan
        out[field_key(hand)] = field
        out[mask_key(hand)] = mask.copy()
    if len(set(ids.tolist())) != n:
        uniq, counts = np.unique(ids, return_counts=True)
        raise KitError(
            "duplicate sample_id", path=path, where=f"sample {str(uniq[counts > 1][0])!r}"
        )
    if n and (np.char.str_len(ids) == 0).any():
        raise KitError("empty sample_id", path=path)
    return Predictions(sample_ids=ids, metadata=meta, **out)


def check_metadata(meta: dict[str, Any], path: str | Path | None) -> None:
    """Refuse metadata whose frame or units are not the kit's (world, mm)."""
    if meta.get("frame") != FRAME:
        raise KitError(
            f"predictions must be in the world frame, metadata says frame={meta.get('frame')!r}",
            path=path,
        )
    if meta.get("units") != UNITS:
        raise KitError(
            f"predictions must be in millimetres, metadata says units={meta.get('units')!r}",
            path=path,
        )
    if "made_by" not in meta:
        raise KitError("metadata has no 'made_by'", path=path)


#: What the prediction writers write, by suffix: the kit's .npz, or the official rows (.jsonl).
WRITABLE_SUFFIXES = (".npz", ".jsonl")


def check_prediction_suffix(path: str | Path) -> None:
    """Refuse an output path the prediction writers cannot write (before any work is done)."""
    if Path(path).suffix.lower() not in WRITABLE_SUFFIXES:
        raise KitError(
            f"a prediction file must end in {' or '.join(WRITABLE_SUFFIXES)} "
            "(.npz: the kit's file with metadata; .jsonl: the official rows, without metadata)",
            path=path,
        )


def write_predictions(
    path: str | Path,
    sample_ids: Any,
    fields_mm: dict[str, np.ndarray],
    predicted: dict[str, np.ndarray],
    metadata: dict[str, Any] | None = None,
) -> Predictions:
    """Write predictions atomically: a ``.npz`` (the module docstring's format) or, for a
    ``.jsonl`` path, the official rows (docs/format.md "The submission"; the metadata is not kept
    there). Any other suffix is refused. Returns what was written."""
    check_prediction_suffix(path)
    preds = make_predictions(sample_ids, fields_mm, predicted, metadata, path=path)
    save_predictions(path, preds)
    return preds


def save_predictions(path: str | Path, preds: Predictions) -> None:
    """Write an already checked :class:`Predictions` atomically (.npz, or .jsonl rows)."""
    check_prediction_suffix(path)
    if Path(path).suffix.lower() == ".jsonl":
        from show3d_kit.submission.jsonl import write_rows

        fields = {h: preds.field(h) for h in HANDS}
        write_rows(path, preds.sample_ids, fields, {h: preds.predicted(h) for h in HANDS})
        return
    arrays: dict[str, np.ndarray] = {
        "format": np.asarray(FORMAT_NAME),
        "format_version": np.asarray(FORMAT_VERSION, dtype=np.int64),
        "sample_ids": preds.sample_ids.astype(str),
        "metadata": np.asarray(
            strict_json.dumps(preds.metadata, indent=None, sort_keys=True, default=str)
        ),
    }
    for hand in HANDS:
        arrays[field_key(hand)] = preds.field(hand)
        arrays[mask_key(hand)] = preds.predicted(hand)
    with atomic_path(path, suffix=".tmp.npz") as tmp:
        np.savez(tmp, **arrays)


def read_predictions(path: str | Path) -> Predictions:
    """Read and check a prediction ``.npz``; one :class:`KitError` naming file and sample on any problem."""
    path = Path(path)
    if not path.is_file():
        raise KitError("prediction file not found", path=path)
    try:
        with np.load(path, allow_pickle=False) as npz:
            data = {k: npz[k] for k in npz.files}
    except (
        OSError,
        ValueError,
        zipfile.BadZipFile,
        zlib.error,
        NotImplementedError,
        EOFError,
    ) as err:
        raise KitError(f"not a readable prediction .npz ({err})", path=path) from None
    required = ["format", "sample_ids", "metadata"] + [
        k for h in HANDS for k in (field_key(h), mask_key(h))
    ]
    missing = [k for k in required if k not in data]
    if missing:
        raise KitError(
            f"not a show3d-kit prediction file: arrays missing: {', '.join(missing)}", path=path
        )
    if str(data["format"]) != FORMAT_NAME:
        raise KitError(f"format is {str(data['format'])!r}, expected {FORMAT_NAME!r}", path=path)
    raw_version = np.asarray(data.get("format_version", np.asarray(FORMAT_VERSION)))
    if raw_version.shape != () or raw_version.dtype.kind not in "iu":
        raise KitError(
            f"format_version is {raw_version.tolist()!r} ({raw_version.dtype}), expected an integer",
            path=path,
        )
    version = int(raw_version)
    if version != FORMAT_VERSION:
        raise KitError(
            f"format_version {version} is not supported (expected {FORMAT_VERSION})", path=path
        )
    ids = data["sample_ids"]
    if ids.dtype.kind != "U" or ids.ndim != 1:
        raise KitError(
            f"sample_ids must be a 1-D str array, got {ids.dtype} {ids.shape}", path=path
        )
    if ids.shape[0] == 0:
        raise KitError("holds no predictions (0 samples)", path=path)
    for hand in HANDS:
        f = data[field_key(hand)]
        if f.dtype != np.float64:
            raise KitError(f"{field_key(hand)} has dtype {f.dtype}, expected float64", path=path)
    try:
        meta = json.loads(str(data["metadata"]))
    except json.JSONDecodeError as err:
        raise KitError(f"metadata is not JSON ({err})", path=path) from None
    if not isinstance(meta, dict):
        raise KitError("metadata must be a JSON object", path=path)
    check_metadata(meta, path)
    return make_predictions(
        ids,
        {h: data[field_key(h)] for h in HANDS},
        {h: data[mask_key(h)] for h in HANDS},
        meta,
        path=path,
    )
