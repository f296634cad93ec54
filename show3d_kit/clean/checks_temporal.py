"""Checks against temporal neighbours (:mod:`show3d_kit.clean.neighbours`): a hand, a joint
or the object jumping off its neighbours' path, and the two hands swapped.
"""

from __future__ import annotations

import numpy as np

from show3d_kit.clean.arrays import (
    FRAME,
    Finding,
    FrameArrays,
    finding,
    mean_joint_distance_mm,
)
from show3d_kit.clean.checks_pose import object_centres_mm
from show3d_kit.clean.config import CleanConfig
from show3d_kit.clean.neighbours import (
    mean_distance_m,
    neighbours,
    per_joint_neighbour_speed,
    temporal_reference,
)
from show3d_kit.constants import HANDS, MM_PER_M, WRIST, joint_index

#: The palm frame's joints (rigid metacarpals), by name.
_MIDDLE_PROXIMAL = joint_index("middle_proximal")
_INDEX_PROXIMAL = joint_index("index_proximal")
_PINKY_PROXIMAL = joint_index("pinky_proximal")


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
            speed = mean_distance_m(arr.landmarks_mm[hand], tr.ref) / tr.dt_s
            flag = (speed > c.max_hand_speed_m_s) & (
                tr.neighbour_speed_m_s < c.neighbour_agreement_ratio * speed
            )
        out.append(finding("temporal_jump", hand, speed, valid & flag))
    return out


def palm_frame_points(landmarks_mm: np.ndarray) -> np.ndarray:
    """Joints (N, 21, 3) in the palm frame: origin the wrist, x towards the middle finger's
    proximal joint, z the normal of the index / pinky proximal joints' plane (rigid metacarpals)."""
    o = landmarks_mm[:, WRIST]
    with np.errstate(invalid="ignore", divide="ignore"):
        x = landmarks_mm[:, _MIDDLE_PROXIMAL] - o
        x = x / np.linalg.norm(x, axis=-1, keepdims=True)
        z = np.cross(landmarks_mm[:, _INDEX_PROXIMAL] - o, landmarks_mm[:, _PINKY_PROXIMAL] - o)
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
            nref = per_joint_neighbour_speed(local, arr.frame_index, nb, c.fps)
            flag = (
                (speed > c.max_joint_speed_m_s) & (nref < c.neighbour_agreement_ratio * speed)
            ).any(axis=1)
            value = np.where(np.isnan(speed), -np.inf, speed).max(axis=1)
        value = np.where(np.isfinite(value), value, np.nan)
        out.append(finding("joint_jump", hand, value, valid & flag))
    return out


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
            mean_joint_distance_mm(L, tr["left"].ref) + mean_joint_distance_mm(R, tr["right"].ref)
        )
        cross = 0.5 * (
            mean_joint_distance_mm(L, tr["right"].ref) + mean_joint_distance_mm(R, tr["left"].ref)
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
    return [finding("hands_swapped", FRAME, np.where(measured, ratio, np.nan), flag)]


def check_object_jump(arr: FrameArrays, cfg: CleanConfig) -> list[Finding]:
    """An object centre jumping off its neighbours' path faster than a hand moves it (m/s)."""
    valid = arr.valid_pose()
    centre = object_centres_mm(arr)
    c = cfg.temporal
    nb = neighbours(arr, valid, c.max_gap_frames)
    tr = temporal_reference(centre, arr.frame_index, nb, c.fps)
    with np.errstate(invalid="ignore", divide="ignore"):
        speed = np.linalg.norm(centre - tr.ref, axis=-1) / MM_PER_M / tr.dt_s
        flag = (speed > c.max_object_speed_m_s) & (
            tr.neighbour_speed_m_s < c.neighbour_agreement_ratio * speed
        )
    return [finding("object_jump", FRAME, speed, valid & flag)]
