"""The moving stereo headset: two pinhole cameras, their intrinsics and poses.

World is the capture rig's frame (docs/format.md "Camera calibration"): ``x`` right,
``y`` forward, ``z`` up, millimetres; the table top is ``z = 0``. Cameras use the
OpenCV frame (``x`` right, ``y`` down, ``z`` forward), so ``T_WorldFromCamera``
has the columns (right, down, forward) and the optical centre.
``headset0`` is the left camera, ``headset1`` the right one, ``baseline_mm``
apart, each turned outwards by ``toe_out_deg``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from show3d_kit.data.synth.config import SynthConfig
from show3d_kit.geometry.camera import intrinsic_matrix


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of the written videos (both views share them)."""

    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    width_px: int
    height_px: int

    @property
    def K(self) -> np.ndarray:
        return intrinsic_matrix(self.fx_px, self.fy_px, self.cx_px, self.cy_px)


def intrinsics(config: SynthConfig) -> Intrinsics:
    """``fx = fy = focal_ratio * width``, principal point at the image centre (pixel centres at integers)."""
    f = config.focal_ratio * config.width_px
    return Intrinsics(
        f,
        f,
        (config.width_px - 1) / 2.0,
        (config.height_px - 1) / 2.0,
        config.width_px,
        config.height_px,
    )


WORLD_UP = np.array([0.0, 0.0, 1.0])


def look_rotation(forward: np.ndarray, up: np.ndarray = WORLD_UP) -> np.ndarray:
    """World-from-camera rotations ``(..., 3, 3)`` whose ``z`` axis is ``forward`` (no roll w.r.t. ``up``)."""
    f = forward / np.linalg.norm(forward, axis=-1, keepdims=True)
    right = np.cross(f, up)
    right /= np.linalg.norm(right, axis=-1, keepdims=True)
    down = np.cross(f, right)
    return np.stack([right, down, f], axis=-1)


def _axis_rotation(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotations ``(T, 3, 3)`` about unit axes ``(T, 3)`` by ``angle`` ``(T,)`` (Rodrigues)."""
    x, y, z = axis[:, 0], axis[:, 1], axis[:, 2]
    c, s = np.cos(angle), np.sin(angle)
    C = 1.0 - c
    return np.stack(
        [
            np.stack([c + x * x * C, x * y * C - z * s, x * z * C + y * s], -1),
            np.stack([y * x * C + z * s, c + y * y * C, y * z * C - x * s], -1),
            np.stack([z * x * C - y * s, z * y * C + x * s, c + z * z * C], -1),
        ],
        axis=-2,
    )


def camera_poses(
    config: SynthConfig, head_mm: np.ndarray, gaze_mm: np.ndarray, roll_rad: np.ndarray
) -> np.ndarray:
    """``T_WorldFromCamera`` ``(2, T, 4, 4)`` of both views from the head centre, gaze point and roll."""
    R_head = look_rotation(gaze_mm - head_mm)
    R_head = R_head @ _axis_rotation(np.tile([0.0, 0.0, 1.0], (len(roll_rad), 1)), roll_rad)
    out = np.zeros((2, len(head_mm), 4, 4))
    toe = np.deg2rad(config.toe_out_deg)
    for view, side in enumerate((-1.0, 1.0)):
        c, s = np.cos(side * toe), np.sin(side * toe)
        R_toe = np.array(
            [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]
        )  # about the camera's down axis
        out[view, :, :3, :3] = R_head @ R_toe
        out[view, :, :3, 3] = head_mm + side * 0.5 * config.baseline_mm * R_head[:, :, 0]
        out[view, :, 3, 3] = 1.0
    return out


def interpolate_poses(T: np.ndarray, start: int, stop: int) -> np.ndarray:
    """Poses of frames ``start..stop-1`` re-made by interpolating the frames just outside the run.

    What a tracker writes for frames it lost (``is_synthesized``): translation
    linear, rotation along the geodesic; at a recording's end the nearest tracked pose is held.
    """
    from scipy.spatial.transform import Rotation, Slerp

    n = len(T)
    lo, hi = start - 1, stop
    out = T[start:stop].copy()
    if lo < 0 and hi >= n:
        return out
    if lo < 0 or hi >= n:
        keep = T[hi] if lo < 0 else T[lo]
        out[:] = keep
        return out
    w = (np.arange(start, stop) - lo) / (hi - lo)
    slerp = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([T[lo, :3, :3], T[hi, :3, :3]])))
    out[:, :3, :3] = slerp(w).as_matrix()
    out[:, :3, 3] = (1.0 - w)[:, None] * T[lo, :3, 3] + w[:, None] * T[hi, :3, 3]
    return out
