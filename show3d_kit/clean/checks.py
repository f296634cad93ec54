"""The geometric consistency checks of the cleaning stage, one function each.

Each check takes the manifest's arrays (:class:`FrameArrays`) and the thresholds
(:class:`~show3d_kit.clean.config.CleanConfig`) and returns :class:`Finding`\\ s:
a reason code, a scope (``left``, ``right`` or ``frame``), the measured value of
every row (NaN where it was not measured) and the rows it flags. Checks flag
whatever is inconsistent; :mod:`show3d_kit.clean.clean` keeps only flags on rows
and hands that have a target. All rows serve as context (recording medians,
temporal neighbours, object extents).

The label rule the checks test against is FORMAT.md "The target": each joint's
field vector ends on the nearest vertex of the object mesh posed by the frame's
``R, t`` (world from object, ``V_world = V_object R^T + t``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from show3d_kit.clean.config import CleanConfig
from show3d_kit.constants import BONES, CONFIDENCE_THRESHOLD, HANDS, MM_PER_M, WRIST
from show3d_kit.data.schema import (
    CAMS,
    camera_matrices,
    confidence_column,
    labels_of,
    landmarks_column,
    stack_column,
)
from show3d_kit.errors import KitError
from show3d_kit.geometry.camera import project, translation, world_to_camera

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
# helpers
# --------------------------------------------------------------------------


def _nan(n: int) -> np.ndarray:
    return np.full(n, np.nan)


def _finding(reason: str, scope: str, values: np.ndarray, flags: np.ndarray) -> Finding:
    return Finding(
        reason, scope, np.asarray(values, dtype=np.float64), np.asarray(flags, dtype=bool) & True
    )


def rotation_error(R: np.ndarray) -> np.ndarray:
    """``max(||R^T R - I||_F, |det R - 1|)`` of ``(..., 3, 3)`` matrices (0 for a rotation)."""
    RtR = np.swapaxes(R, -1, -2) @ R
    ortho = np.linalg.norm(RtR - np.eye(3), axis=(-2, -1))
    with np.errstate(invalid="ignore"):
        det = np.linalg.det(np.where(np.isfinite(R), R, 0.0))
    err = np.maximum(ortho, np.abs(det - 1.0))
    return np.where(np.isfinite(R).all(axis=(-2, -1)), err, np.inf)


def _mean_joint_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.linalg.norm(a - b, axis=-1).mean(axis=-1)


@dataclass(frozen=True)
class Neighbours:
    """For every row, its previous and next valid row in the same recording (-1: none)."""

    prev: np.ndarray
    next: np.ndarray
    prev2: np.ndarray  # the one before ``prev`` (for the first/last row of a run)
    next2: np.ndarray


def neighbours(arr: FrameArrays, valid: np.ndarray, max_gap_frames: int) -> Neighbours:
    """Temporal neighbours among ``valid`` rows, within ``max_gap_frames`` of each other."""
    n = arr.n
    idx = np.flatnonzero(valid)
    order = idx[np.lexsort((arr.frame_index[idx], arr.recording[idx]))]
    rec = arr.recording[order]
    fr = arr.frame_index[order]

    def link(shift: int) -> np.ndarray:
        out = np.full(n, -1, dtype=np.int64)
        if len(order) <= abs(shift):
            return out
        if shift > 0:  # next
            a, b = order[:-shift], order[shift:]
            ok = (rec[:-shift] == rec[shift:]) & (
                np.abs(fr[shift:] - fr[:-shift]) <= max_gap_frames * shift
            )
        else:
            s = -shift
            a, b = order[s:], order[:-s]
            ok = (rec[s:] == rec[:-s]) & (np.abs(fr[s:] - fr[:-s]) <= max_gap_frames * s)
        out[a[ok]] = b[ok]
        return out

    return Neighbours(prev=link(-1), next=link(1), prev2=link(-2), next2=link(2))


@dataclass(frozen=True)
class TemporalReference:
    """Where each row's points should be, judged from its neighbours alone."""

    ref: np.ndarray  # (N, ..., 3) expected position, NaN where no neighbours
    dt_s: np.ndarray  # (N,) seconds to the nearer neighbour used
    neighbour_speed_m_s: np.ndarray  # (N,) the neighbours' own speed


