"""The geometric consistency checks of the cleaning stage, one function each.

Each check takes the manifest's arrays (:class:`~show3d_kit.clean.arrays.FrameArrays`)
and the thresholds (:class:`~show3d_kit.clean.config.CleanConfig`) and returns
:class:`~show3d_kit.clean.arrays.Finding`\\ s: a reason code, a scope (``left``,
``right`` or ``frame``), the measured value of every row (NaN where it was not
measured) and the rows it flags. Checks flag whatever is inconsistent;
:mod:`show3d_kit.clean.clean` keeps only flags on rows and hands that have a target.
All rows serve as context (recording medians, temporal neighbours, object extents).

The label rule the checks test against is docs/format.md "The label rule": each joint's
field vector ends on the nearest vertex of the object mesh posed by the frame's
``R, t`` (world from object, ``V_world = V_object R^T + t``).

Where the checks live:

- :mod:`~show3d_kit.clean.checks_hand`: finite landmarks, bone lengths, hands apart, cameras;
- :mod:`~show3d_kit.clean.checks_pose`: calibrations, the object rotation and distance;
- :mod:`~show3d_kit.clean.checks_label`: the label rule, field lengths, nearest endpoints,
  endpoints on the object (and on its mesh's vertices, with the meshes at hand);
- :mod:`~show3d_kit.clean.checks_temporal`: hand, joint and object jumps, swapped hands
  (their neighbours: :mod:`~show3d_kit.clean.neighbours`).

This module lists them in the order they run.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from show3d_kit.clean.arrays import FRAME, Finding, FrameArrays
from show3d_kit.clean.checks_hand import (
    check_bone_lengths,
    check_cameras,
    check_hands_coincide,
    check_non_finite,
)
from show3d_kit.clean.checks_label import (
    check_endpoint_extent,
    check_field_magnitude,
    check_label_rule,
    check_nearest_endpoint,
)
from show3d_kit.clean.checks_pose import check_calibration, check_object_far, check_rotation
from show3d_kit.clean.checks_temporal import (
    check_hands_swapped,
    check_joint_jumps,
    check_object_jump,
    check_temporal_jumps,
)
from show3d_kit.clean.config import CleanConfig
from show3d_kit.constants import HANDS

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
