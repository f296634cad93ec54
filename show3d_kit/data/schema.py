"""The parquet schemas of the kit's manifests, and the check every stage runs.

One row per sampled frame. Column names carry units (``_mm``, ``_px``) and
frames (``world``, ``cam``). ``cam0`` is ``headset0``, ``cam1`` is ``headset1``.
Arrays are stored flat, row-major, as fixed-size lists of float64:

====================================  ==========================  =========================================
column                                type                        meaning
====================================  ==========================  =========================================
sample_id                             string                      ``<subject>/<scene>:<frame, 6 digits>``
subject_id, scene_id, object_alias    string                      as in the official manifests
frame_index                           int32                       frame of the 60 fps videos
cam{0,1}_{fx,fy,cx,cy}_px             float64                     pinhole intrinsics
cam{0,1}_{width,height}_px            int32                       image size (portrait: width < height)
cam{0,1}_T_world_from_cam_mm          float64[16]                 4x4 camera-to-world, translation in mm
cam{0,1}_is_synthesized               bool                        headset tracking failed (interpolated pose)
is_untracked                          bool                        the view rule says: no target on this frame
object_confidence                     float64, null               null when the frame has no object pose
object_R_world_from_object            float64[9], null            rotation, world from object
object_t_world_mm                     float64[3], null            translation, world mm
{left,right}_confidence               float64, null               null when the hand key is absent
{left,right}_landmarks_world_mm       float64[63], null           21x3 joints, world mm; null when absent
{left,right}_to_object_mm             float64[63], null           the label (21x3 field, world mm); null: no target
====================================  ==========================  =========================================

Stage-specific extra columns:

- ``rejected.parquet`` (clean): ``reject_scope`` (``left``, ``right`` or ``frame``),
  ``reject_reasons`` (list of reason codes) and ``reject_values`` (the measured
  value behind each reason, same length).
- ``train.parquet`` / ``eval.parquet`` (split): ``clip_id`` (``<subject>/<scene>#<clip>``).

File-level metadata (``schema.metadata``): ``show3d_kit.kind`` (``raw``, ``clean``,
``rejected``, ``train``, ``eval``), ``show3d_kit.view_rule`` (see
:data:`show3d_kit.constants.VIEW_RULES`), ``show3d_kit.mirror_root`` and
``show3d_kit.provenance`` (JSON).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from show3d_kit import strict_json
from show3d_kit.atomic import atomic_path
from show3d_kit.constants import HANDS, NUM_JOINTS, VIEW_RULES
from show3d_kit.errors import KitError

F64 = pa.float64()
MAT4 = pa.list_(F64, 16)
MAT3 = pa.list_(F64, 9)
VEC3 = pa.list_(F64, 3)
JOINTS3 = pa.list_(F64, NUM_JOINTS * 3)

CAMS: tuple[str, ...] = ("cam0", "cam1")


def _cam_fields(cam: str) -> list[pa.Field]:
    return [
        pa.field(f"{cam}_fx_px", F64, nullable=False),
        pa.field(f"{cam}_fy_px", F64, nullable=False),
        pa.field(f"{cam}_cx_px", F64, nullable=False),
        pa.field(f"{cam}_cy_px", F64, nullable=False),
        pa.field(f"{cam}_width_px", pa.int32(), nullable=False),
        pa.field(f"{cam}_height_px", pa.int32(), nullable=False),
        pa.field(f"{cam}_T_world_from_cam_mm", MAT4, nullable=False),
        pa.field(f"{cam}_is_synthesized", pa.bool_(), nullable=False),
    ]


def _hand_fields(hand: str) -> list[pa.Field]:
    return [
        pa.field(f"{hand}_confidence", F64),
        pa.field(f"{hand}_landmarks_world_mm", JOINTS3),
        pa.field(f"{hand}_to_object_mm", JOINTS3),
    ]


RAW_SCHEMA = pa.schema(
    [
        pa.field("sample_id", pa.string(), nullable=False),
        pa.field("subject_id", pa.string(), nullable=False),
        pa.field("scene_id", pa.string(), nullable=False),
        pa.field("object_alias", pa.string(), nullable=False),
        pa.field("frame_index", pa.int32(), nullable=False),
        *_cam_fields("cam0"),
        *_cam_fields("cam1"),
        pa.field("is_untracked", pa.bool_(), nullable=False),
        pa.field("object_confidence", F64),
        pa.field("object_R_world_from_object", MAT3),
        pa.field("object_t_world_mm", VEC3),
        *_hand_fields("left"),
        *_hand_fields("right"),
    ]
)

REJECTED_EXTRA = [
    pa.field("reject_scope", pa.string(), nullable=False),
    pa.field("reject_reasons", pa.list_(pa.string()), nullable=False),
    pa.field("reject_values", pa.list_(F64), nullable=False),
]
SPLIT_EXTRA = [pa.field("clip_id", pa.string(), nullable=False)]

SCHEMAS: dict[str, pa.Schema] = {
    "raw": RAW_SCHEMA,
    "clean": RAW_SCHEMA,
    "rejected": pa.schema(list(RAW_SCHEMA) + REJECTED_EXTRA),
    "train": pa.schema(list(RAW_SCHEMA) + SPLIT_EXTRA),
    "eval": pa.schema(list(RAW_SCHEMA) + SPLIT_EXTRA),
}
#: Kinds a stage that needs labelled frames accepts.
LABELLED_KINDS = ("raw", "clean", "train", "eval")


def landmarks_column(hand: str) -> str:
    return f"{hand}_landmarks_world_mm"


def label_column(hand: str) -> str:
    return f"{hand}_to_object_mm"


def confidence_column(hand: str) -> str:
    return f"{hand}_confidence"


# --------------------------------------------------------------------------
# reading and writing
# --------------------------------------------------------------------------


def _meta_get(schema: pa.Schema, key: str) -> str | None:
    meta = schema.metadata or {}
    value = meta.get(f"show3d_kit.{key}".encode())
    return value.decode() if value is not None else None


def manifest_metadata(path: str | Path) -> dict[str, Any]:
    """The kit's file-level metadata of a manifest (kind, view rule, provenance...)."""
    schema = pq.read_schema(path)
    out: dict[str, Any] = {}
    for key in ("kind", "view_rule", "mirror_root"):
        out[key] = _meta_get(schema, key)
    prov = _meta_get(schema, "provenance")
    out["provenance"] = json.loads(prov) if prov else {}
    return out


