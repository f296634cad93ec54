"""Reading an official SHOW3D mirror, exactly as docs/format.md "A mirror on disk"
lays it out.

Layout (``<root>`` is the mirror)::

    <root>/scenes/<subject>/<scene>/headset0.mp4, headset1.mp4
    <root>/scenes/<subject>/<scene>/camera_calibration/headset0.json, headset1.json
    <root>/scenes/<subject>/<scene>/metadata/frame_info.json
    <root>/object_pose/v1/scenes/<subject>/<scene>/object_pose.json
    <root>/hand_pose/v2/scenes/<subject>/<scene>/hand_pose.json

Every reader returns frozen dataclasses keyed by frame index and raises one
:class:`KitError` naming the file (and frame) for anything malformed.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from show3d_kit.constants import HAND_POSE_KEYS, HANDS, NUM_JOINTS
from show3d_kit.errors import KitError


@dataclass(frozen=True)
class RecordingPaths:
    """Where one recording's files lie in a mirror."""

    root: Path
    subject_id: str
    scene_id: str

    @property
    def scene_dir(self) -> Path:
        return self.root / "scenes" / self.subject_id / self.scene_id

    def video(self, view: str) -> Path:
        return self.scene_dir / f"{view}.mp4"

    def calibration(self, view: str) -> Path:
        return self.scene_dir / "camera_calibration" / f"{view}.json"

    @property
    def frame_info(self) -> Path:
        return self.scene_dir / "metadata" / "frame_info.json"

    @property
    def object_pose(self) -> Path:
        return (
            self.root
            / "object_pose"
            / "v1"
            / "scenes"
            / self.subject_id
            / self.scene_id
            / "object_pose.json"
        )

    @property
    def hand_pose(self) -> Path:
        return (
            self.root
            / "hand_pose"
            / "v2"
            / "scenes"
            / self.subject_id
            / self.scene_id
            / "hand_pose.json"
        )


@dataclass(frozen=True)
class CameraFrame:
    """One view's pose at one frame."""

    T_world_from_cam_mm: np.ndarray  # (4, 4), translation in mm
    is_synthesized: bool


@dataclass(frozen=True)
class Calibration:
    """``camera_calibration/headsetN.json``: pinhole intrinsics and per-frame poses."""

    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    width_px: int
    height_px: int
    frames: dict[int, CameraFrame]


@dataclass(frozen=True)
class ObjectPose:
    """One frame of ``object_pose.json``: world-from-object, translation in mm."""

    confidence: float
    R_world_from_object: np.ndarray  # (3, 3)
    t_world_mm: np.ndarray  # (3,)


@dataclass(frozen=True)
class HandPose:
    """One hand at one frame (hand pose v2); ``landmarks_world_mm`` is None when null."""

    confidence: float
    landmarks_world_mm: np.ndarray | None  # (21, 3)


#: Per frame: hand name -> pose; a hand whose key is absent is absent here.
HandFrame = dict[str, HandPose]


def load_json(path: Path, what: str) -> Any:
    """Parse a JSON file, or raise one clear line naming it."""
    if not path.is_file():
        raise KitError(f"{what} not found", path=path)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as err:
        raise KitError(f"{what} is unreadable ({err})", path=path) from None
    except json.JSONDecodeError as err:
        raise KitError(
            f"{what} is not valid JSON (line {err.lineno}, column {err.colno}: {err.msg})",
            path=path,
        ) from None
    except (ValueError, RecursionError) as err:  # an integer of too many digits, deep nesting
        raise KitError(f"{what} is not valid JSON ({err})", path=path) from None


def load_json_object(path: Path, what: str) -> dict[str, Any]:
    """:func:`load_json` for files whose top level must be a JSON object."""
    doc = load_json(path, what)
    if not isinstance(doc, dict):
        raise KitError(f"{what} is not a JSON object", path=path)
    return doc


def _frame_key(key: str, path: Path) -> int:
    """A frame key as the official reader looks it up: ``str(frame_index)``, nothing else."""
    if not (isinstance(key, str) and key.isascii() and key.isdigit() and str(int(key)) == key):
        raise KitError(
            f"frame key {key!r} is not a frame index (digits, no sign or leading zero)", path=path
        )
    return int(key)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _matrix(
    value: Any, shape: tuple[int, ...], path: Path, where: str, *, finite: bool = True
) -> np.ndarray:
    """An array of numbers of exactly ``shape`` (``t`` alone may also be given as 3x1), finite
    unless ``finite`` is False."""
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError):  # ragged
        raise KitError(f"expected an array of shape {shape}", path=path, where=where) from None
    if arr.dtype.kind not in "fiu":  # strings, booleans, null, numbers too large for a float
        raise KitError(f"expected numbers in an array of shape {shape}", path=path, where=where)
    if arr.shape != shape and not (shape == (3,) and arr.shape == (3, 1)):
        raise KitError(f"expected shape {shape}, got {arr.shape}", path=path, where=where)
    arr = arr.astype(np.float64)
    if finite and not np.isfinite(arr).all():
        raise KitError(f"array of shape {shape} holds a non-finite number", path=path, where=where)
    return arr.reshape(shape)


