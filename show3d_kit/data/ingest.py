"""Ingest: a SHOW3D mirror and an official manifest into ``raw.parquet``.

One row per sampled frame (schema: :mod:`show3d_kit.data.schema`), with both
views' calibration, the annotations as given, and the labels built by the
official rule (:mod:`show3d_kit.data.label_rule`):

- a frame untracked under the view rule (``headset0``: headset0's
  ``is_synthesized``, as the starter kit's ``labels.jsonl``; ``both``: either
  view's) has no target at all;
- the object must have a pose with confidence > 0.5, else neither hand has a target;
- a hand has a target when its confidence is > 0.5 and it has landmarks.

A hand whose landmarks hold a NaN or infinite coordinate is kept as it is (its label
follows the rule as written: non-finite where the joint is); ``clean`` rejects the
frame (``non_finite_landmarks``) and the summary counts such hands.

Frames: for a train manifest (recordings), every frame of headset0's calibration
whose index is a multiple of ``60 / fps`` (and that headset1 also calibrates);
for a test manifest (frames), exactly its frames. A frame manifest may point at
recordings without annotation files (the test set): those frames get no target.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from show3d_kit.constants import HANDS, NUM_JOINTS, VIDEO_FPS, VIEW_RULES, VIEWS, make_sample_id
from show3d_kit.data.glb import read_glb
from show3d_kit.data.label_rule import MeshIndex, fields_indexed, hand_has_target, object_is_valid
from show3d_kit.data.official_manifests import OfficialManifest, read_official_manifest
from show3d_kit.data.official_mirror import (
    Calibration,
    RecordingPaths,
    read_calibration,
    read_hand_poses,
    read_object_poses,
)
from show3d_kit.data.schema import write_manifest
from show3d_kit.errors import KitError
from show3d_kit.progress import progress_bar
from show3d_kit.provenance import provenance


@dataclass(frozen=True)
class IngestSummary:
    recordings: int
    frames: int
    untracked_frames: int
    frames_without_object: int
    targets: dict[str, int]
    #: Hands whose landmarks hold a NaN or infinite coordinate: kept, for clean to reject.
    non_finite_landmarks: int = 0

    def lines(self) -> list[str]:
        return [
            f"recordings            {self.recordings}",
            f"frames                {self.frames}",
            f"untracked frames      {self.untracked_frames}",
            f"no valid object pose  {self.frames_without_object}",
            f"left targets          {self.targets['left']}",
            f"right targets         {self.targets['right']}",
            f"non-finite landmarks  {self.non_finite_landmarks} hands (kept; clean rejects them)",
        ]


class MeshLibrary:
    """Object meshes by alias, read and indexed once each."""

    def __init__(self, meshes_dir: Path):
        self.meshes_dir = meshes_dir
        self._cache: dict[str, MeshIndex] = {}

    def get(self, alias: str) -> MeshIndex:
        if alias not in self._cache:
            path = self.meshes_dir / f"{alias}.glb"
            if not path.is_file():
                raise KitError(
                    f"no mesh for object {alias!r} (pass --meshes DIR with <alias>.glb files)",
                    path=path,
                )
            self._cache[alias] = MeshIndex(read_glb(path).vertices_mm)
        return self._cache[alias]


def frame_step(fps: float) -> int:
    """Frames of the 60 fps videos between two sampled frames."""
    step = VIDEO_FPS / fps
    if fps <= 0 or abs(step - round(step)) > 1e-9:
        raise KitError(f"--fps {fps} does not divide the videos' {VIDEO_FPS} fps")
    return int(round(step))


def _is_untracked(view_rule: str, synthesized: dict[str, bool]) -> bool:
    if view_rule == "headset0":
        return synthesized["headset0"]
    return any(synthesized.values())


def _recording_rows(
    paths: RecordingPaths,
    alias: str,
    frames: list[int] | None,
    step: int,
    view_rule: str,
    meshes: MeshLibrary,
    require_annotations: bool,
) -> list[dict[str, Any]]:
    for view in VIEWS:
        if not paths.video(view).is_file():
            raise KitError("video not found", path=paths.video(view))
    calib: dict[str, Calibration] = {v: read_calibration(paths.calibration(v)) for v in VIEWS}
    if require_annotations or paths.object_pose.is_file():
        object_poses = read_object_poses(paths.object_pose)
    else:
        object_poses = {}
    if require_annotations or paths.hand_pose.is_file():
        hand_poses = read_hand_poses(paths.hand_pose)
    else:
        hand_poses = {}

    if frames is None:
        frames = sorted(
            f for f in calib["headset0"].frames if f % step == 0 and f in calib["headset1"].frames
        )
    else:
        for f in frames:
            for v in VIEWS:
                if f not in calib[v].frames:
                    raise KitError(f"frame {f} has no T_WorldFromCamera", path=paths.calibration(v))

    rows: list[dict[str, Any]] = []
    for f in frames:
        row: dict[str, Any] = {
            "sample_id": make_sample_id(paths.subject_id, paths.scene_id, f),
            "subject_id": paths.subject_id,
            "scene_id": paths.scene_id,
            "object_alias": alias,
            "frame_index": f,
        }
        synthesized = {}
        for cam, view in zip(("cam0", "cam1"), VIEWS):
            c = calib[view]
            fr = c.frames[f]
            row.update(
                {
                    f"{cam}_fx_px": c.fx_px,
                    f"{cam}_fy_px": c.fy_px,
                    f"{cam}_cx_px": c.cx_px,
                    f"{cam}_cy_px": c.cy_px,
                    f"{cam}_width_px": c.width_px,
                    f"{cam}_height_px": c.height_px,
                    f"{cam}_T_world_from_cam_mm": fr.T_world_from_cam_mm,
                    f"{cam}_is_synthesized": fr.is_synthesized,
                }
            )
            synthesized[view] = fr.is_synthesized
        row["is_untracked"] = _is_untracked(view_rule, synthesized)
        pose = object_poses.get(f)
        row["object_confidence"] = None if pose is None else pose.confidence
        row["object_R_world_from_object"] = None if pose is None else pose.R_world_from_object
        row["object_t_world_mm"] = None if pose is None else pose.t_world_mm
        hands = hand_poses.get(f, {})
        for hand in HANDS:
            hp = hands.get(hand)
            row[f"{hand}_confidence"] = None if hp is None else hp.confidence
            row[f"{hand}_landmarks_world_mm"] = None if hp is None else hp.landmarks_world_mm
            row[f"{hand}_to_object_mm"] = None
        rows.append(row)

    # Labels, batched per recording through the mesh's spatial index.
    jobs: list[tuple[int, str]] = []
    for i, row in enumerate(rows):
        if row["is_untracked"] or not object_is_valid(row["object_confidence"]):
            continue
        for hand in HANDS:
            if hand_has_target(row[f"{hand}_confidence"], row[f"{hand}_landmarks_world_mm"]):
                jobs.append((i, hand))
    if jobs:
        index = meshes.get(alias)
        R = np.stack([rows[i]["object_R_world_from_object"] for i, _ in jobs])
        t = np.stack([rows[i]["object_t_world_mm"] for i, _ in jobs])
        joints = np.stack([rows[i][f"{hand}_landmarks_world_mm"] for i, hand in jobs])
        fields = fields_indexed(index, R, t, joints)
        for (i, hand), fld in zip(jobs, fields):
            rows[i][f"{hand}_to_object_mm"] = fld
    return rows


def ingest(
    root: str | Path,
    manifest: str | Path,
    out: str | Path,
    *,
    fps: float = 10.0,
    meshes_dir: str | Path | None = None,
    view_rule: str = "headset0",
    progress: bool = True,
) -> IngestSummary:
    """Read the mirror's recordings named by ``manifest`` and write ``out`` (kind raw)."""
    root = Path(root)
    if not (root / "scenes").is_dir():
        raise KitError("not a SHOW3D mirror: no scenes/ folder", path=root)
    if view_rule not in VIEW_RULES:
        raise KitError(f"unknown view rule {view_rule!r}; expected one of {', '.join(VIEW_RULES)}")
    man: OfficialManifest = read_official_manifest(manifest)
    step = frame_step(fps) if not man.is_frame_manifest else 0
    meshes = MeshLibrary(Path(meshes_dir) if meshes_dir else root / "objects")
    frames_by_rec: dict[tuple[str, str], list[int]] = {}
    for fr in man.frames or ():
        frames_by_rec.setdefault((fr.subject_id, fr.scene_id), []).append(fr.frame_index)

    rows: list[dict[str, Any]] = []
    for lineno, rec in enumerate(
        progress_bar(man.recordings, desc="ingest", unit="rec", disable=not progress), 1
    ):
        paths = RecordingPaths(root, rec.subject_id, rec.scene_id)
        if not paths.scene_dir.is_dir():
            raise KitError(
                f"scene {rec.subject_id}/{rec.scene_id} of the manifest is not in the mirror {root}",
                path=man.path,
                where=f"recording {lineno}",
            )
        frames = (
            sorted(frames_by_rec[(rec.subject_id, rec.scene_id)]) if man.is_frame_manifest else None
        )
        rows.extend(
            _recording_rows(
                paths, rec.object_alias, frames, step, view_rule, meshes, not man.is_frame_manifest
            )
        )
    if not rows:
        raise KitError(
            "no frames sampled: the manifest's recordings have no calibrated frames", path=man.path
        )
    df = pd.DataFrame(rows)
    config = {
        "root": str(root),
        "manifest": str(manifest),
        "fps": fps,
        "view_rule": view_rule,
        "meshes_dir": str(meshes.meshes_dir),
    }
    write_manifest(
        df,
        out,
        "raw",
        view_rule=view_rule,
        mirror_root=root.resolve(),
        provenance=provenance(config, {"manifest": manifest}),
    )
    has = {h: int(df[f"{h}_to_object_mm"].notna().sum()) for h in HANDS}
    non_finite = sum(
        sum(lm is not None and not np.isfinite(lm).all() for lm in df[f"{h}_landmarks_world_mm"])
        for h in HANDS
    )
    return IngestSummary(
        recordings=len(man.recordings),
        frames=len(df),
        untracked_frames=int(df["is_untracked"].sum()),
        frames_without_object=int((~df["object_confidence"].map(object_is_valid)).sum()),
        targets=has,
        non_finite_landmarks=int(non_finite),
    )


__all__ = ["IngestSummary", "MeshLibrary", "frame_step", "ingest", "NUM_JOINTS"]
