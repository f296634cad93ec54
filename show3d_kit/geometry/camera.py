"""Pinhole cameras and frame changes, as docs/format.md "Camera calibration"
defines them.

``T_WorldFromCamera`` is camera-to-world with its translation in millimetres:
world to camera is ``X_cam = R^T (X_world - t)``; pixels are
``u = fx X/Z + cx``, ``v = fy Y/Z + cy``; a point is in front when ``Z > 0``.

Every function works on numpy arrays and on torch tensors alike (leading batch
dimensions broadcast), so the data stages and the models share one definition.
Points are ``(..., 3)``; 4x4 transforms are ``(..., 4, 4)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

Array = Any  # numpy.ndarray or torch.Tensor


def _stack(items: list[Array], axis: int = -1) -> Array:
    first = items[0]
    if isinstance(first, np.ndarray) or np.isscalar(first):
        return np.stack(items, axis=axis)
    import torch

    return torch.stack(items, dim=axis)


def rotation(T: Array) -> Array:
    """The 3x3 rotation block of a 4x4 transform."""
    return T[..., :3, :3]


def translation(T: Array) -> Array:
    """The translation column of a 4x4 transform."""
    return T[..., :3, 3]


def transform_points(T: Array, points: Array) -> Array:
    """``T @ [p; 1]`` for points ``(..., 3)``; ``T`` broadcasts as ``(..., 4, 4)``."""
    R = rotation(T)
    return (R @ points[..., None])[..., 0] + translation(T)


def rotate_vectors(R: Array, vectors: Array) -> Array:
    """``R @ v`` for vectors ``(..., 3)`` (a vector's frame change has no translation)."""
    return (R @ vectors[..., None])[..., 0]


def inverse_transform(T: Array) -> Array:
    """Inverse of a rigid 4x4 transform."""
    R = rotation(T)
    t = translation(T)
    Rt = R.mT if hasattr(R, "mT") else np.swapaxes(R, -1, -2)
    out = T * 0
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -(Rt @ t[..., None])[..., 0]
    out[..., 3, 3] = 1
    return out


def world_to_camera(T_world_from_cam: Array, points_world: Array) -> Array:
    """``X_cam = R^T (X_world - t)``."""
    R = rotation(T_world_from_cam)
    Rt = R.mT if hasattr(R, "mT") else np.swapaxes(R, -1, -2)
    return (Rt @ (points_world - translation(T_world_from_cam))[..., None])[..., 0]


def camera_to_world(T_world_from_cam: Array, points_cam: Array) -> Array:
    """``X_world = R X_cam + t``."""
    return transform_points(T_world_from_cam, points_cam)


def intrinsic_matrix(fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """The 3x3 pinhole matrix."""
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def project(K: Array, points_cam: Array) -> tuple[Array, Array]:
    """Pixels ``(..., 2)`` and depth ``(...,)`` of camera-frame points; no masking.

    ``K`` is ``(..., 3, 3)`` whose leading axes broadcast with the points'
    (for points ``(B, N, 3)`` pass ``K[:, None]``). Points with ``Z <= 0`` give meaningless pixels:
    callers mask them with the returned depth.
    """
    z = points_cam[..., 2]
    fx, fy, cx, cy = K[..., 0, 0], K[..., 1, 1], K[..., 0, 2], K[..., 1, 2]
    u = fx * points_cam[..., 0] / z + cx
    v = fy * points_cam[..., 1] / z + cy
    return _stack([u, v], axis=-1), z


def backproject(K: Array, pixels: Array, depth: Array) -> Array:
    """Camera-frame points at ``depth`` (along the optical axis) behind ``pixels``.

    ``K`` broadcasts as in :func:`project`."""
    fx, fy, cx, cy = K[..., 0, 0], K[..., 1, 1], K[..., 0, 2], K[..., 1, 2]
    x = (pixels[..., 0] - cx) / fx * depth
    y = (pixels[..., 1] - cy) / fy * depth
    return _stack([x, y, depth + 0 * x], axis=-1)


def in_image(pixels: Array, width_px: float, height_px: float) -> Array:
    """Whether pixels lie on the image: ``[-0.5, W - 0.5) x [-0.5, H - 0.5)``.

    Pixel centres are at integer coordinates (OpenCV's convention), so the image
    covers half a pixel beyond the first and last centres.
    """
    u, v = pixels[..., 0], pixels[..., 1]
    return (u >= -0.5) & (u < width_px - 0.5) & (v >= -0.5) & (v < height_px - 0.5)


@dataclass(frozen=True)
class PinholeCamera:
    """One calibrated view at one frame: intrinsics in pixels, camera-to-world in mm."""

    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    width_px: int
    height_px: int
    T_world_from_cam: np.ndarray  # (4, 4), translation in mm

    @property
    def K(self) -> np.ndarray:
        return intrinsic_matrix(self.fx_px, self.fy_px, self.cx_px, self.cy_px)

    def project_world(self, points_world_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels and depth (mm) of world points."""
        pts_cam = world_to_camera(self.T_world_from_cam, points_world_mm)
        K = self.K.reshape((1,) * (pts_cam.ndim - 1) + (3, 3))
        return project(K, pts_cam)

    def resized(self, width_px: int, height_px: int) -> PinholeCamera:
        """The same camera for an image resized to ``width_px x height_px``.

        Pixel centres at integers (as :func:`in_image`): ``u`` maps to ``(u + 0.5) s - 0.5``,
        which is what ``cv2.resize`` does to the image.
        """
        sx = width_px / self.width_px
        sy = height_px / self.height_px
        return PinholeCamera(
            fx_px=self.fx_px * sx,
            fy_px=self.fy_px * sy,
            cx_px=(self.cx_px + 0.5) * sx - 0.5,
            cy_px=(self.cy_px + 0.5) * sy - 0.5,
            width_px=width_px,
            height_px=height_px,
            T_world_from_cam=self.T_world_from_cam,
        )
