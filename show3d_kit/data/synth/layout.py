"""The official files of one recording (docs/format.md "A mirror on disk").

Paths below the mirror root::

    scenes/<subject>/<scene>/headset0.mp4, headset1.mp4
    scenes/<subject>/<scene>/camera_calibration/headset0.json, headset1.json
    scenes/<subject>/<scene>/metadata/frame_info.json
    object_pose/v1/scenes/<subject>/<scene>/object_pose.json
    hand_pose/v2/scenes/<subject>/<scene>/hand_pose.json

Numbers are rounded (positions to 1 um, rotations to 1e-7) so the JSON is
small and byte-identical for a given seed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np

from show3d_kit import strict_json
from show3d_kit.constants import HAND_POSE_KEYS, HANDS, VIDEO_FPS, VIEWS
from show3d_kit.data.synth.corrupt import Annotations
from show3d_kit.data.synth.headset import Intrinsics
from show3d_kit.errors import KitError


def scene_dir(root: Path, subject: str, scene: str) -> Path:
    return root / "scenes" / subject / scene


def object_pose_path(root: Path, subject: str, scene: str) -> Path:
    return root / "object_pose" / "v1" / "scenes" / subject / scene / "object_pose.json"


def hand_pose_path(root: Path, subject: str, scene: str) -> Path:
    return root / "hand_pose" / "v2" / "scenes" / subject / scene / "hand_pose.json"


def _r(a: np.ndarray, decimals: int) -> Any:
    return np.round(np.asarray(a, dtype=np.float64), decimals).tolist()


def _dump(path: Path, doc: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(strict_json.dumps(doc, separators=(",", ":"), indent=None), encoding="utf-8")


def calibration_doc(intr: Intrinsics, ann: Annotations, view: int) -> dict[str, Any]:
    """``camera_calibration/headsetN.json``: pinhole intrinsics and per-frame ``T_WorldFromCamera``."""
    T = ann.T_world_from_cam[view]
    by_index = {}
    for f in range(T.shape[0]):
        M = np.round(T[f], 7)
        M[:3, 3] = np.round(T[f, :3, 3], 3)
        by_index[str(f)] = {
            "T_WorldFromCamera": M.tolist(),
            "is_synthesized": bool(ann.synthesized[view, f]),
        }
    return {
        "DistortionModel": "PinholePlane",
        "fx": intr.fx_px,
        "fy": intr.fy_px,
        "cx": intr.cx_px,
        "cy": intr.cy_px,
        "ImageSizeX": intr.width_px,
        "ImageSizeY": intr.height_px,
        "T_WorldFromCamera_by_index": by_index,
    }


def object_pose_doc(ann: Annotations) -> dict[str, Any]:
    """``object_pose.json``: confidence, ``R`` (world from object) and ``t`` (mm; 3x1 when ``t_column``)."""
    out = {}
    for f in np.flatnonzero(ann.object_present):
        t = _r(ann.t_obj_mm[f], 3)
        out[str(int(f))] = {
            "confidence": round(float(ann.object_confidence[f]), 4),
            "R": _r(ann.R_obj[f], 7),
            "t": [[x] for x in t] if ann.t_column else t,
        }
    return out


def hand_pose_doc(ann: Annotations) -> dict[str, Any]:
    """``hand_pose.json`` (v2): per frame, ``hand_poses`` "0" (left) and "1" (right) where present."""
    out = {}
    for f in range(ann.hand_present.shape[1]):
        poses = {}
        for h, hand in enumerate(HANDS):
            if not ann.hand_present[h, f]:
                continue
            lm = None if ann.landmarks_null[h, f] else _r(ann.landmarks_mm[h, f], 3)
            poses[HAND_POSE_KEYS[hand]] = {
                "confidence": round(float(ann.hand_confidence[h, f]), 4),
                "landmarks_3d_mm": lm,
            }
        out[str(f)] = {"hand_poses": poses}
    return out


def write_annotations(
    root: Path, subject: str, scene: str, intr: Intrinsics, ann: Annotations
) -> None:
    """Every JSON file of one recording."""
    sdir = scene_dir(root, subject, scene)
    for view, name in enumerate(VIEWS):
        _dump(sdir / "camera_calibration" / f"{name}.json", calibration_doc(intr, ann, view))
    _dump(
        sdir / "metadata" / "frame_info.json",
        {"fps": VIDEO_FPS, "num_frames": int(ann.messy.shape[0])},
    )
    _dump(object_pose_path(root, subject, scene), object_pose_doc(ann))
    _dump(hand_pose_path(root, subject, scene), hand_pose_doc(ann))


class VideoPair:
    """The two monochrome MP4 videos of a recording (``mp4v``, 60 fps, grey as 3 equal channels)."""

    def __init__(self, root: Path, subject: str, scene: str, intr: Intrinsics):
        sdir = scene_dir(root, subject, scene)
        sdir.mkdir(parents=True, exist_ok=True)
        fourcc = cv2.VideoWriter_fourcc(*"mp4v")
        self._writers = []
        for name in VIEWS:
            w = cv2.VideoWriter(
                str(sdir / f"{name}.mp4"), fourcc, float(VIDEO_FPS), (intr.width_px, intr.height_px)
            )
            if not w.isOpened():
                raise KitError("OpenCV cannot open an mp4v video writer", path=sdir / f"{name}.mp4")
            self._writers.append(w)

    def write(self, view: int, grey: np.ndarray) -> None:
        self._writers[view].write(cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR))

    def close(self) -> None:
        for w in self._writers:
            w.release()
