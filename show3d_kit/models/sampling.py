"""Bilinear feature sampling at projected 3D points, with validity.

Used by the calibrated search (``eq:epipolar``) and the shared surface support
(``eq:support``, ``eq:pair-feature``): candidates in camera 0 (metres) are
moved into each view with ``T_cam0_from_cam_m``, projected with ``K_px``, and the
view's feature map is sampled there with :func:`torch.nn.functional.grid_sample`.

A candidate is *valid in a view* when its coordinates are finite, its depth in
that camera is positive, and its pixel lies on the image
(:func:`show3d_kit.geometry.camera.in_image`: ``[-0.5, W - 0.5) x [-0.5, H - 0.5)``,
pixel centres at integers). Invalid samples are returned as zeros and flagged;
callers mask them before any softmax.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from show3d_kit.geometry.camera import in_image, inverse_transform, project, transform_points


def pixels_to_grid(pixels_px: torch.Tensor, width_px: int, height_px: int) -> torch.Tensor:
    """Pixels (OpenCV centres) to ``grid_sample`` coordinates (``align_corners=False``).

    The image edge ``-0.5`` maps to ``-1`` and ``W - 0.5`` to ``+1``; a feature map of
    stride ``s`` with ``w * s == W`` covers exactly the same extent, so the same grid
    addresses the image and any such feature map.
    """
    gx = (pixels_px[..., 0] + 0.5) / width_px * 2.0 - 1.0
    gy = (pixels_px[..., 1] + 0.5) / height_px * 2.0 - 1.0
    return torch.stack([gx, gy], dim=-1)


def sample_at_pixels(
    feature_map: torch.Tensor, pixels_px: torch.Tensor, image_size_px: tuple[int, int]
) -> torch.Tensor:
    """Bilinear samples ``(N, P, C)`` of ``feature_map (N, C, h, w)`` at ``pixels_px (N, P, 2)``.

    ``image_size_px`` is ``(width, height)`` of the image the pixels refer to.
    Non-finite pixels are sampled at the centre (and must be masked by the caller).
    """
    width_px, height_px = image_size_px
    safe = torch.where(torch.isfinite(pixels_px), pixels_px, torch.zeros_like(pixels_px))
    grid = pixels_to_grid(safe, width_px, height_px).clamp(-2.0, 2.0)
    out = F.grid_sample(
        feature_map, grid[:, None], mode="bilinear", padding_mode="zeros", align_corners=False
    )
    return out[:, :, 0].transpose(1, 2)


def project_to_views(
    points_cam0_m: torch.Tensor,
    K_px: torch.Tensor,
    T_cam0_from_cam_m: torch.Tensor,
    image_size_px: tuple[int, int],
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Pixels ``(B, V, P, 2)``, depths ``(B, V, P)`` (m) and validity ``(B, V, P)`` of points.

    ``points_cam0_m`` is ``(B, P, 3)`` in camera 0, metres; ``K_px (B, V, 3, 3)``;
    ``T_cam0_from_cam_m (B, V, 4, 4)``.
    """
    width_px, height_px = image_size_px
    T_cam_from_cam0 = inverse_transform(T_cam0_from_cam_m)  # (B, V, 4, 4)
    pts_v = transform_points(T_cam_from_cam0[:, :, None], points_cam0_m[:, None])  # (B, V, P, 3)
    pixels, depth = project(K_px[:, :, None], pts_v)
    finite = torch.isfinite(points_cam0_m).all(-1)[:, None] & torch.isfinite(pixels).all(-1)
    valid = finite & (depth > 0) & in_image(pixels, width_px, height_px)
    return pixels, depth, valid


def sample_views(
    feature_maps: torch.Tensor,
    points_cam0_m: torch.Tensor,
    K_px: torch.Tensor,
    T_cam0_from_cam_m: torch.Tensor,
    image_size_px: tuple[int, int],
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Features ``(B, V, P, C)``, pixels ``(B, V, P, 2)`` and validity ``(B, V, P)``.

    ``feature_maps`` is ``(B, V, C, h, w)``, the current frame of every view; the
    features of invalid samples are zero.
    """
    B, V, C, h, w = feature_maps.shape
    pixels, _, valid = project_to_views(points_cam0_m, K_px, T_cam0_from_cam_m, image_size_px)
    P = points_cam0_m.shape[1]
    feats = sample_at_pixels(
        feature_maps.reshape(B * V, C, h, w), pixels.reshape(B * V, P, 2), image_size_px
    )
    feats = feats.reshape(B, V, P, C) * valid[..., None].to(feats.dtype)
    return feats, pixels, valid


def masked_softmax(logits: torch.Tensor, valid: torch.Tensor, dim: int = -1) -> torch.Tensor:
    """Softmax over ``dim`` with invalid entries masked out (probability exactly 0).

    Where no entry is valid the result is all zeros (never NaN).
    """
    neg = torch.finfo(logits.dtype).min
    masked = torch.where(valid, logits, torch.full_like(logits, neg))
    prob = torch.softmax(masked, dim=dim)
    return torch.where(valid, prob, torch.zeros_like(prob))


def masked_log_softmax(logits: torch.Tensor, valid: torch.Tensor, dim: int = -1) -> torch.Tensor:
    """Log of :func:`masked_softmax`; invalid entries are 0 (callers weight them by 0)."""
    neg = torch.finfo(logits.dtype).min
    masked = torch.where(valid, logits, torch.full_like(logits, neg))
    logp = torch.log_softmax(masked, dim=dim)
    return torch.where(valid, logp, torch.zeros_like(logp))
