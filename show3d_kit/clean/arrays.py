"""The cleaning checks' shared input and output: a manifest as arrays, and a check's finding.

:class:`FrameArrays` holds the manifest's columns stacked once (world mm throughout);
every check of :mod:`show3d_kit.clean.checks` reads it and returns :class:`Finding`\\ s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from show3d_kit.constants import HANDS
from show3d_kit.data.schema import (
    CAMS,
    camera_matrices,
    confidence_column,
    labels_of,
    landmarks_column,
    stack_column,
)

FRAME = "frame"


SCOPES: tuple[str, ...] = (*HANDS, FRAME)


@dataclass(frozen=True)
class Finding:
    """One check's result on every row: measured ``values`` (N,) and ``flags`` (N,)."""

    reason: str
    scope: str
    values: np.ndarray
    flags: np.ndarray


@dataclass(frozen=True)
class FrameArrays:
    """A manifest as arrays, rows in manifest order (world mm throughout)."""

    n: int
    recording: np.ndarray  # (N,) int code of (subject, scene)
    frame_index: np.ndarray  # (N,) int
    object_code: np.ndarray  # (N,) int code of the object alias
    object_aliases: tuple[str, ...]
    is_untracked: np.ndarray  # (N,) bool
    landmarks_mm: dict[str, np.ndarray]  # hand -> (N, 21, 3), NaN where absent
    has_landmarks: dict[str, np.ndarray]  # hand -> (N,) bool (present, possibly non-finite)
    field_mm: dict[str, np.ndarray]  # hand -> (N, 21, 3)
    has_target: dict[str, np.ndarray]  # hand -> (N,) bool
    confidence: dict[str, np.ndarray]  # hand -> (N,) float, NaN where null
    object_confidence: np.ndarray  # (N,)
    has_pose: np.ndarray  # (N,) bool
    R_world_from_object: np.ndarray  # (N, 3, 3)
    t_world_mm: np.ndarray  # (N, 3)
    K: dict[str, np.ndarray]  # cam -> (N, 3, 3)
    T_world_from_cam: dict[str, np.ndarray]  # cam -> (N, 4, 4)
    size_px: dict[str, np.ndarray]  # cam -> (N, 2) width, height

    def valid_hand(self, hand: str) -> np.ndarray:
        """Rows whose landmarks of ``hand`` are present and finite."""
        lm = self.landmarks_mm[hand]
        return self.has_landmarks[hand] & np.isfinite(lm).all(axis=(1, 2))

    def valid_pose(self) -> np.ndarray:
        """Rows with a finite object pose."""
        return (
            self.has_pose
            & np.isfinite(self.R_world_from_object).all(axis=(1, 2))
            & np.isfinite(self.t_world_mm).all(axis=1)
        )

    def endpoints_mm(self, hand: str) -> np.ndarray:
        """``landmarks + field``: the mesh vertices the label points at (N, 21, 3), world mm."""
        return self.landmarks_mm[hand] + self.field_mm[hand]


def frame_arrays(df: pd.DataFrame) -> FrameArrays:
    """Stack a manifest's columns into :class:`FrameArrays`."""
    n = len(df)
    rec_keys = df["subject_id"].astype(str) + "/" + df["scene_id"].astype(str)
    recording = pd.factorize(rec_keys)[0].astype(np.int64)
    obj_codes, obj_uniques = pd.factorize(df["object_alias"].astype(str))
    landmarks, has_lm, fields, has_t, conf = {}, {}, {}, {}, {}
    labels = labels_of(df)
    for hand in HANDS:
        landmarks[hand], has_lm[hand] = stack_column(df, landmarks_column(hand))
        fields[hand], has_t[hand] = labels[hand]
        conf[hand] = pd.to_numeric(df[confidence_column(hand)], errors="coerce").to_numpy(
            dtype=np.float64
        )
    R, has_R = stack_column(df, "object_R_world_from_object", (3, 3))
    t, has_t3 = stack_column(df, "object_t_world_mm", (3,))
    K, T, size = {}, {}, {}
    for cam in CAMS:
        K[cam], T[cam] = camera_matrices(df, cam)
        size[cam] = np.stack(
            [
                df[f"{cam}_width_px"].to_numpy(dtype=np.float64),
                df[f"{cam}_height_px"].to_numpy(dtype=np.float64),
            ],
            axis=1,
        )
    return FrameArrays(
        n=n,
        recording=recording,
        frame_index=df["frame_index"].to_numpy(dtype=np.int64),
        object_code=obj_codes.astype(np.int64),
        object_aliases=tuple(str(a) for a in obj_uniques),
        is_untracked=df["is_untracked"].to_numpy(dtype=bool),
        landmarks_mm=landmarks,
        has_landmarks=has_lm,
        field_mm=fields,
        has_target=has_t,
        confidence=conf,
        object_confidence=pd.to_numeric(df["object_confidence"], errors="coerce").to_numpy(
            dtype=np.float64
        ),
        has_pose=has_R & has_t3,
        R_world_from_object=R,
        t_world_mm=t,
        K=K,
        T_world_from_cam=T,
        size_px=size,
    )


# --------------------------------------------------------------------------
# helpers of every check
# --------------------------------------------------------------------------


def nan_rows(n: int) -> np.ndarray:
    return np.full(n, np.nan)


def finding(reason: str, scope: str, values: np.ndarray, flags: np.ndarray) -> Finding:
    return Finding(
        reason, scope, np.asarray(values, dtype=np.float64), np.asarray(flags, dtype=bool) & True
    )


def mean_joint_distance_mm(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.linalg.norm(a - b, axis=-1).mean(axis=-1)


def object_frame(arr: FrameArrays, points_world_mm: np.ndarray) -> np.ndarray:
    """``R^{-1} (p - t)`` for points (N, J, 3): the object frame of each row's pose.

    Solves with ``R`` rather than multiplying by ``R^T`` so that a stored rotation
    with rounded digits still maps a posed vertex back onto itself exactly."""
    out = np.full(points_world_mm.shape, np.nan)
    ok = arr.valid_pose() & (
        np.abs(
            np.linalg.det(
                np.where(np.isfinite(arr.R_world_from_object), arr.R_world_from_object, 0)
            )
        )
        > 1e-6
    )
    i = np.flatnonzero(ok)
    if len(i):
        rel = points_world_mm[i] - arr.t_world_mm[i, None, :]
        out[i] = np.linalg.solve(arr.R_world_from_object[i], np.swapaxes(rel, 1, 2)).swapaxes(1, 2)
    return out
