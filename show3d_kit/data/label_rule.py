"""The official label rule: for every joint, the vector to the nearest posed mesh vertex.

docs/format.md "The label rule": for each valid hand, a (21, 3) array holding, for every
joint, the vector from the joint to the **nearest vertex** of the object mesh
posed by that frame's ``R, t`` (``V_world = V_object @ R.T + t``), world frame,
millimetres; nearest vertex, not nearest surface point; no clamping.

Two implementations with identical output:

- :func:`fields_brute_force`: the rule as written, a distance from every joint to
  every posed vertex (the reference, used by tests and the benchmark);
- :func:`fields_indexed`: a ``scipy.spatial.cKDTree`` per mesh built once in the
  object frame, queried with the joints moved into the object's frame. The
  query finds candidates; the winner is then chosen among them by the exact
  world-frame distances of the brute-force rule (ties: lowest vertex index, as
  ``argmin``), so the answer is the brute-force one even for a pose whose ``R``
  is not exactly a rotation. Joints whose candidate set cannot be proved
  complete (near-ties, a distorted ``R``) fall back to the brute-force rule.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from show3d_kit.constants import CONFIDENCE_THRESHOLD

#: Candidates fetched per joint from the spatial index before the exact check.
_K_CANDIDATES = 2


def pose_vertices(vertices_mm: np.ndarray, R: np.ndarray, t_mm: np.ndarray) -> np.ndarray:
    """``V @ R.T + t``, written element by element so that every row's value does
    not depend on which other rows are posed with it (bitwise-stable subsets).

    ``vertices_mm`` is ``(..., V, 3)``; ``R`` ``(..., 3, 3)`` and ``t_mm`` ``(..., 3)``
    broadcast against it (give them a vertex axis: ``R[..., None, :, :]``).
    """
    x, y, z = vertices_mm[..., 0:1], vertices_mm[..., 1:2], vertices_mm[..., 2:3]
    return x * R[..., :, 0] + y * R[..., :, 1] + z * R[..., :, 2] + t_mm


def _squared_distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    d = a - b
    return d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1] + d[..., 2] * d[..., 2]


def fields_brute_force(
    vertices_mm: np.ndarray, R: np.ndarray, t_mm: np.ndarray, joints_world_mm: np.ndarray
) -> np.ndarray:
    """The label rule as written: ``(J, 3)`` vectors from each joint to its nearest posed vertex."""
    posed = pose_vertices(vertices_mm, R, t_mm)  # (V, 3)
    d2 = _squared_distances(posed[None, :, :], joints_world_mm[:, None, :])  # (J, V)
    nearest = np.argmin(d2, axis=1)
    return posed[nearest] - joints_world_mm


@dataclass
class MeshIndex:
    """A mesh's vertices (object frame, mm) and their spatial index, built once."""

    vertices_mm: np.ndarray
    tree: cKDTree = field(init=False)

    def __post_init__(self) -> None:
        self.vertices_mm = np.ascontiguousarray(self.vertices_mm, dtype=np.float64)
        self.tree = cKDTree(self.vertices_mm)


def fields_indexed(
    index: MeshIndex, R: np.ndarray, t_mm: np.ndarray, joints_world_mm: np.ndarray
) -> np.ndarray:
    """The label rule through the spatial index, for many frames at once.

    ``R`` is ``(N, 3, 3)``, ``t_mm`` ``(N, 3)``, ``joints_world_mm`` ``(N, J, 3)``;
    returns ``(N, J, 3)``, equal to :func:`fields_brute_force` frame by frame.
    Non-finite joints give non-finite vectors, as the rule as written does.
    """
    V = index.vertices_mm
    n, j = joints_world_mm.shape[:2]
    out = np.full((n, j, 3), np.nan)
    if n == 0:
        return out
    # Joints in the object frame: q = R^-1 (p - t). For a rotation R^-1 = R^T; a general
    # (invertible) R is inverted, and its condition number bounds the candidate ball.
    sv = np.linalg.svd(R, compute_uv=False)  # (N, 3), descending
    invertible = np.isfinite(sv).all(axis=1) & (sv[:, 2] > 1e-9 * np.maximum(sv[:, 0], 1e-300))
    finite_joints = np.isfinite(joints_world_mm).all(axis=2)  # (N, J)
    use_tree = invertible[:, None] & finite_joints
    cond = np.where(invertible, sv[:, 0] / np.where(invertible, sv[:, 2], 1.0), np.inf)

    Rinv = np.zeros_like(R)
    Rinv[invertible] = np.linalg.inv(R[invertible])
    q = np.einsum("nab,njb->nja", Rinv, joints_world_mm - t_mm[:, None, :])
    k = min(_K_CANDIDATES, len(V))
    flat_q = np.where(use_tree[..., None], q, 0.0).reshape(-1, 3)
    dist_obj, idx = index.tree.query(flat_q, k=k, workers=-1)
    dist_obj = dist_obj.reshape(n, j, k)
    idx = idx.reshape(n, j, k)

    # Exact world-frame distances of the candidates, as the brute-force rule computes them.
    cand = pose_vertices(V[idx], R[:, None, None, :, :], t_mm[:, None, None, :])  # (N, J, k, 3)
    d2 = _squared_distances(cand, joints_world_mm[:, :, None, :])  # (N, J, k)
    # Winner: smallest distance, then smallest vertex index (argmin's tie rule).
    order = np.lexsort((idx, d2), axis=-1)
    best = np.take_along_axis(order, np.zeros((n, j, 1), dtype=np.int64), axis=-1)[..., 0]
    best_vertex = np.take_along_axis(cand, best[..., None, None], axis=2)[:, :, 0, :]

    # The candidate set is complete when every vertex that could be nearer in the world lies
    # inside it: any vertex within cond * d_min (object frame) of q was returned.
    radius = cond[:, None] * dist_obj[..., 0] * (1 + 1e-9) + 1e-9
    complete = use_tree & ((k == len(V)) | (dist_obj[..., -1] > radius))
    out[complete] = best_vertex[complete] - joints_world_mm[complete]
    for fi, ji in zip(*np.nonzero(~complete)):
        out[fi, ji] = fields_brute_force(V, R[fi], t_mm[fi], joints_world_mm[fi, ji][None])[0]
    return out


def hand_has_target(confidence: float | None, landmarks: np.ndarray | None) -> bool:
    """A hand is valid with confidence strictly above 0.5 and landmarks (docs/format.md "The label rule")."""
    return (
        confidence is not None
        and landmarks is not None
        and float(confidence) > CONFIDENCE_THRESHOLD
    )


def object_is_valid(confidence: float | None) -> bool:
    """The object counts with confidence strictly above 0.5 (docs/format.md "The label rule")."""
    return confidence is not None and float(confidence) > CONFIDENCE_THRESHOLD
