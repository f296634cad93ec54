"""Checks of the poses: camera calibrations, the object's rotation and its distance from
the headset.
"""

from __future__ import annotations

import numpy as np

from show3d_kit.clean.arrays import (
    FRAME,
    Finding,
    FrameArrays,
    finding,
    object_frame,
)
from show3d_kit.clean.config import CleanConfig
from show3d_kit.constants import HANDS
from show3d_kit.data.schema import CAMS
from show3d_kit.geometry.camera import translation


def rotation_error(R: np.ndarray) -> np.ndarray:
    """``max(||R^T R - I||_F, |det R - 1|)`` of ``(..., 3, 3)`` matrices (0 for a rotation)."""
    RtR = np.swapaxes(R, -1, -2) @ R
    ortho = np.linalg.norm(RtR - np.eye(3), axis=(-2, -1))
    with np.errstate(invalid="ignore"):
        det = np.linalg.det(np.where(np.isfinite(R), R, 0.0))
    err = np.maximum(ortho, np.abs(det - 1.0))
    return np.where(np.isfinite(R).all(axis=(-2, -1)), err, np.inf)


def check_calibration(arr: FrameArrays, cfg: CleanConfig) -> list[Finding]:
    """Zero, negative or non-finite intrinsics and image sizes; a camera pose that is not rigid."""
    out: list[Finding] = []
    for cam in CAMS:
        K, T, size = arr.K[cam], arr.T_world_from_cam[cam], arr.size_px[cam]
        f_min = np.minimum(K[:, 0, 0], K[:, 1, 1])
        finite = np.isfinite(K).all(axis=(1, 2)) & np.isfinite(size).all(axis=1)
        bad_k = ~finite | ~(f_min > 0) | ~(size.min(axis=1) > 0)
        out.append(finding(f"bad_intrinsics_{cam}", FRAME, np.where(finite, f_min, np.nan), bad_k))
        err = rotation_error(T[:, :3, :3])
        bottom = np.abs(T[:, 3, :] - np.array([0.0, 0.0, 0.0, 1.0])).max(axis=1)
        err = np.where(np.isfinite(T).all(axis=(1, 2)), np.maximum(err, bottom), np.inf)
        out.append(finding(f"bad_camera_pose_{cam}", FRAME, err, ~(err <= cfg.rotation.max_error)))
    return out


def check_rotation(arr: FrameArrays, cfg: CleanConfig) -> list[Finding]:
    """An object rotation that is not a rotation: ``||R^T R - I||_F`` or ``|det R - 1|``."""
    err = rotation_error(arr.R_world_from_object)
    ok = arr.valid_pose()
    return [
        finding(
            "rotation_invalid",
            FRAME,
            np.where(ok, err, np.nan),
            ok & (err > cfg.rotation.max_error),
        )
    ]


def object_centres_mm(arr: FrameArrays) -> np.ndarray:
    """World position (N, 3) of each object's centre: the median endpoint in the object
    frame over all its labels (the origin when it has none), posed by the frame's ``R, t``."""
    valid = arr.valid_pose()
    centre_obj = np.zeros((len(arr.object_aliases), 3))
    obj_pts = {hand: object_frame(arr, arr.endpoints_mm(hand)) for hand in HANDS}
    for code in range(len(arr.object_aliases)):
        pts = [
            obj_pts[hand][(arr.object_code == code) & arr.has_target[hand] & valid].reshape(-1, 3)
            for hand in HANDS
        ]
        allp = np.concatenate(pts)
        allp = allp[np.isfinite(allp).all(axis=1)]
        if len(allp):
            centre_obj[code] = np.median(allp, axis=0)
    c = centre_obj[arr.object_code]
    return (arr.R_world_from_object @ c[..., None])[..., 0] + arr.t_world_mm


def _headset_centre_mm(arr: FrameArrays) -> np.ndarray:
    return 0.5 * (
        translation(arr.T_world_from_cam["cam0"]) + translation(arr.T_world_from_cam["cam1"])
    )


def check_object_far(arr: FrameArrays, cfg: CleanConfig) -> list[Finding]:
    """An object far beyond reach of the headset (object centre to the mid-point of the cameras)."""
    valid = arr.valid_pose()
    centre = object_centres_mm(arr)
    dist = np.linalg.norm(centre - _headset_centre_mm(arr), axis=1)
    return [
        finding(
            "object_far",
            FRAME,
            np.where(valid, dist, np.nan),
            valid & (dist > cfg.cameras.max_object_distance_mm),
        )
    ]
