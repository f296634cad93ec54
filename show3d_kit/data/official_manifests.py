"""The official manifests: the train manifest (recordings) and the test manifest (frames).

- Train: one JSON object a line, keys ``subject_id``, ``scene_id``, ``object_alias``.
- Test: one JSON object a line, keys ``sample_id``, ``subject_id``, ``scene_id``,
  ``frame_index``, ``object_alias``.

:func:`read_official_manifest` tells them apart by their keys and checks every
line (its alias against its scene id, its sample id against its parts).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from show3d_kit.constants import make_sample_id, object_alias_of_scene
from show3d_kit.errors import KitError

RECORDING_KEYS = frozenset({"subject_id", "scene_id", "object_alias"})
FRAME_KEYS = frozenset({"sample_id", "subject_id", "scene_id", "frame_index", "object_alias"})


@dataclass(frozen=True)
class RecordingRef:
    """One line of the train manifest."""

    subject_id: str
    scene_id: str
    object_alias: str


@dataclass(frozen=True)
class FrameRef:
    """One line of the test manifest."""

    sample_id: str
    subject_id: str
    scene_id: str
    frame_index: int
    object_alias: str


@dataclass(frozen=True)
class OfficialManifest:
    """A parsed manifest: ``recordings`` always; ``frames`` only for a frame manifest."""

    path: Path
    recordings: tuple[RecordingRef, ...]
    frames: tuple[FrameRef, ...] | None

    @property
    def is_frame_manifest(self) -> bool:
        return self.frames is not None


def read_official_manifest(path: str | Path) -> OfficialManifest:
    """Read a train (recordings) or test (frames) manifest, one clear error per bad line."""
    path = Path(path)
    if not path.is_file():
        raise KitError("manifest not found", path=path)
    recordings: dict[tuple[str, str], RecordingRef] = {}
    frames: list[FrameRef] = []
    kind: str | None = None
    seen: set[str] = set()
    with open(path, "rb") as f:
        for lineno, raw in enumerate(f, 1):
            where = f"line {lineno}"
            try:
                line = raw.decode("utf-8")
            except UnicodeDecodeError as err:
                raise KitError(
                    f"not UTF-8 text (byte {err.start})", path=path, where=where
                ) from None
            if not line.strip():
                continue
            try:
                row = json.loads(line)
            except json.JSONDecodeError as err:
                raise KitError(f"not valid JSON ({err.msg})", path=path, where=where) from None
            except ValueError as err:  # e.g. an integer of more digits than Python parses
                raise KitError(f"not valid JSON ({err})", path=path, where=where) from None
            if not isinstance(row, dict):
                raise KitError("expected a JSON object", path=path, where=where)
            keys = set(row)
            line_kind = "frames" if "frame_index" in keys else "recordings"
            expected = FRAME_KEYS if line_kind == "frames" else RECORDING_KEYS
            if keys != expected:
                missing, extra = sorted(expected - keys), sorted(keys - expected)
                raise KitError(
                    f"expected keys {sorted(expected)}; missing {missing}, unexpected {extra}",
                    path=path,
                    where=where,
                )
            if kind is None:
                kind = line_kind
            elif kind != line_kind:
                raise KitError(
                    f"mixes a {line_kind} line into a {kind} manifest", path=path, where=where
                )
            subject, scene, alias = (
                str(row["subject_id"]),
                str(row["scene_id"]),
                str(row["object_alias"]),
            )
            if object_alias_of_scene(scene) != alias:
                raise KitError(
                    f"object_alias {alias!r} does not match scene {scene!r}", path=path, where=where
                )
            recordings.setdefault((subject, scene), RecordingRef(subject, scene, alias))
            if line_kind == "frames":
                fi = row["frame_index"]
                if not isinstance(fi, int) or isinstance(fi, bool) or not 0 <= fi < 2**63:
                    raise KitError(
                        f"frame_index {fi!r} is not a non-negative integer", path=path, where=where
                    )
                sid = make_sample_id(subject, scene, fi)
                if row["sample_id"] != sid:
                    raise KitError(
                        f"sample_id {row['sample_id']!r}, expected {sid!r}", path=path, where=where
                    )
                if sid in seen:
                    raise KitError(f"duplicate sample_id {sid!r}", path=path, where=where)
                seen.add(sid)
                frames.append(FrameRef(sid, subject, scene, fi, alias))
    if kind is None:
        raise KitError("manifest is empty", path=path)
    return OfficialManifest(
        path, tuple(recordings.values()), tuple(frames) if kind == "frames" else None
    )
