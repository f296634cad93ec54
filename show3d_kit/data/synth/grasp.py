"""The active hand's grasp of the object, planned in the object's rest pose.

Flat or lying objects (``_TOP_GRASP``) are taken from above, the others from
the side, coming from the hand's rest position. The hand then slides along its
approach direction until its nearest joint is a few mm from the surface
(fingertips near the surface, no hand inside the object).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from show3d_kit.constants import PALM_CENTER
from show3d_kit.data.synth.hands import HandModel, joints_local

#: Objects grasped from above (flat or lying), the others from the side.
_TOP_GRASP = ("keyboard", "dumbbell")
#: World up (the table is ``z = 0``).
UP = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class Grasp:
    """Where and how the active hand holds the object at rest (world frame, mm)."""

    R_world_hand: np.ndarray  # (3, 3)
    wrist_mm: np.ndarray  # (3,)
    flex: np.ndarray  # (5,) finger flexion while holding


def frame_from_x(x_axis: np.ndarray, z_hint: np.ndarray) -> np.ndarray:
    """Rotation with columns (x, y, z): ``x`` given, ``z`` as close to ``z_hint`` as orthogonality allows."""
    x = x_axis / np.linalg.norm(x_axis)
    z = z_hint - (z_hint @ x) * x
    z /= np.linalg.norm(z)
    return np.stack([x, np.cross(z, x), z], axis=-1)


def _top_grasp(
    rng: np.random.Generator, alias: str, side: float, R0: np.ndarray, t0: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(hand rotation, palm start, approach) for a grasp from above."""
    approach = np.array([0.0, 0.0, -1.0])
    if alias == "dumbbell":
        axis_w = R0[:, 2]
        fingers = np.cross(UP, axis_w)
        fingers *= np.sign(fingers[1]) or 1.0
        along = axis_w * rng.uniform(-25, 25)
    else:
        long_w = R0[:, 0]
        along = long_w * np.sign(long_w[0] * side or 1.0) * rng.uniform(40, 80)
        fingers = np.array([-side * 0.4, 1.0, 0.0])
    R_g = frame_from_x(fingers, UP)
    palm_start = t0 + along + np.array([0.0, 0.0, 120.0])
    return R_g, palm_start, approach


def _side_grasp(
    rng: np.random.Generator, left: bool, t0: np.ndarray, rest_p_mm: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(hand rotation, palm start, approach) for a grasp from the side, thumb up."""
    to_obj = t0[:2] - rest_p_mm[:2]
    ang = np.arctan2(to_obj[1], to_obj[0]) + np.deg2rad(rng.uniform(-25, 25))
    approach = np.array([np.cos(ang), np.sin(ang), 0.0])
    thumb_w = UP * (1.0 if not left else -1.0) + rng.normal(size=3) * 0.15
    z_h = -approach
    y_h = thumb_w - (thumb_w @ z_h) * z_h
    y_h /= np.linalg.norm(y_h)
    R_g = np.stack([np.cross(y_h, z_h), y_h, z_h], axis=-1)
    height = t0[2] + rng.uniform(-0.15, 0.2) * 2 * t0[2]
    palm_start = np.array([t0[0], t0[1], height]) - approach * 150.0
    return R_g, palm_start, approach


def _fit_grasp(
    model: HandModel,
    left: bool,
    flex: np.ndarray,
    R_hand: np.ndarray,
    palm_start: np.ndarray,
    approach: np.ndarray,
    tree: cKDTree,
    gap_mm: float,
) -> np.ndarray:
    """Wrist position: slide the hand along ``approach`` until its nearest joint is ``gap_mm`` from a vertex."""
    local = joints_local(model, flex[None], left)[0]
    wrist = palm_start - R_hand @ local[PALM_CENTER]
    for _ in range(6):
        pts = local @ R_hand.T + wrist
        d, _ = tree.query(pts)
        step = float(d.min()) - gap_mm
        if abs(step) < 0.5:
            break
        wrist = wrist + step * approach
    return wrist


def plan_grasp(
    rng: np.random.Generator,
    alias: str,
    model: HandModel,
    left: bool,
    R0: np.ndarray,
    t0: np.ndarray,
    rest_p_mm: np.ndarray,
    vertices_mm: np.ndarray,
) -> Grasp:
    """The grasp of object ``alias`` (``vertices_mm``, object frame) at rest pose ``(R0, t0)``.

    ``rest_p_mm`` is the hand's rest position (a side grasp comes from there).
    """
    flex = np.concatenate([[rng.uniform(0.4, 0.7)], rng.uniform(0.45, 0.8, size=4)])
    side = -1.0 if left else 1.0
    if alias in _TOP_GRASP:
        R_g, palm_start, approach = _top_grasp(rng, alias, side, R0, t0)
    else:
        R_g, palm_start, approach = _side_grasp(rng, left, t0, rest_p_mm)
    tree = cKDTree(vertices_mm @ R0.T + t0)
    wrist = _fit_grasp(model, left, flex, R_g, palm_start, approach, tree, rng.uniform(5.0, 11.0))
    return Grasp(R_world_hand=R_g, wrist_mm=wrist, flex=flex)
