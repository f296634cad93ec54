"""Checks of each hand on its own frame: finite and non-degenerate landmarks, human bone
lengths, the hands apart, and in front of the cameras within reach.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from show3d_kit.clean.arrays import (
    FRAME,
    Finding,
    FrameArrays,
    finding,
    mean_joint_distance_mm,
)
from show3d_kit.clean.config import CleanConfig
from show3d_kit.constants import BONES, HANDS
from show3d_kit.data.schema import CAMS
from show3d_kit.geometry.camera import project, world_to_camera


def check_non_finite(arr: FrameArrays, cfg: CleanConfig) -> list[Finding]:
    """NaN/inf or degenerate landmarks, labels and poses; a label without landmarks."""
    out: list[Finding] = []
    for hand in HANDS:
        lm, has = arr.landmarks_mm[hand], arr.has_landmarks[hand]
        bad_lm = (~np.isfinite(lm)).sum(axis=(1, 2)).astype(float)
        out.append(
            finding("non_finite_landmarks", hand, np.where(has, bad_lm, np.nan), has & (bad_lm > 0))
        )
        out.append(
            finding("label_without_landmarks", hand, np.zeros(arr.n), arr.has_target[hand] & ~has)
        )
        with np.errstate(invalid="ignore"):
            spread = np.linalg.norm(lm - lm.mean(axis=1, keepdims=True), axis=-1).max(axis=1)
        ok = has & (bad_lm == 0)
        out.append(
            finding(
                "degenerate_landmarks",
                hand,
                np.where(ok, spread, np.nan),
                ok & (spread < cfg.finite.min_hand_spread_mm),
            )
        )
        f = arr.field_mm[hand]
        bad_f = (~np.isfinite(f)).sum(axis=(1, 2)).astype(float)
        out.append(
            finding(
                "non_finite_label",
                hand,
                np.where(arr.has_target[hand], bad_f, np.nan),
                arr.has_target[hand] & (bad_f > 0),
            )
        )
    bad_pose = (~np.isfinite(arr.R_world_from_object)).sum(axis=(1, 2)) + (
        ~np.isfinite(arr.t_world_mm)
    ).sum(axis=1)
    out.append(
        finding(
            "non_finite_pose",
            FRAME,
            np.where(arr.has_pose, bad_pose, np.nan),
            arr.has_pose & (bad_pose > 0),
        )
    )
    return out


def bone_lengths_mm(landmarks_mm: np.ndarray) -> np.ndarray:
    """Lengths (N, len(BONES)) of :data:`show3d_kit.constants.BONES`."""
    parent = np.array([b[0] for b in BONES])
    child = np.array([b[1] for b in BONES])
    return np.linalg.norm(landmarks_mm[:, child] - landmarks_mm[:, parent], axis=-1)


def check_bone_lengths(arr: FrameArrays, cfg: CleanConfig) -> list[Finding]:
    """Bones far from the same hand's median over its recording, or outside human range."""
    c = cfg.bones
    out: list[Finding] = []
    for hand in HANDS:
        valid = arr.valid_hand(hand)
        L = bone_lengths_mm(arr.landmarks_mm[hand])
        median = np.full_like(L, np.nan)
        df = pd.DataFrame(L[valid])
        df["rec"] = arr.recording[valid]
        counts = df.groupby("rec").size()
        med = df.groupby("rec").median()
        med = med[counts.reindex(med.index) >= c.min_frames_for_median]
        rows = valid & np.isin(arr.recording, med.index.to_numpy())
        if rows.any():
            median[rows] = med.loc[arr.recording[rows]].to_numpy()
        with np.errstate(invalid="ignore", divide="ignore"):
            abs_dev = np.abs(L - median)
            rel = np.where(abs_dev > c.min_absolute_deviation_mm, abs_dev / median, 0.0)
            rel = np.where(np.isnan(median), np.nan, rel)
            rel_max = np.nanmax(np.where(np.isnan(rel), -np.inf, rel), axis=1)
        rel_max = np.where(rows, rel_max, np.nan)
        out.append(
            finding("bone_length", hand, rel_max, rows & (rel_max > c.max_relative_deviation))
        )
        below = np.clip(c.min_length_mm - L, 0, None)
        above = np.clip(L - c.max_length_mm, 0, None)
        outside = np.maximum(below, above).max(axis=1)
        out.append(
            finding(
                "bone_length_range", hand, np.where(valid, outside, np.nan), valid & (outside > 0)
            )
        )
    return out


def check_hands_coincide(arr: FrameArrays, cfg: CleanConfig) -> list[Finding]:
    """The two hands' landmarks coinciding (mean joint distance, mm)."""
    both = arr.valid_hand("left") & arr.valid_hand("right")
    d = mean_joint_distance_mm(arr.landmarks_mm["left"], arr.landmarks_mm["right"])
    return [
        finding(
            "hands_coincide",
            FRAME,
            np.where(both, d, np.nan),
            both & (d < cfg.hand_pair.coincide_mm),
        )
    ]


def check_cameras(arr: FrameArrays, cfg: CleanConfig) -> list[Finding]:
    """A hand behind both cameras, far outside both images, or beyond arm's reach."""
    c = cfg.cameras
    out: list[Finding] = []
    for hand in HANDS:
        valid = arr.valid_hand(hand)
        depth = np.full((arr.n, len(CAMS)), -np.inf)
        outside = np.full((arr.n, len(CAMS)), np.inf)
        dist = np.full((arr.n, len(CAMS)), np.inf)
        for k, cam in enumerate(CAMS):
            T = arr.T_world_from_cam[cam]
            pts = world_to_camera(T[:, None], arr.landmarks_mm[hand])
            with np.errstate(invalid="ignore", divide="ignore"):
                z = np.median(pts[..., 2], axis=1)
                centre = np.median(pts, axis=1)
                uv, _ = project(arr.K[cam], centre)
                size = arr.size_px[cam]
                over = np.maximum.reduce(
                    [
                        -uv[:, 0] / size[:, 0],
                        uv[:, 0] / size[:, 0] - 1,
                        -uv[:, 1] / size[:, 1],
                        uv[:, 1] / size[:, 1] - 1,
                    ]
                )
            depth[:, k] = np.where(np.isfinite(z), z, -np.inf)
            outside[:, k] = np.where(z > c.min_depth_mm, np.clip(over, 0, None), np.inf)
            dist[:, k] = np.linalg.norm(centre, axis=-1)
        best_depth = depth.max(axis=1)
        behind = valid & (best_depth <= c.min_depth_mm)
        out.append(finding("behind_camera", hand, np.where(valid, best_depth, np.nan), behind))
        best_out = outside.min(axis=1)
        far_out = valid & ~behind & (best_out > c.max_outside_image)
        out.append(
            finding("outside_image", hand, np.where(valid & ~behind, best_out, np.nan), far_out)
        )
        near = dist.min(axis=1)
        out.append(
            finding(
                "hand_far",
                hand,
                np.where(valid, near, np.nan),
                valid & (near > c.max_hand_distance_mm),
            )
        )
    return out
