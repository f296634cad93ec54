"""Overlay images: ground-truth and predicted interaction fields projected into both views.

For each hand, every joint ``p_j`` (the manifest's world landmarks) and the
endpoint ``p_j + f_j`` of the field (docs/format.md "The label rule": the vector from the
joint to the nearest object vertex) are projected with the view's calibration
(docs/format.md "Camera calibration"; :meth:`PinholeCamera.project_world`). Ground truth is drawn
green, the prediction magenta; the joints of both hands are drawn last, so the
pixel at a joint's projection is always the ground-truth green. The stored frames are small, so
each view is upscaled by an integer factor, at the video's aspect (a squeezed store is
shown unsqueezed; the intrinsics follow with :meth:`PinholeCamera.resized`) and the two views are put side by side under a
header naming the sample, the variant and the frame's per-hand ADE.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import cv2
import numpy as np
import pandas as pd

from show3d_kit.constants import BONES, HANDS, NUM_JOINTS, WRIST
from show3d_kit.geometry.camera import PinholeCamera

GT_BGR: tuple[int, int, int] = (0, 255, 0)
PRED_BGR: tuple[int, int, int] = (255, 0, 255)
BONE_BGR: tuple[int, int, int] = (0, 130, 0)
TEXT_BGR: tuple[int, int, int] = (255, 255, 255)
HEADER_BGR: tuple[int, int, int] = (40, 40, 40)
#: Longer side of each upscaled view, at least (pixels).
TARGET_SIDE_PX = 720
GAP_PX = 8
_FONT = cv2.FONT_HERSHEY_SIMPLEX
_LINE_PX = 24
_SHIFT = 4  # sub-pixel bits of cv2 drawing
_LIMIT_PX = 1.0e6


@dataclasses.dataclass(frozen=True)
class Overlay:
    """The image (BGR) and where each view sits in it, with that view's camera."""

    image_bgr: np.ndarray
    origins_px: tuple[tuple[int, int], ...]  # (x, y) of each view's top-left corner
    cameras: tuple[PinholeCamera, ...]  # the cameras of the upscaled views
    scale: int


def camera_of(row: pd.Series, cam: str) -> PinholeCamera:
    """The native-resolution camera ``cam`` (``cam0``/``cam1``) of one manifest row."""
    return PinholeCamera(
        fx_px=float(row[f"{cam}_fx_px"]),
        fy_px=float(row[f"{cam}_fy_px"]),
        cx_px=float(row[f"{cam}_cx_px"]),
        cy_px=float(row[f"{cam}_cy_px"]),
        width_px=int(row[f"{cam}_width_px"]),
        height_px=int(row[f"{cam}_height_px"]),
        T_world_from_cam=np.asarray(row[f"{cam}_T_world_from_cam_mm"], dtype=np.float64).reshape(
            4, 4
        ),
    )


def upscale_factor(width_px: int, height_px: int, target_px: int = TARGET_SIDE_PX) -> int:
    """The integer factor that brings the longer side to at least ``target_px``."""
    return max(1, math.ceil(target_px / max(width_px, height_px)))


def panel_size(
    width_px: int, height_px: int, cam_native: PinholeCamera, scale: int
) -> tuple[int, int]:
    """A stored frame's panel: ``scale`` times its height, at the video's own aspect (a
    store of another aspect, the full-scale 512x512 one of 1024x1280 videos, is shown
    unsqueezed; one that kept the aspect up to rounding, at ``scale`` times its size)."""
    width = round(height_px * scale * cam_native.width_px / cam_native.height_px)
    if abs(width - width_px * scale) <= scale:
        width = width_px * scale
    return width, height_px * scale


def _fixed(pt: np.ndarray) -> tuple[int, int]:
    x, y = np.clip(pt, -_LIMIT_PX, _LIMIT_PX)
    return int(round(x * (1 << _SHIFT))), int(round(y * (1 << _SHIFT)))


def _dot(img: np.ndarray, pt: np.ndarray, radius: int, color: tuple[int, int, int]) -> None:
    cv2.circle(img, _fixed(pt), radius << _SHIFT, color, -1, cv2.LINE_AA, _SHIFT)


def _line(
    img: np.ndarray, a: np.ndarray, b: np.ndarray, color: tuple[int, int, int], thickness: int
) -> None:
    cv2.line(img, _fixed(a), _fixed(b), color, thickness, cv2.LINE_AA, _SHIFT)


