"""The list of frames to predict: an official test manifest (``.jsonl``) or a kit parquet manifest.

The official test manifest (docs/format.md "A mirror on disk",
``test_manifest_5fps_202607.jsonl``) has
one JSON object a line with ``sample_id``, ``subject_id``, ``scene_id``,
``frame_index`` and ``object_alias``. A parquet manifest of any kind
(:func:`show3d_kit.data.schema.read_manifest`) gives the same columns.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from show3d_kit.constants import make_sample_id
from show3d_kit.errors import KitError

TEST_MANIFEST_KEYS = ("frame_index", "object_alias", "sample_id", "scene_id", "subject_id")


@dataclasses.dataclass(frozen=True)
class FrameList:
    """The frames of a manifest, in its order."""

    sample_ids: np.ndarray
    subject_ids: np.ndarray
    scene_ids: np.ndarray
    frame_index: np.ndarray
    object_alias: np.ndarray
    path: str

    def __len__(self) -> int:
        return int(self.sample_ids.shape[0])


def _read_test_jsonl(path: Path) -> FrameList:
    import orjson

    cols: dict[str, list] = {k: [] for k in TEST_MANIFEST_KEYS}
    seen: dict[str, int] = {}
    with open(path, "rb") as fh:
        for lineno, raw in enumerate(fh, 1):
            if not raw.strip():
                continue
            try:
                obj = orjson.loads(raw)
            except orjson.JSONDecodeError as err:
                raise KitError(
                    f"is not valid JSON ({err})", path=path, where=f"line {lineno}"
                ) from None
            if not isinstance(obj, dict) or any(k not in obj for k in TEST_MANIFEST_KEYS):
                raise KitError(
                    f"a test manifest row needs the keys {', '.join(TEST_MANIFEST_KEYS)}",
                    path=path,
                    where=f"line {lineno}",
                )
            sid, fi = obj["sample_id"], obj["frame_index"]
            if isinstance(fi, bool) or not isinstance(fi, int) or not 0 <= fi < 2**63:
                raise KitError(
                    f"frame_index {fi!r} is not a non-negative integer",
                    path=path,
                    where=f"line {lineno}",
                )
            expect = make_sample_id(obj["subject_id"], obj["scene_id"], fi)
            if sid != expect:
                raise KitError(
                    f"sample_id {sid!r} does not match its subject, scene and frame ({expect!r})",
                    path=path,
                    where=f"line {lineno}",
                )
            if sid in seen:
                raise KitError(
                    f"duplicate sample_id {sid!r} (first on line {seen[sid]})",
                    path=path,
                    where=f"line {lineno}",
                )
            seen[sid] = lineno
            for k in TEST_MANIFEST_KEYS:
                cols[k].append(obj[k])
    if not seen:
        raise KitError("empty manifest: no frames", path=path)
    return FrameList(
        sample_ids=np.asarray(cols["sample_id"], dtype=str),
        subject_ids=np.asarray(cols["subject_id"], dtype=str),
        scene_ids=np.asarray(cols["scene_id"], dtype=str),
        frame_index=np.asarray(cols["frame_index"], dtype=np.int64),
        object_alias=np.asarray(cols["object_alias"], dtype=str),
        path=str(path),
    )


def read_frame_list(path: str | Path) -> FrameList:
    """Frames of a test manifest ``.jsonl`` or of a parquet manifest (any kind)."""
    path = Path(path)
    if not path.is_file():
        raise KitError("manifest not found", path=path)
    if path.suffix.lower() == ".parquet":
        from show3d_kit.data.schema import SCHEMAS, read_manifest

        df = read_manifest(path, tuple(SCHEMAS))
        if len(df) == 0:
            raise KitError("empty manifest: no frames", path=path)
        return FrameList(
            sample_ids=df["sample_id"].to_numpy().astype(str),
            subject_ids=df["subject_id"].to_numpy().astype(str),
            scene_ids=df["scene_id"].to_numpy().astype(str),
            frame_index=df["frame_index"].to_numpy().astype(np.int64),
            object_alias=df["object_alias"].to_numpy().astype(str),
            path=str(path),
        )
    return _read_test_jsonl(path)