def temporal_reference(
    points: np.ndarray, frames: np.ndarray, nb: Neighbours, fps: float
) -> TemporalReference:
    """Linear interpolation between the previous and next neighbour; at the end of a run,
    the nearer neighbour itself (its speed measured against the one beyond it)."""
    n = len(frames)
    shape = points.shape[1:]
    ref = np.full((n, *shape), np.nan)
    dt = _nan(n)
    speed = _nan(n)
    p, q = nb.prev, nb.next
    both = (p >= 0) & (q >= 0)
    i = np.flatnonzero(both)
    if len(i):
        fp, fq, fi = frames[p[i]], frames[q[i]], frames[i]
        w = ((fi - fp) / (fq - fp)).reshape((-1,) + (1,) * len(shape))
        ref[i] = points[p[i]] + (points[q[i]] - points[p[i]]) * w
        dt[i] = np.minimum(fi - fp, fq - fi) / fps
        speed[i] = _dist_m(points[p[i]], points[q[i]]) / ((fq - fp) / fps)
    for near, far in ((q, nb.next2), (p, nb.prev2)):  # one-sided at the ends of a run
        j = np.flatnonzero(~both & (near >= 0) & (far >= 0))
        if len(j):
            ref[j] = points[near[j]]
            dt[j] = np.abs(frames[near[j]] - frames[j]) / fps
            speed[j] = _dist_m(points[near[j]], points[far[j]]) / (
                np.abs(frames[far[j]] - frames[near[j]]) / fps
            )
    return TemporalReference(ref=ref, dt_s=dt, neighbour_speed_m_s=speed)


