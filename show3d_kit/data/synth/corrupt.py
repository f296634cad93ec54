"""The messy parts of real annotations, and inconsistent annotations made on purpose.

Messy (docs/format.md "The label rule"; these frames lose their targets by the label rule):
``is_synthesized`` camera poses (re-interpolated, in one view or both), frames
with no object pose key or an object confidence <= 0.5, frames with no hand key,
with ``null`` landmarks, or with a hand confidence <= 0.5 (exactly 0.5 included).

Inconsistent (the cleaning stage's ground truth, ``synth_truth.json``): on
frames that are multiples of ``test_stride`` (so sampled at 10 and at 5 fps),
that would have a target, with no messy frame and no other inconsistency within
``inconsistency_margin_samples`` sampled frames. The videos keep the true scene.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from show3d_kit.constants import CONFIDENCE_THRESHOLD, HANDS, NUM_JOINTS, PALM_CENTER, WRIST
from show3d_kit.data.synth.config import SynthConfig
from show3d_kit.data.synth.headset import interpolate_poses
from show3d_kit.data.synth.motion import RecordingTruth

#: Inconsistency kinds and their scope: "hand" (the corrupted hand's name) or "frame".
KINDS: dict[str, str] = {
    "bone_length": "hand",
    "temporal_jump": "hand",
    "hands_swapped": "frame",
    "hands_coincide": "frame",
    "rotation_invalid": "frame",
    "behind_camera": "hand",
    "object_far": "frame",
}


@dataclass
class Annotations:
    """What the annotation files of one recording say (mutable while corrupting)."""

    T_world_from_cam: np.ndarray  # (2, T, 4, 4) as written
    synthesized: np.ndarray  # (2, T) bool
    object_present: np.ndarray  # (T,) bool: a key in object_pose.json
    object_confidence: np.ndarray  # (T,)
    R_obj: np.ndarray  # (T, 3, 3)
    t_obj_mm: np.ndarray  # (T, 3)
    hand_present: np.ndarray  # (2, T) bool: a key in hand_poses
    hand_confidence: np.ndarray  # (2, T)
    landmarks_mm: np.ndarray  # (2, T, 21, 3)
    landmarks_null: np.ndarray  # (2, T) bool
    t_column: bool  # object t written as 3x1 nested lists
    messy: np.ndarray  # (T,) bool: any messy annotation on this frame


def clean_annotations(
    truth: RecordingTruth, t_column: bool, rng: np.random.Generator
) -> Annotations:
    """The true poses with ordinary confidences (object 0.8-1, hands 0.6-1)."""
    n = truth.n_frames
    return Annotations(
        T_world_from_cam=truth.T_world_from_cam.copy(),
        synthesized=np.zeros((2, n), bool),
        object_present=np.ones(n, bool),
        object_confidence=rng.uniform(0.8, 1.0, size=n),
        R_obj=truth.R_obj.copy(),
        t_obj_mm=truth.t_obj_mm.copy(),
        hand_present=np.ones((2, n), bool),
        hand_confidence=rng.uniform(0.6, 1.0, size=(2, n)),
        landmarks_mm=truth.joints_mm.copy(),
        landmarks_null=np.zeros((2, n), bool),
        t_column=t_column,
        messy=np.zeros(n, bool),
    )


def _runs(rng: np.random.Generator, mean: float, n: int, max_len: int) -> list[tuple[int, int]]:
    out = []
    for _ in range(int(rng.poisson(mean))):
        length = int(rng.integers(1, max_len + 1))
        start = int(rng.integers(0, max(n - length, 1)))
        out.append((start, min(start + length, n)))
    return out


def _low_confidence(rng: np.random.Generator, length: int) -> np.ndarray:
    """Confidences <= 0.5 for a run; its first frame is exactly 0.5 (the rule is strict)."""
    c = rng.uniform(0.1, CONFIDENCE_THRESHOLD, size=length)
    c[0] = CONFIDENCE_THRESHOLD
    return c


def add_messy(ann: Annotations, config: SynthConfig, rng: np.random.Generator) -> None:
    """Make runs of frames messy, as real recordings are (see the module docstring)."""
    n = len(ann.messy)
    m = config.max_run_frames
    for a, b in _runs(rng, config.synthesized_runs, n, m):
        which = int(rng.integers(0, 3))  # 0: headset0, 1: headset1, 2: both
        for view in (0, 1) if which == 2 else (which,):
            ann.synthesized[view, a:b] = True
            ann.T_world_from_cam[view, a:b] = interpolate_poses(ann.T_world_from_cam[view], a, b)
        ann.messy[a:b] = True
    for a, b in _runs(rng, config.object_missing_runs, n, m):
        ann.object_present[a:b] = False
        ann.messy[a:b] = True
    for a, b in _runs(rng, config.object_low_confidence_runs, n, m):
        ann.object_confidence[a:b] = _low_confidence(rng, b - a)
        ann.messy[a:b] = True
    for h in range(2):
        for a, b in _runs(rng, config.hand_missing_runs, n, m):
            ann.hand_present[h, a:b] = False
            ann.messy[a:b] = True
        for a, b in _runs(rng, config.hand_null_runs, n, m):
            ann.landmarks_null[h, a:b] = True
            ann.hand_confidence[h, a:b] = rng.uniform(0.0, 1.0, size=b - a)
            ann.messy[a:b] = True
        for a, b in _runs(rng, config.hand_low_confidence_runs, n, m):
            ann.hand_confidence[h, a:b] = _low_confidence(rng, b - a)
            ann.messy[a:b] = True


def has_target(ann: Annotations, frame: int) -> np.ndarray:
    """(2,) bool: which hands have a target at ``frame`` (docs/format.md "The label rule", either view's flag)."""
    if (
        ann.synthesized[:, frame].any()
        or not ann.object_present[frame]
        or ann.object_confidence[frame] <= CONFIDENCE_THRESHOLD
    ):
        return np.zeros(2, bool)
    return (
        ann.hand_present[:, frame]
        & ~ann.landmarks_null[:, frame]
        & (ann.hand_confidence[:, frame] > CONFIDENCE_THRESHOLD)
    )


def eligible_frames(ann: Annotations, config: SynthConfig) -> list[int]:
    """Sampled frames that may be made inconsistent: fully clean, no messy frame within the margin."""
    margin = config.inconsistency_margin_samples * config.test_stride
    n = len(ann.messy)
    out = []
    for f in range(0, n, config.test_stride):
        lo, hi = max(f - margin, 0), min(f + margin + 1, n)
        if not ann.messy[lo:hi].any() and has_target(ann, f).all():
            out.append(f)
    return out


def plan_inconsistencies(
    candidates: dict[int, list[int]], per_kind: int, config: SynthConfig, rng: np.random.Generator
) -> list[tuple[int, int, str]]:
    """Pick ``(recording, frame, kind)``: kinds in turn, each in the recording with the fewest so far.

    Frames of one recording are kept more than the margin apart (in sampled frames).
    """
    gap = (config.inconsistency_margin_samples + 1) * config.test_stride
    taken: dict[int, list[int]] = {r: [] for r in candidates}
    order = list(candidates)
    rng.shuffle(order)
    out: list[tuple[int, int, str]] = []
    for _ in range(per_kind):
        for kind in KINDS:
            best = None
            for r in sorted(order, key=lambda r: len(taken[r])):
                free = [f for f in candidates[r] if all(abs(f - g) >= gap for g in taken[r])]
                if free:
                    best = (r, free[int(rng.integers(0, len(free)))])
                    break
            if best is None:
                return out
            taken[best[0]].append(best[1])
            out.append((best[0], best[1], kind))
    return out


def _unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def apply_inconsistency(ann: Annotations, frame: int, kind: str, rng: np.random.Generator) -> str:
    """Corrupt ``frame``'s annotation by ``kind``; returns the scope: ``left``, ``right`` or ``frame``."""
    f = frame
    lm = ann.landmarks_mm
    h = int(rng.integers(0, 2))
    if kind == "bone_length":
        joints = [j for j in range(NUM_JOINTS) if j not in (WRIST, PALM_CENTER)]
        j = joints[int(rng.integers(0, len(joints)))]
        lm[h, f, j] += rng.uniform(30.0, 60.0) * _unit(rng)
    elif kind == "temporal_jump":
        lm[h, f] += rng.uniform(120.0, 250.0) * _unit(rng)
    elif kind == "hands_swapped":
        lm[:, f] = lm[::-1, f].copy()
    elif kind == "hands_coincide":
        lm[1 - h, f] = lm[h, f] + np.clip(rng.normal(0.0, 0.6, size=(NUM_JOINTS, 3)), -1.1, 1.1)
    elif kind == "rotation_invalid":
        R = ann.R_obj[f]
        if rng.random() < 0.5:
            ann.R_obj[f] = R * rng.uniform(1.3, 2.0)
        else:
            shear = np.eye(3)
            i, k = rng.choice(3, size=2, replace=False)
            shear[i, k] = rng.uniform(0.3, 0.8)
            ann.R_obj[f] = R @ shear
    elif kind == "behind_camera":
        T = ann.T_world_from_cam[:, f]
        centre = T[:, :3, 3].mean(0)
        forward = T[:, :3, 2].mean(0)
        forward /= np.linalg.norm(forward)
        lm[h, f] = lm[h, f] - lm[h, f, WRIST] + centre - rng.uniform(1100.0, 1800.0) * forward
    elif kind == "object_far":
        ann.t_obj_mm[f] = ann.t_obj_mm[f] + rng.uniform(1500.0, 3000.0) * _unit(rng)
    else:
        raise ValueError(f"unknown inconsistency kind {kind!r}")
    return HANDS[h] if KINDS[kind] == "hand" else "frame"
