"""Temporal neighbours: each row's previous and next valid row of its recording, and where
its points should be judged from those neighbours alone (the temporal checks' reference).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from show3d_kit.clean.arrays import FrameArrays, nan_rows
from show3d_kit.constants import MM_PER_M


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
    dt = nan_rows(n)
    speed = nan_rows(n)
    p, q = nb.prev, nb.next
    both = (p >= 0) & (q >= 0)
    i = np.flatnonzero(both)
    if len(i):
        fp, fq, fi = frames[p[i]], frames[q[i]], frames[i]
        w = ((fi - fp) / (fq - fp)).reshape((-1,) + (1,) * len(shape))
        ref[i] = points[p[i]] + (points[q[i]] - points[p[i]]) * w
        dt[i] = np.minimum(fi - fp, fq - fi) / fps
        speed[i] = mean_distance_m(points[p[i]], points[q[i]]) / ((fq - fp) / fps)
    for near, far in ((q, nb.next2), (p, nb.prev2)):  # one-sided at the ends of a run
        j = np.flatnonzero(~both & (near >= 0) & (far >= 0))
        if len(j):
            ref[j] = points[near[j]]
            dt[j] = np.abs(frames[near[j]] - frames[j]) / fps
            speed[j] = mean_distance_m(points[near[j]], points[far[j]]) / (
                np.abs(frames[far[j]] - frames[near[j]]) / fps
            )
    return TemporalReference(ref=ref, dt_s=dt, neighbour_speed_m_s=speed)


def mean_distance_m(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    d = np.linalg.norm(a - b, axis=-1)
    if d.ndim > 1:
        d = d.mean(axis=tuple(range(1, d.ndim)))
    return d / MM_PER_M


def per_joint_neighbour_speed(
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
