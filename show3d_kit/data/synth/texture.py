"""Procedural textures: deterministic functions of a 3D point.

A surface point keeps its grey value whatever camera sees it, so the two views
of the synthetic headset agree where they see the same point (real stereo).
"""

from __future__ import annotations

import numpy as np

_M1 = np.uint64(0xFF51AFD7ED558CCD)
_M2 = np.uint64(0xC4CEB9FE1A85EC53)
_PRIMES = (np.uint64(73856093), np.uint64(19349663), np.uint64(83492791))


def _hash01(ix: np.ndarray, iy: np.ndarray, iz: np.ndarray, salt: int) -> np.ndarray:
    """A value in [0, 1) for each integer lattice point (splitmix-style mixing)."""
    with np.errstate(over="ignore"):
        h = (ix.astype(np.uint64) * _PRIMES[0]) ^ (iy.astype(np.uint64) * _PRIMES[1])
        h ^= iz.astype(np.uint64) * _PRIMES[2]
        h ^= np.uint64(salt & 0xFFFFFFFF) * np.uint64(0x9E3779B97F4A7C15)
        h ^= h >> np.uint64(33)
        h *= _M1
        h ^= h >> np.uint64(33)
        h *= _M2
        h ^= h >> np.uint64(33)
    return (h >> np.uint64(40)).astype(np.float64) / float(1 << 24)


def value_noise(points_mm: np.ndarray, cell_mm: float, salt: int) -> np.ndarray:
    """Smooth 3D value noise in [0, 1] with lattice spacing ``cell_mm``."""
    q = np.asarray(points_mm, dtype=np.float64) / cell_mm
    i = np.floor(q)
    f = q - i
    w = f * f * (3.0 - 2.0 * f)
    i = i.astype(np.int64)
    out = np.zeros(q.shape[:-1])
    for dx in (0, 1):
        wx = w[..., 0] if dx else 1.0 - w[..., 0]
        for dy in (0, 1):
            wy = w[..., 1] if dy else 1.0 - w[..., 1]
            for dz in (0, 1):
                wz = w[..., 2] if dz else 1.0 - w[..., 2]
                out += wx * wy * wz * _hash01(i[..., 0] + dx, i[..., 1] + dy, i[..., 2] + dz, salt)
    return out


def object_albedo(points_obj_mm: np.ndarray, salt: int) -> np.ndarray:
    """Albedo in about [0.15, 0.95] of object-frame points: multi-scale noise plus stripes."""
    p = np.asarray(points_obj_mm, dtype=np.float64)
    n = (
        0.45 * value_noise(p, 38.0, salt)
        + 0.35 * value_noise(p, 13.0, salt + 1)
        + 0.20 * value_noise(p, 5.0, salt + 2)
    )
    rs = np.random.default_rng(salt)
    d = rs.normal(size=3)
    d /= np.linalg.norm(d)
    stripes = (np.sin(2.0 * np.pi * (p @ d) / rs.uniform(18.0, 32.0)) > 0.3).astype(np.float64)
    return np.clip(0.12 + 0.68 * n + 0.18 * stripes, 0.0, 1.0)


def skin_albedo(points_hand_mm: np.ndarray, base: float, salt: int) -> np.ndarray:
    """Skin albedo of hand-frame (rest pose) points: ``base`` with fine low-contrast noise."""
    p = np.asarray(points_hand_mm, dtype=np.float64)
    n = 0.6 * value_noise(p, 9.0, salt) + 0.4 * value_noise(p, 3.5, salt + 7)
    return np.clip(base + 0.22 * (n - 0.5), 0.0, 1.0)