def _number(doc: dict[str, Any], key: str, path: Path, *, positive: bool = False) -> float:
    value = doc[key]
    if not _is_number(value):
        raise KitError(f"{key} is {value!r}, expected a number", path=path)
    try:
        number = float(value)
    except OverflowError:
        raise KitError(f"{key} is too large for a number", path=path) from None
    if not np.isfinite(number) or (positive and number <= 0):
        expected = "a finite number > 0" if positive else "a finite number"
        raise KitError(f"{key} is {value!r}, expected {expected}", path=path)
    return number


def _size(doc: dict[str, Any], key: str, path: Path) -> int:
    value = doc[key]
    if not isinstance(value, int) or isinstance(value, bool) or value <= 0:
        raise KitError(f"{key} is {value!r}, expected a positive integer (pixels)", path=path)
    return value


def read_calibration(path: Path) -> Calibration:
    """Read ``camera_calibration/headsetN.json`` (PinholePlane, per-frame ``T_WorldFromCamera``)."""
    doc = load_json_object(path, "camera calibration")
    model = doc.get("DistortionModel")
    if model != "PinholePlane":
        raise KitError(
            f"DistortionModel is {model!r}, expected 'PinholePlane' (undistorted videos)", path=path
        )
    try:
        intr = {
            k: _number(doc, k, path, positive=k in ("fx", "fy")) for k in ("fx", "fy", "cx", "cy")
        }
        width, height = _size(doc, "ImageSizeX", path), _size(doc, "ImageSizeY", path)
        by_index = doc["T_WorldFromCamera_by_index"]
    except KeyError as err:
        raise KitError(f"camera calibration lacks key {err.args[0]!r}", path=path) from None
    if not isinstance(by_index, dict):
        raise KitError("T_WorldFromCamera_by_index is not an object", path=path)
    frames: dict[int, CameraFrame] = {}
    for key, entry in by_index.items():
        idx = _frame_key(key, path)
        where = f"frame {key}"
        if not isinstance(entry, dict) or "T_WorldFromCamera" not in entry:
            raise KitError("entry lacks T_WorldFromCamera", path=path, where=where)
        T = _matrix(entry["T_WorldFromCamera"], (4, 4), path, where)
        synthesized = entry.get("is_synthesized", False)
        if not isinstance(synthesized, bool):
            # the official reader takes bool(value): "false" would be true there
            raise KitError(
                f"is_synthesized is {synthesized!r}, expected true or false", path=path, where=where
            )
        frames[idx] = CameraFrame(T_world_from_cam_mm=T, is_synthesized=synthesized)
    return Calibration(intr["fx"], intr["fy"], intr["cx"], intr["cy"], width, height, frames)


def read_object_poses(path: Path) -> dict[int, ObjectPose]:
    """Read ``object_pose.json``; ``t`` may be given as 3 or as 3x1."""
    doc = load_json_object(path, "object pose")
    out: dict[int, ObjectPose] = {}
    for key, entry in doc.items():
        idx = _frame_key(key, path)
        where = f"frame {key}"
        if not isinstance(entry, dict):
            raise KitError("object pose entry is not an object", path=path, where=where)
        try:
            conf = _confidence(entry["confidence"], path, where)
            R = _matrix(entry["R"], (3, 3), path, where)
            t = _matrix(entry["t"], (3,), path, where)
        except KeyError as err:
            raise KitError(
                f"object pose lacks key {err.args[0]!r}", path=path, where=where
            ) from None
        out[idx] = ObjectPose(conf, R, t)
    return out


def _confidence(value: Any, path: Path, where: str) -> float:
    if not _is_number(value) or not np.isfinite(float(value)):
        raise KitError(f"confidence is {value!r}, expected a finite number", path=path, where=where)
    return float(value)


def _landmarks(value: Any, path: Path, where: str) -> np.ndarray | None:
    """``landmarks_3d_mm`` as the official reader takes it: null and ``[]`` (no landmarks) give
    None, the hand then has no target; anything else must be (21, 3), never transposed. A
    non-finite coordinate is kept as it is: the frame stays, ``clean`` rejects it
    (``non_finite_landmarks``), rather than one number stopping the whole ingest."""
    if value is None:
        return None
    try:
        empty = isinstance(value, list) and np.asarray(value, dtype=object).size == 0
    except ValueError:  # ragged: not empty
        empty = False
    if empty:
        return None
    return _matrix(value, (NUM_JOINTS, 3), path, where, finite=False)


def read_hand_poses(path: Path) -> dict[int, HandFrame]:
    """Read ``hand_pose.json`` (v2): left is key "0", right "1"; null landmarks and absent keys kept as such."""
    doc = load_json_object(path, "hand pose")
    out: dict[int, HandFrame] = {}
    for key, entry in doc.items():
        idx = _frame_key(key, path)
        where = f"frame {key}"
        poses = entry.get("hand_poses") if isinstance(entry, dict) else None
        if not isinstance(poses, dict):
            raise KitError("entry lacks hand_poses", path=path, where=where)
        frame: HandFrame = {}
        for hand in HANDS:
            item = poses.get(HAND_POSE_KEYS[hand])
            if item is None:
                continue
            hwhere = f"{where}, hand {HAND_POSE_KEYS[hand]}"
            if not isinstance(item, dict) or "confidence" not in item:
                raise KitError("hand lacks a numeric confidence", path=path, where=hwhere)
            conf = _confidence(item["confidence"], path, hwhere)
            landmarks = _landmarks(item.get("landmarks_3d_mm"), path, hwhere)
            frame[hand] = HandPose(conf, landmarks)
        out[idx] = frame
    return out