def _project(cam: PinholeCamera, points_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    uv, z = cam.project_world(points_mm)
    return uv, (z > 0) & np.isfinite(uv).all(axis=-1)


@dataclasses.dataclass(frozen=True)
class HandDrawing:
    """What to draw of one hand: ``(21, 3)`` world mm joints, true and predicted fields (``None``: none)."""

    label: str
    joints_mm: np.ndarray
    gt_mm: np.ndarray | None
    pred_mm: np.ndarray | None


def draw_hands(img: np.ndarray, cam: PinholeCamera, hands: Sequence[HandDrawing]) -> None:
    """Draw the hands into ``img`` (in place), in layers over all hands: bones, predicted
    fields, true fields, then the joints, so no line covers a joint."""
    s = max(1, round(img.shape[0] / 400))
    joints = [_project(cam, hd.joints_mm) for hd in hands]
    for uv, ok in joints:
        for a, b in BONES:
            if ok[a] and ok[b]:
                _line(img, uv[a], uv[b], BONE_BGR, s)
    for which, color in (("pred_mm", PRED_BGR), ("gt_mm", GT_BGR)):
        for hd, (uv, ok) in zip(hands, joints):
            field = getattr(hd, which)
            if field is None:
                continue
            end_uv, end_ok = _project(cam, hd.joints_mm + field)
            for j in range(NUM_JOINTS):
                if ok[j] and end_ok[j]:
                    _line(img, uv[j], end_uv[j], color, s)
            for j in range(NUM_JOINTS):
                if end_ok[j]:
                    _dot(img, end_uv[j], 2 * s, color)
    for uv, ok in joints:
        for j in range(NUM_JOINTS):
            if ok[j]:
                _dot(img, uv[j], 3 * s + 1, (0, 0, 0))
                _dot(img, uv[j], 3 * s, GT_BGR)
    for hd, (uv, ok) in zip(hands, joints):
        if ok[WRIST]:
            x, y = uv[WRIST]
            org = (
                int(np.clip(x + 8 * s, 0, img.shape[1] - 20)),
                int(np.clip(y + 20 * s, 20, img.shape[0] - 4)),
            )
            cv2.putText(img, hd.label, org, _FONT, 0.6 * s, (0, 0, 0), 3 * s, cv2.LINE_AA)
            cv2.putText(img, hd.label, org, _FONT, 0.6 * s, TEXT_BGR, s, cv2.LINE_AA)


def _caption(img: np.ndarray, text: str) -> None:
    (w, h), base = cv2.getTextSize(text, _FONT, 0.6, 1)
    cv2.rectangle(img, (0, 0), (w + 12, h + base + 10), (0, 0, 0), -1)
    cv2.putText(img, text, (6, h + 5), _FONT, 0.6, TEXT_BGR, 1, cv2.LINE_AA)


def draw_overlay(
    images: Sequence[np.ndarray],
    cameras_native: Sequence[PinholeCamera],
    joints_mm: dict[str, np.ndarray | None],
    gt_mm: dict[str, np.ndarray | None],
    pred_mm: dict[str, np.ndarray | None],
    *,
    view_names: Sequence[str],
    header: Sequence[str] = (),
    scale: int | None = None,
) -> Overlay:
    """Both views side by side with each hand's true (green) and predicted (magenta) field.

    ``images`` are the stored ``(H, W)`` uint8 frames; ``cameras_native`` the
    manifest's cameras at the video's resolution; the per-hand dicts hold
    ``(21, 3)`` world mm arrays (``None``: nothing to draw for that hand).
    """
    h0, w0 = images[0].shape[:2]
    scale = scale or upscale_factor(w0, h0)
    panels, cams = [], []
    for img, cam_native, view in zip(images, cameras_native, view_names):
        width, height = panel_size(img.shape[1], img.shape[0], cam_native, scale)
        big = cv2.resize(
            np.asarray(img, dtype=np.uint8), (width, height), interpolation=cv2.INTER_LINEAR
        )
        big = cv2.cvtColor((big.astype(np.float32) * 0.8).astype(np.uint8), cv2.COLOR_GRAY2BGR)
        cam = cam_native.resized(width, height)
        draw_hands(
            big,
            cam,
            [
                HandDrawing(hand[0].upper(), joints_mm[hand], gt_mm.get(hand), pred_mm.get(hand))
                for hand in HANDS
                if joints_mm.get(hand) is not None
            ],
        )
        _caption(big, view)
        panels.append(big)
        cams.append(cam)
    height = max(p.shape[0] for p in panels)
    width = sum(p.shape[1] for p in panels) + GAP_PX * (len(panels) - 1)
    top = 10 + _LINE_PX * len(header)
    canvas = np.zeros((top + height, width, 3), dtype=np.uint8)
    canvas[:] = HEADER_BGR
    origins = []
    x = 0
    for p in panels:
        canvas[top : top + p.shape[0], x : x + p.shape[1]] = p
        origins.append((x, top))
        x += p.shape[1] + GAP_PX
    for i, line in enumerate(header):
        cv2.putText(
            canvas, line, (8, 4 + _LINE_PX * (i + 1) - 6), _FONT, 0.6, TEXT_BGR, 1, cv2.LINE_AA
        )
    return Overlay(image_bgr=canvas, origins_px=tuple(origins), cameras=tuple(cams), scale=scale)
