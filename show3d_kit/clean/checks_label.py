"""Checks of the labels against the label rule (docs/format.md "The label rule"): each joint's field
vector ends on the nearest vertex of the object mesh posed by the frame's ``R, t``.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from show3d_kit.clean.arrays import (
    FRAME,
    Finding,
    FrameArrays,
    finding,
    nan_rows,
    object_frame,
)
from show3d_kit.clean.config import CleanConfig
from show3d_kit.constants import CONFIDENCE_THRESHOLD, HANDS
from show3d_kit.errors import KitError


def check_label_rule(arr: FrameArrays, cfg: CleanConfig) -> list[Finding]:
    """A target the label rule (docs/format.md "The label rule") would not give: hand or object
    confidence not above 0.5, no object pose, or an untracked frame."""
    out = []
    for hand in HANDS:
        conf = arr.confidence[hand]
        bad = arr.has_target[hand] & ~(conf > CONFIDENCE_THRESHOLD)
        out.append(finding("label_rule_hand_confidence", hand, conf, bad))
    any_target = arr.has_target["left"] | arr.has_target["right"]
    oc = np.where(arr.has_pose, arr.object_confidence, np.nan)
    out.append(finding("label_rule_object", FRAME, oc, any_target & ~(oc > CONFIDENCE_THRESHOLD)))
    out.append(
        finding(
            "label_rule_untracked",
            FRAME,
            arr.is_untracked.astype(float),
            any_target & arr.is_untracked,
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
            finding(
                "field_magnitude",
                hand,
                np.where(has, mag, np.nan),
                has & (mag > cfg.labels.max_field_mm),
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
        excess = nan_rows(arr.n)
        for s in range(0, arr.n, chunk):
            sl = slice(s, s + chunk)
            d = np.linalg.norm(x[sl, :, None, :] - ends[sl, None, :, :], axis=-1)  # (n, 21, 21)
            with np.errstate(invalid="ignore"):
                excess[sl] = (np.linalg.norm(f[sl], axis=-1) - d.min(axis=2)).max(axis=1)
        excess = np.where(ok, excess, np.nan)
        out.append(finding("label_not_nearest", hand, excess, ok & (excess > tol)))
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
    radius = {h: nan_rows(arr.n) for h in HANDS}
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
    return [finding("endpoint_off_object", h, radius[h], flags[h]) for h in HANDS]


def make_vertex_check(meshes_dir: Path) -> Callable[[FrameArrays, CleanConfig], list[Finding]]:
    """The exact label check with the meshes at hand: each endpoint is a vertex of the
    posed mesh ``<meshes_dir>/<alias>.glb`` (cKDTree in the object frame)."""
    from scipy.spatial import cKDTree

    from show3d_kit.data.glb import read_glb

    def check_endpoint_vertex(arr: FrameArrays, cfg: CleanConfig) -> list[Finding]:
        obj = {h: object_frame(arr, arr.endpoints_mm(h)) for h in HANDS}
        dist = {h: nan_rows(arr.n) for h in HANDS}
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
        return [finding("endpoint_not_vertex", h, dist[h], dist[h] > tol) for h in HANDS]

    return check_endpoint_vertex