def check_schema(schema: pa.Schema, kind: str, path: str | Path) -> None:
    """Raise a one-line :class:`KitError` naming the first column that is missing or mistyped."""
    expected = SCHEMAS[kind]
    for field in expected:
        idx = schema.get_field_index(field.name)
        if idx < 0:
            raise KitError(f"not a {kind} manifest: column {field.name!r} is missing", path=path)
        got = schema.field(idx).type
        if not got.equals(field.type):
            raise KitError(
                f"column {field.name!r} has type {got}, expected {field.type} ({kind} manifest)",
                path=path,
            )


def _first_sample(table: pa.Table, bad: np.ndarray) -> str:
    row = int(np.flatnonzero(bad)[0])
    return (
        f"{int(bad.sum())} row(s), the first sample_id {table.column('sample_id')[row].as_py()!r}"
    )


def check_values(table: pa.Table, kind: str, path: str | Path) -> None:
    """Raise a one-line :class:`KitError` unless every column the schema marks non-nullable
    is non-null in every row, and finite where it holds numbers (the calibration, the camera
    poses). The nullable columns (poses, confidences, landmarks, labels) may hold anything:
    what is wrong there is ``clean``'s to find and report."""
    for field in SCHEMAS[kind]:
        if field.nullable:
            continue
        col = table.column(field.name).combine_chunks()
        if not len(col):
            return  # no rows: nothing to check (a stage that needs rows says so)
        if col.null_count:
            bad = col.is_null().to_numpy(zero_copy_only=False)
            raise KitError(
                f"column {field.name!r} is null in {_first_sample(table, bad)}; every row needs it",
                path=path,
            )
        numbers = None
        if pa.types.is_floating(field.type):
            numbers = col.to_numpy(zero_copy_only=False).reshape(len(col), 1)
        elif pa.types.is_fixed_size_list(field.type) and pa.types.is_floating(
            field.type.value_type
        ):
            # a null inside a list reads as NaN
            numbers = col.flatten().to_numpy(zero_copy_only=False).reshape(len(col), -1)
        if numbers is not None:
            bad = ~np.isfinite(numbers).all(axis=1)
            if bad.any():
                raise KitError(
                    f"column {field.name!r} holds a non-finite number (NaN or infinite, or a "
                    f"null inside it) in {_first_sample(table, bad)}",
                    path=path,
                )


