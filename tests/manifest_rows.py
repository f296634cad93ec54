"""The tests' one builder of hand-made manifest rows (the columns of ``show3d_kit.data.schema``).

Each test module chooses its own geometry and random draws; these functions only
name the columns, so that a schema change is made here once. Arguments are
evaluated in the order they are written, so a caller's random draws keep their
order.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from show3d_kit.constants import (
    OFFICIAL_IMAGE_HEIGHT_PX,
    OFFICIAL_IMAGE_WIDTH_PX,
    make_sample_id,
    object_alias_of_scene,
)
from show3d_kit.data.schema import confidence_column, label_column, landmarks_column


def frame_columns(
    subject: str,
    scene: str,
    frame: int,
    *,
    R_world_from_object: np.ndarray | None = None,
    t_world_mm: np.ndarray | None = None,
    object_confidence: float = 1.0,
    with_clip: bool = False,
) -> dict[str, Any]:
    """The per-frame columns (ids, tracking, object pose: identity by default);
    ``clip_id`` of a split's one clip."""
    R = np.eye(3) if R_world_from_object is None else np.asarray(R_world_from_object)
    t = np.zeros(3) if t_world_mm is None else np.asarray(t_world_mm)
    row: dict[str, Any] = {
        "sample_id": make_sample_id(subject, scene, frame),
        "subject_id": subject,
        "scene_id": scene,
        "object_alias": object_alias_of_scene(scene),
        "frame_index": frame,
        "is_untracked": False,
        "object_confidence": object_confidence,
        "object_R_world_from_object": R.reshape(-1),
        "object_t_world_mm": t,
    }
    if with_clip:
        row["clip_id"] = f"{subject}/{scene}#0"
    return row


def camera_columns(
    cam: str,
    *,
    fx_px: float,
    fy_px: float,
    cx_px: float,
    cy_px: float,
    width_px: int,
    height_px: int,
    T_world_from_cam_mm: np.ndarray,
) -> dict[str, Any]:
    """One camera's intrinsics and pose (a recorded, not synthesized, calibration)."""
    return {
        f"{cam}_fx_px": fx_px,
        f"{cam}_fy_px": fy_px,
        f"{cam}_cx_px": cx_px,
        f"{cam}_cy_px": cy_px,
        f"{cam}_width_px": width_px,
        f"{cam}_height_px": height_px,
        f"{cam}_T_world_from_cam_mm": np.asarray(T_world_from_cam_mm).reshape(-1),
        f"{cam}_is_synthesized": False,
    }


def official_camera(cam: str, *, T_world_from_cam_mm: np.ndarray) -> dict[str, Any]:
    """A camera of the official 1024x1280 size, 450 px focal length, principal point at the centre."""
    return camera_columns(
        cam,
        fx_px=450.0,
        fy_px=450.0,
        cx_px=(OFFICIAL_IMAGE_WIDTH_PX - 1) / 2,
        cy_px=(OFFICIAL_IMAGE_HEIGHT_PX - 1) / 2,
        width_px=OFFICIAL_IMAGE_WIDTH_PX,
        height_px=OFFICIAL_IMAGE_HEIGHT_PX,
        T_world_from_cam_mm=T_world_from_cam_mm,
    )


def hand_columns(
    hand: str,
    *,
    confidence: float,
    landmarks_world_mm: np.ndarray | None,
    to_object_mm: np.ndarray | None,
) -> dict[str, Any]:
    """One hand's confidence, joints and label (``None``: no landmarks / no target)."""
    return {
        confidence_column(hand): confidence,
        landmarks_column(hand): None
        if landmarks_world_mm is None
        else landmarks_world_mm.reshape(-1),
        label_column(hand): None if to_object_mm is None else to_object_mm.reshape(-1),
    }