def _dist_m(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    d = np.linalg.norm(a - b, axis=-1)
    if d.ndim > 1:
        d = d.mean(axis=tuple(range(1, d.ndim)))
    return d / MM_PER_M


def _hand_centre(arr: FrameArrays, hand: str) -> np.ndarray:
    return np.median(arr.landmarks_mm[hand], axis=1)


# --------------------------------------------------------------------------
# the checks
# --------------------------------------------------------------------------


def check_non_finite(arr: FrameArrays, cfg: CleanConfig) -> list[Finding]:
    """NaN/inf or degenerate landmarks, labels and poses; a label without landmarks."""
    out: list[Finding] = []
    for hand in HANDS:
        lm, has = arr.landmarks_mm[hand], arr.has_landmarks[hand]
        bad_lm = (~np.isfinite(lm)).sum(axis=(1, 2)).astype(float)
        out.append(
            _finding(
                "non_finite_landmarks", hand, np.where(has, bad_lm, np.nan), has & (bad_lm > 0)
            )
        )
        out.append(
            _finding("label_without_landmarks", hand, np.zeros(arr.n), arr.has_target[hand] & ~has)
        )
        with np.errstate(invalid="ignore"):
            spread = np.linalg.norm(lm - lm.mean(axis=1, keepdims=True), axis=-1).max(axis=1)
        ok = has & (bad_lm == 0)
        out.append(
            _finding(
                "degenerate_landmarks",
                hand,
                np.where(ok, spread, np.nan),
                ok & (spread < cfg.finite.min_hand_spread_mm),
            )
        )
        f = arr.field_mm[hand]
        bad_f = (~np.isfinite(f)).sum(axis=(1, 2)).astype(float)
        out.append(
            _finding(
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
        _finding(
            "non_finite_pose",
            FRAME,
            np.where(arr.has_pose, bad_pose, np.nan),
            arr.has_pose & (bad_pose > 0),
        )
    )
    return out


def check_calibration(arr: FrameArrays, cfg: CleanConfig) -> list[Finding]:
    """Zero, negative or non-finite intrinsics and image sizes; a camera pose that is not rigid."""
    out: list[Finding] = []
    for cam in CAMS:
        K, T, size = arr.K[cam], arr.T_world_from_cam[cam], arr.size_px[cam]
        f_min = np.minimum(K[:, 0, 0], K[:, 1, 1])
        finite = np.isfinite(K).all(axis=(1, 2)) & np.isfinite(size).all(axis=1)
        bad_k = ~finite | ~(f_min > 0) | ~(size.min(axis=1) > 0)
        out.append(_finding(f"bad_intrinsics_{cam}", FRAME, np.where(finite, f_min, np.nan), bad_k))
        err = rotation_error(T[:, :3, :3])
        bottom = np.abs(T[:, 3, :] - np.array([0.0, 0.0, 0.0, 1.0])).max(axis=1)
        err = np.where(np.isfinite(T).all(axis=(1, 2)), np.maximum(err, bottom), np.inf)
        out.append(_finding(f"bad_camera_pose_{cam}", FRAME, err, ~(err <= cfg.rotation.max_error)))
    return out


def check_rotation(arr: FrameArrays, cfg: CleanConfig) -> list[Finding]:
    """An object rotation that is not a rotation: ``||R^T R - I||_F`` or ``|det R - 1|``."""
    err = rotation_error(arr.R_world_from_object)
    ok = arr.valid_pose()
    return [
        _finding(
            "rotation_invalid",
            FRAME,
            np.where(ok, err, np.nan),
            ok & (err > cfg.rotation.max_error),
        )
    ]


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
            _finding("bone_length", hand, rel_max, rows & (rel_max > c.max_relative_deviation))
        )
        below = np.clip(c.min_length_mm - L, 0, None)
        above = np.clip(L - c.max_length_mm, 0, None)
        outside = np.maximum(below, above).max(axis=1)
        out.append(
            _finding(
                "bone_length_range", hand, np.where(valid, outside, np.nan), valid & (outside > 0)
            )
        )
    return out


def check_temporal_jumps(arr: FrameArrays, cfg: CleanConfig) -> list[Finding]:
    """A hand whose landmarks jump off its neighbours' path faster than a hand moves.

    The measured value is the speed (m/s) of the displacement from the position
    its two neighbours predict (their linear interpolation in frame time, 60 fps).
    A single-frame jump also makes both neighbours' differences large; only the
    outlier is flagged because its neighbours must agree with each other (their
    own speed below ``neighbour_agreement_ratio`` times the jump's).
    """
    c = cfg.temporal
    out: list[Finding] = []
    for hand in HANDS:
        valid = arr.valid_hand(hand)
        nb = neighbours(arr, valid, c.max_gap_frames)
        tr = temporal_reference(arr.landmarks_mm[hand], arr.frame_index, nb, c.fps)
        with np.errstate(invalid="ignore", divide="ignore"):
            speed = _dist_m(arr.landmarks_mm[hand], tr.ref) / tr.dt_s
            flag = (speed > c.max_hand_speed_m_s) & (
                tr.neighbour_speed_m_s < c.neighbour_agreement_ratio * speed
            )
        out.append(_finding("temporal_jump", hand, speed, valid & flag))
    return out


def palm_frame_points(landmarks_mm: np.ndarray) -> np.ndarray:
    """Joints (N, 21, 3) in the palm frame: origin the wrist, x towards the middle finger's
    proximal joint, z the normal of the index / pinky proximal joints' plane (rigid metacarpals)."""
    o = landmarks_mm[:, WRIST]
    with np.errstate(invalid="ignore", divide="ignore"):
        x = landmarks_mm[:, 11] - o
        x = x / np.linalg.norm(x, axis=-1, keepdims=True)
        z = np.cross(landmarks_mm[:, 8] - o, landmarks_mm[:, 17] - o)
        z = z - (z * x).sum(-1, keepdims=True) * x
        z = z / np.linalg.norm(z, axis=-1, keepdims=True)
    R = np.stack([x, np.cross(z, x), z], axis=-1)  # world from palm, columns x y z
    return np.einsum("nji,nkj->nki", R, landmarks_mm - o[:, None])


def check_joint_jumps(arr: FrameArrays, cfg: CleanConfig) -> list[Finding]:
    """One joint jumping off its neighbours' path relative to the palm, faster than a finger
    articulates: an annotation error bone lengths can miss (a joint swung around its parent).

    Same outlier rule as :func:`check_temporal_jumps`, per joint, in the palm frame.
    Value: the largest per-joint articulation speed (m/s) of the hand."""
    c = cfg.temporal
    out: list[Finding] = []
    for hand in HANDS:
        valid = arr.valid_hand(hand)
        local = palm_frame_points(arr.landmarks_mm[hand])
        nb = neighbours(arr, valid, c.max_gap_frames)
        tr = temporal_reference(local, arr.frame_index, nb, c.fps)
        with np.errstate(invalid="ignore", divide="ignore"):
            speed = np.linalg.norm(local - tr.ref, axis=-1) / MM_PER_M / tr.dt_s[:, None]  # (N, 21)
            nref = _per_joint_neighbour_speed(local, arr.frame_index, nb, c.fps)
            flag = (
                (speed > c.max_joint_speed_m_s) & (nref < c.neighbour_agreement_ratio * speed)
            ).any(axis=1)
            value = np.where(np.isnan(speed), -np.inf, speed).max(axis=1)
        value = np.where(np.isfinite(value), value, np.nan)
        out.append(_finding("joint_jump", hand, value, valid & flag))
    return out


def _per_joint_neighbour_speed(
    points: np.ndarray, frames: np.ndarray, nb: Neighbours, fps: float
) -> np.ndarray:
    """(N, J) speed of each joint between the two neighbours a reference was built from."""
    n, J = points.shape[:2]
    out = np.full((n, J), np.nan)
    p, q = nb.prev, nb.next
    both = (p >= 0) & (q >= 0)
    i = np.flatnonzero(both)
    out[i] = (
        np.linalg.norm(points[q[i]] - points[p[i]], axis=-1)
        / MM_PER_M
        / ((frames[q[i]] - frames[p[i]]) / fps)[:, None]
    )
    for near, far in ((q, nb.next2), (p, nb.prev2)):
        j = np.flatnonzero(~both & (near >= 0) & (far >= 0))
        dt = (np.abs(frames[far[j]] - frames[near[j]]) / fps)[:, None]
        out[j] = np.linalg.norm(points[far[j]] - points[near[j]], axis=-1) / MM_PER_M / dt
    return out


def _object_centres_mm(arr: FrameArrays) -> np.ndarray:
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


def _headset_centre_mm(arr: FrameArrays) -> np.ndarray:
    return 0.5 * (
        translation(arr.T_world_from_cam["cam0"]) + translation(arr.T_world_from_cam["cam1"])
    )


def check_object_far(arr: FrameArrays, cfg: CleanConfig) -> list[Finding]:
    """An object far beyond reach of the headset (object centre to the mid-point of the cameras)."""
    valid = arr.valid_pose()
    centre = _object_centres_mm(arr)
    dist = np.linalg.norm(centre - _headset_centre_mm(arr), axis=1)
    return [
        _finding(
            "object_far",
            FRAME,
            np.where(valid, dist, np.nan),
            valid & (dist > cfg.cameras.max_object_distance_mm),
        )
    ]


def check_object_jump(arr: FrameArrays, cfg: CleanConfig) -> list[Finding]:
    """An object centre jumping off its neighbours' path faster than a hand moves it (m/s)."""
    valid = arr.valid_pose()
    centre = _object_centres_mm(arr)
    c = cfg.temporal
    nb = neighbours(arr, valid, c.max_gap_frames)
    tr = temporal_reference(centre, arr.frame_index, nb, c.fps)
    with np.errstate(invalid="ignore", divide="ignore"):
        speed = np.linalg.norm(centre - tr.ref, axis=-1) / MM_PER_M / tr.dt_s
        flag = (speed > c.max_object_speed_m_s) & (
            tr.neighbour_speed_m_s < c.neighbour_agreement_ratio * speed
        )
    return [_finding("object_jump", FRAME, speed, valid & flag)]


def check_hands_coincide(arr: FrameArrays, cfg: CleanConfig) -> list[Finding]:
    """The two hands' landmarks coinciding (mean joint distance, mm)."""
    both = arr.valid_hand("left") & arr.valid_hand("right")
    d = _mean_joint_distance(arr.landmarks_mm["left"], arr.landmarks_mm["right"])
    return [
        _finding(
            "hands_coincide",
            FRAME,
            np.where(both, d, np.nan),
            both & (d < cfg.hand_pair.coincide_mm),
        )
    ]


def check_hands_swapped(arr: FrameArrays, cfg: CleanConfig) -> list[Finding]:
    """The two hands swapped: each nearer the other hand's neighbours' path than its own.

    Value: cross / own mean joint distance to the neighbours' paths."""
    c = cfg.hand_pair
    both = arr.valid_hand("left") & arr.valid_hand("right")
    L, R = arr.landmarks_mm["left"], arr.landmarks_mm["right"]
    tr = {}
    for hand in HANDS:
        nb = neighbours(arr, arr.valid_hand(hand), cfg.temporal.max_gap_frames)
        tr[hand] = temporal_reference(arr.landmarks_mm[hand], arr.frame_index, nb, cfg.temporal.fps)
    with np.errstate(invalid="ignore", divide="ignore"):
        own = 0.5 * (
            _mean_joint_distance(L, tr["left"].ref) + _mean_joint_distance(R, tr["right"].ref)
        )
        cross = 0.5 * (
            _mean_joint_distance(L, tr["right"].ref) + _mean_joint_distance(R, tr["left"].ref)
        )
        ratio = cross / own
        # the neighbours must agree with each other, as for a temporal jump (else a
        # neighbour is the swapped one and this frame only looks swapped against it)
        own_speed = own / MM_PER_M / np.maximum(tr["left"].dt_s, tr["right"].dt_s)
        neighbour_speed = np.maximum(
            tr["left"].neighbour_speed_m_s, tr["right"].neighbour_speed_m_s
        )
        agree = neighbour_speed < cfg.temporal.neighbour_agreement_ratio * own_speed
        flag = both & (own > c.swap_min_own_mm) & (ratio < c.swap_ratio) & agree
    measured = both & np.isfinite(ratio)
    return [_finding("hands_swapped", FRAME, np.where(measured, ratio, np.nan), flag)]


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
        out.append(_finding("behind_camera", hand, np.where(valid, best_depth, np.nan), behind))
        best_out = outside.min(axis=1)
        far_out = valid & ~behind & (best_out > c.max_outside_image)
        out.append(
            _finding("outside_image", hand, np.where(valid & ~behind, best_out, np.nan), far_out)
        )
        near = dist.min(axis=1)
        out.append(
            _finding(
                "hand_far",
                hand,
                np.where(valid, near, np.nan),
                valid & (near > c.max_hand_distance_mm),
            )
        )
    return out


def check_field_magnitude(arr: FrameArrays, cfg: CleanConfig) -> list[Finding]:
    """A field vector longer than an object within reach allows (``max_field_mm``)."""
    out = []
    for hand in HANDS:
        has = arr.has_target[hand]
        with np.errstate(invalid="ignore"):
            mag = np.linalg.norm(arr.field_mm[hand], axis=-1).max(axis=1)
        out.append(
            _finding(
                "field_magnitude",
                hand,
                np.where(has, mag, np.nan),
                has & (mag > cfg.labels.max_field_mm),
            )
        )
    return out


def check_label_rule(arr: FrameArrays, cfg: CleanConfig) -> list[Finding]:
    """A target the label rule (FORMAT.md "The target") would not give: hand or object
    confidence not above 0.5, no object pose, or an untracked frame."""
    out = []
    for hand in HANDS:
        conf = arr.confidence[hand]
        bad = arr.has_target[hand] & ~(conf > CONFIDENCE_THRESHOLD)
        out.append(_finding("label_rule_hand_confidence", hand, conf, bad))
    any_target = arr.has_target["left"] | arr.has_target["right"]
    oc = np.where(arr.has_pose, arr.object_confidence, np.nan)
    out.append(_finding("label_rule_object", FRAME, oc, any_target & ~(oc > CONFIDENCE_THRESHOLD)))
    out.append(
        _finding(
            "label_rule_untracked",
            FRAME,
            arr.is_untracked.astype(float),
            any_target & arr.is_untracked,
        )
    )
    return out


def check_nearest_endpoint(arr: FrameArrays, cfg: CleanConfig, chunk: int = 4096) -> list[Finding]:
    """Nearest-vertex rule within a hand: every endpoint of the hand is a vertex of the
    same posed mesh, so no joint may be nearer another joint's endpoint than its own.

    Value: the largest ``|f_j| - min_k |x_j - e_k|`` over the hand's joints (mm).
    (The other hand's endpoints are not used: its own error would blame this hand.)"""
    tol = cfg.labels.nearest_tolerance_mm
    out = []
    for hand in HANDS:
        x, f = arr.landmarks_mm[hand], arr.field_mm[hand]
        ok = (
            arr.has_target[hand] & np.isfinite(x).all(axis=(1, 2)) & np.isfinite(f).all(axis=(1, 2))
        )
        ends = x + f
        excess = _nan(arr.n)
        for s in range(0, arr.n, chunk):
            sl = slice(s, s + chunk)
            d = np.linalg.norm(x[sl, :, None, :] - ends[sl, None, :, :], axis=-1)  # (n, 21, 21)
            with np.errstate(invalid="ignore"):
                excess[sl] = (np.linalg.norm(f[sl], axis=-1) - d.min(axis=2)).max(axis=1)
        excess = np.where(ok, excess, np.nan)
        out.append(_finding("label_not_nearest", hand, excess, ok & (excess > tol)))
    return out


def check_endpoint_extent(arr: FrameArrays, cfg: CleanConfig) -> list[Finding]:
    """Endpoints (object frame) farther from the object's centre than the object's extent
    seen over the whole manifest, by more than a margin: a label that does not belong to
    its own pose. Without the mesh, the extent is a radius: the ``1 - extent_quantile``
    quantile over the object's labelled hands of each hand's farthest endpoint (each hand
    counts once, so a few bad hands do not widen it).

    Value: the hand's farthest endpoint from the object's centre (mm)."""
    c = cfg.labels
    obj = {h: object_frame(arr, arr.endpoints_mm(h)) for h in HANDS}
    radius = {h: _nan(arr.n) for h in HANDS}
    flags = {h: np.zeros(arr.n, dtype=bool) for h in HANDS}
    for code in range(len(arr.object_aliases)):
        rows = {
            h: (arr.object_code == code) & arr.has_target[h] & np.isfinite(obj[h]).all(axis=(1, 2))
            for h in HANDS
        }
        n_hands = sum(int(r.sum()) for r in rows.values())
        if n_hands == 0:
            continue
        centre = np.median(np.concatenate([obj[h][rows[h]].reshape(-1, 3) for h in HANDS]), axis=0)
        for h in HANDS:
            radius[h][rows[h]] = np.linalg.norm(obj[h][rows[h]] - centre, axis=-1).max(axis=1)
        if n_hands < c.min_hands_for_extent:
            continue
        all_r = np.concatenate([radius[h][rows[h]] for h in HANDS])
        limit = (
            np.quantile(all_r, 1 - c.extent_quantile) * (1 + c.extent_margin_fraction)
            + c.extent_margin_mm
        )
        for h in HANDS:
            flags[h] |= rows[h] & (radius[h] > limit)
    return [_finding("endpoint_off_object", h, radius[h], flags[h]) for h in HANDS]


def make_vertex_check(meshes_dir: Path) -> Callable[[FrameArrays, CleanConfig], list[Finding]]:
    """The exact label check with the meshes at hand: each endpoint is a vertex of the
    posed mesh ``<meshes_dir>/<alias>.glb`` (cKDTree in the object frame)."""
    from scipy.spatial import cKDTree

    from show3d_kit.data.glb import read_glb

    def check_endpoint_vertex(arr: FrameArrays, cfg: CleanConfig) -> list[Finding]:
        obj = {h: object_frame(arr, arr.endpoints_mm(h)) for h in HANDS}
        dist = {h: _nan(arr.n) for h in HANDS}
        for code, alias in enumerate(arr.object_aliases):
            rows = {
                h: (arr.object_code == code)
                & arr.has_target[h]
                & np.isfinite(obj[h]).all(axis=(1, 2))
                for h in HANDS
            }
            if not any(r.any() for r in rows.values()):
                continue
            path = meshes_dir / f"{alias}.glb"
            if not path.is_file():
                raise KitError(
                    f"no mesh for object {alias!r} (expected {path.name})", path=meshes_dir
                )
            tree = cKDTree(read_glb(path).vertices_mm)
            for h in HANDS:
                p = obj[h][rows[h]]
                d, _ = tree.query(p.reshape(-1, 3))
                dist[h][rows[h]] = d.reshape(p.shape[:2]).max(axis=1)
        tol = cfg.labels.vertex_tolerance_mm
        return [_finding("endpoint_not_vertex", h, dist[h], dist[h] > tol) for h in HANDS]

    return check_endpoint_vertex


#: Checks of each frame on its own (and of recording / object statistics): the first pass.
STATIC_CHECKS: tuple[Callable[[FrameArrays, CleanConfig], list[Finding]], ...] = (
    check_non_finite,
    check_calibration,
    check_rotation,
    check_label_rule,
    check_bone_lengths,
    check_hands_coincide,
    check_cameras,
    check_object_far,
    check_field_magnitude,
    check_nearest_endpoint,
    check_endpoint_extent,
)
#: Checks against temporal neighbours: the second pass, on the annotations the first
#: pass did not flag (a bad frame must not make its neighbours look bad).
TEMPORAL_CHECKS: tuple[Callable[[FrameArrays, CleanConfig], list[Finding]], ...] = (
    check_temporal_jumps,
    check_joint_jumps,
    check_hands_swapped,
    check_object_jump,
)
DEFAULT_CHECKS = STATIC_CHECKS + TEMPORAL_CHECKS


def without_flagged(arr: FrameArrays, findings: list[Finding]) -> FrameArrays:
    """``arr`` with every flagged hand's landmarks (and a flagged frame's hands and object
    pose) set to NaN, so that they serve as nobody's temporal neighbour."""
    frame_bad = np.zeros(arr.n, dtype=bool)
    hand_bad = {h: np.zeros(arr.n, dtype=bool) for h in HANDS}
    for f in findings:
        if f.scope == FRAME:
            frame_bad |= f.flags
        else:
            hand_bad[f.scope] |= f.flags
    landmarks = {}
    for h in HANDS:
        lm = arr.landmarks_mm[h].copy()
        lm[frame_bad | hand_bad[h]] = np.nan
        landmarks[h] = lm
    t = arr.t_world_mm.copy()
    t[frame_bad] = np.nan
    return dataclasses.replace(arr, landmarks_mm=landmarks, t_world_mm=t)