def read_manifest(path: str | Path, kinds: tuple[str, ...] | str = LABELLED_KINDS) -> pd.DataFrame:
    """Read a manifest, checking its kind, schema and values (:func:`check_values`: what
    every row needs is non-null and finite); ``df.attrs`` holds its metadata.

    Arrays come back as numpy ``object`` cells holding flat float64 arrays (or
    ``None``); use :func:`stack_column` to get ``(N, 21, 3)`` arrays.
    """
    path = Path(path)
    if isinstance(kinds, str):
        kinds = (kinds,)
    if not path.is_file():
        raise KitError("manifest not found", path=path)
    try:
        schema = pq.read_schema(path)
    except (pa.ArrowInvalid, OSError) as err:
        raise KitError(f"not a readable parquet file ({err})", path=path) from None
    kind = _meta_get(schema, "kind")
    if kind is None:
        raise KitError("not a show3d-kit manifest (no show3d_kit.kind metadata)", path=path)
    if kind not in kinds:
        raise KitError(f"is a {kind!r} manifest, expected one of {', '.join(kinds)}", path=path)
    check_schema(schema, kind, path)
    view_rule = _meta_get(schema, "view_rule")
    if view_rule not in VIEW_RULES:
        raise KitError(f"unknown view rule {view_rule!r} in metadata", path=path)
    table = pq.read_table(path)
    check_values(table, kind, path)
    df = table.to_pandas()
    df.attrs.update(manifest_metadata(path))
    df.attrs["path"] = str(path)
    dupes = df["sample_id"].duplicated()
    if dupes.any():
        raise KitError(f"duplicate sample_id {df['sample_id'][dupes].iloc[0]!r}", path=path)
    return df


def write_manifest(
    df: pd.DataFrame,
    path: str | Path,
    kind: str,
    *,
    view_rule: str,
    mirror_root: str | Path | None = None,
    provenance: dict[str, Any] | None = None,
) -> None:
    """Write ``df`` as a ``kind`` manifest, atomically, with the schema enforced."""
    schema = SCHEMAS[kind]
    if view_rule not in VIEW_RULES:
        raise KitError(f"unknown view rule {view_rule!r}; expected one of {', '.join(VIEW_RULES)}")
    missing = [f.name for f in schema if f.name not in df.columns]
    if missing:
        raise KitError(
            f"cannot write {kind} manifest: columns missing: {', '.join(missing)}", path=path
        )
    arrays = []
    for field in schema:
        col = df[field.name]
        if pa.types.is_fixed_size_list(field.type):
            values = [
                None if v is None else np.asarray(v, dtype=np.float64).reshape(-1).tolist()
                for v in col
            ]
            arrays.append(pa.array(values, type=field.type))
        else:
            arrays.append(pa.array(col.tolist(), type=field.type))
    meta = {
        b"show3d_kit.kind": kind.encode(),
        b"show3d_kit.view_rule": view_rule.encode(),
        b"show3d_kit.mirror_root": str(mirror_root or "").encode(),
        b"show3d_kit.provenance": strict_json.dumps(
            provenance or {}, default=str, indent=None
        ).encode(),
    }
    table = pa.Table.from_arrays(arrays, schema=schema.with_metadata(meta))
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)


def stack_column(
    df: pd.DataFrame, column: str, shape: tuple[int, ...] = (NUM_JOINTS, 3)
) -> tuple[np.ndarray, np.ndarray]:
    """``(values, present)``: a column of flat arrays as ``(N, *shape)`` float64, NaN where null."""
    n = len(df)
    out = np.full((n, *shape), np.nan, dtype=np.float64)
    present = np.zeros(n, dtype=bool)
    for i, v in enumerate(df[column].to_numpy()):
        if v is not None:
            out[i] = np.asarray(v, dtype=np.float64).reshape(shape)
            present[i] = True
    return out, present


def labels_of(df: pd.DataFrame) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """``{hand: (field (N, 21, 3) world mm, has_target (N,))}`` for both hands."""
    return {hand: stack_column(df, label_column(hand)) for hand in HANDS}


def camera_matrices(df: pd.DataFrame, cam: str) -> tuple[np.ndarray, np.ndarray]:
    """``(K (N, 3, 3), T_world_from_cam (N, 4, 4))`` of one view for every row."""
    n = len(df)
    K = np.zeros((n, 3, 3))
    K[:, 0, 0] = df[f"{cam}_fx_px"].to_numpy()
    K[:, 1, 1] = df[f"{cam}_fy_px"].to_numpy()
    K[:, 0, 2] = df[f"{cam}_cx_px"].to_numpy()
    K[:, 1, 2] = df[f"{cam}_cy_px"].to_numpy()
    K[:, 2, 2] = 1.0
    T, _ = stack_column(df, f"{cam}_T_world_from_cam_mm", (4, 4))
    return K, T
