"""A z-buffered point-splat renderer, fast in numpy.

Each surface (the object mesh, the hands' skin) is sampled densely once; per
frame the samples are moved to the world, shaded once (Lambertian under a light
fixed in the world, so a surface point has the same grey value in both views),
then for each camera: back-facing samples are dropped, the rest projected with
the pinhole model of docs/format.md "Camera calibration" (``X_cam = R^T (X_world - t)``, ``u = fx X/Z + cx``)
and splatted onto the 2x2 pixel centres around their projection, keeping the
nearest depth per pixel (one ``np.minimum.at`` on a packed depth|label|grey key).
The background is the textured table plane ``z = 0`` (ray-plane intersection
per pixel) and a plain wall beyond it. Isolated holes are filled from their
nearest neighbour; sensor noise is added last.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from show3d_kit.data.synth.headset import Intrinsics

BACKGROUND, OBJECT, LEFT_HAND, RIGHT_HAND = 0, 1, 2, 3
_LIGHT = np.array([0.35, -0.45, 1.0]) / np.linalg.norm([0.35, -0.45, 1.0])
_AMBIENT = 0.32
_NEAR_MM = 20.0
_FAR_TABLE_MM = 1800.0
_WALL_DEPTH_MM = 4000.0
_DEPTH_SCALE = 10.0  # depth quantum 0.1 mm in the packed key


@dataclass(frozen=True)
class RenderedView:
    """One rendered camera image with its depth and what each pixel shows."""

    image: np.ndarray  # (H, W) uint8
    depth_mm: np.ndarray  # (H, W) float32, along the optical axis
    label: np.ndarray  # (H, W) uint8: BACKGROUND, OBJECT, LEFT_HAND, RIGHT_HAND


@dataclass(frozen=True)
class FramePoints:
    """World samples of one frame, already shaded."""

    points_mm: np.ndarray  # (3, M) float32 (coordinates first: fast column arithmetic)
    normals: np.ndarray  # (3, M) float32, unit, outwards
    grey: np.ndarray  # (M,) uint8
    label: np.ndarray  # (M,) uint8
    cullable: np.ndarray  # (M,) bool: the normal is reliable enough to drop back faces

    @property
    def label_grey(self) -> np.ndarray:
        """``label << 8 | grey`` (uint64), cached: both views pack it into their keys."""
        if "_lg" not in self.__dict__:
            object.__setattr__(self, "_lg", label_grey(self.label, self.grey))
        return self.__dict__["_lg"]


def shade(albedo: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Grey values (uint8) of Lambertian surface points (normals ``(3, M)``); independent of the viewer."""
    lam = np.maximum(_LIGHT[0] * normals[0] + _LIGHT[1] * normals[1] + _LIGHT[2] * normals[2], 0.0)
    grey = (255.0 * albedo) * (_AMBIENT + (1.0 - _AMBIENT) * np.minimum(lam, 1.0))
    return np.minimum(grey, 255.0).astype(np.uint8)


#: Points per row of the maps handed to cv2.remap (which refuses 32767 or more a side).
_REMAP_ROW_PX = 4096


class TableTexture:
    """The table's albedo as a map over world ``(x, y)`` (a fixed random pattern: blotches and grain)."""

    X_RANGE_MM = (-1200.0, 1200.0)
    Y_RANGE_MM = (-400.0, 1800.0)
    CELL_MM = 2.5

    def __init__(self, rng: np.random.Generator):
        w = int((self.X_RANGE_MM[1] - self.X_RANGE_MM[0]) / self.CELL_MM)
        h = int((self.Y_RANGE_MM[1] - self.Y_RANGE_MM[0]) / self.CELL_MM)
        blot = cv2.resize(
            rng.random((h // 28, w // 28)).astype(np.float32), (w, h), interpolation=cv2.INTER_CUBIC
        )
        grain = cv2.resize(
            rng.random((h // 2, w // 40)).astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR
        )
        fine = cv2.resize(
            rng.random((h // 3, w // 3)).astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR
        )
        self.albedo = np.clip(0.16 + 0.2 * blot + 0.1 * grain + 0.06 * fine, 0.0, 1.0).astype(
            np.float32
        )

    def lookup(self, x_mm: np.ndarray, y_mm: np.ndarray) -> np.ndarray:
        """Bilinear albedo at world points on the table (edge values outside the map)."""
        mx = ((x_mm - self.X_RANGE_MM[0]) / self.CELL_MM - 0.5).astype(np.float32).reshape(-1)
        my = ((y_mm - self.Y_RANGE_MM[0]) / self.CELL_MM - 0.5).astype(np.float32).reshape(-1)
        # cv2.remap takes maps below 32767 on a side: rows of _REMAP_ROW_PX points
        n, pad = mx.size, (-mx.size) % _REMAP_ROW_PX
        out = cv2.remap(
            self.albedo,
            np.pad(mx, (0, pad)).reshape(-1, _REMAP_ROW_PX),
            np.pad(my, (0, pad)).reshape(-1, _REMAP_ROW_PX),
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        )
        return out.reshape(-1)[:n]


class Background:
    """The table plane and the wall behind it, rendered per camera pose."""

    def __init__(self, intr: Intrinsics, table: TableTexture):
        u, v = np.meshgrid(
            np.arange(intr.width_px, dtype=np.float32), np.arange(intr.height_px, dtype=np.float32)
        )
        self._rx = ((u - intr.cx_px) / intr.fx_px).reshape(
            -1
        )  # rays (rx, ry, 1) in the camera frame
        self._ry = ((v - intr.cy_px) / intr.fy_px).reshape(-1)
        self._table = table
        self._table_shade = np.float32(255.0 * (_AMBIENT + (1.0 - _AMBIENT) * _LIGHT[2]))

    def key(self, T_world_from_cam: np.ndarray) -> np.ndarray:
        """Packed (depth, label, grey) keys ``(H*W,)`` of the background seen from this pose."""
        R = T_world_from_cam[:3, :3].astype(np.float32)
        c = T_world_from_cam[:3, 3].astype(np.float32)
        rx, ry = self._rx, self._ry
        # world direction of each pixel's ray, scaled so that its optical-axis component is 1
        dx = R[0, 0] * rx + R[0, 1] * ry + R[0, 2]
        dy = R[1, 0] * rx + R[1, 1] * ry + R[1, 2]
        dz = R[2, 0] * rx + R[2, 1] * ry + R[2, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -c[2] / dz  # depth of the table z = 0 along the optical axis
        table = (dz < -1e-6) & (t < _FAR_TABLE_MM)
        depth = np.full(len(rx), np.float32(_WALL_DEPTH_MM))
        grey = np.empty(len(rx), np.float32)
        tt = t[table]
        depth[table] = tt
        grey[table] = self._table_shade * self._table.lookup(
            c[0] + tt * dx[table], c[1] + tt * dy[table]
        )
        wall = ~table
        if wall.any():
            wx, wy, wz = dx[wall], dy[wall], dz[wall]
            grey[wall] = 255.0 * (0.45 + 0.2 * wz / np.sqrt(wx * wx + wy * wy + wz * wz))
        return pack_lg(depth, np.clip(grey, 0, 255).astype(np.uint64))


def pack_lg(depth_mm: np.ndarray, label_grey: np.ndarray) -> np.ndarray:
    """``depth | label | grey`` in one uint64 (so that the minimum key is the nearest sample),
    from the depth and :func:`label_grey`."""
    dq = (np.clip(depth_mm, 0.0, 1e9) * np.float32(_DEPTH_SCALE)).astype(np.uint64)
    return (dq << np.uint64(16)) | label_grey


def label_grey(label: np.ndarray, grey: np.ndarray) -> np.ndarray:
    """``label << 8 | grey`` as uint64, the low bits of a packed key."""
    return (label.astype(np.uint64) << np.uint64(8)) | grey.astype(np.uint64)


def unpack(key: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inverse of :func:`pack_lg`: depth (mm, float32), label and grey (uint8)."""
    depth = (key >> np.uint64(16)).astype(np.float32) / _DEPTH_SCALE
    label = ((key >> np.uint64(8)) & np.uint64(255)).astype(np.uint8)
    grey = (key & np.uint64(255)).astype(np.uint8)
    return depth, label, grey


def _fill_holes(key: np.ndarray, height: int, width: int) -> np.ndarray:
    """A pixel far behind at least 6 of its 8 neighbours is a splat hole: take the nearest neighbour."""
    img = key.reshape(height, width)
    depth = (img >> np.uint64(16)).astype(np.float32) / _DEPTH_SCALE
    nearest = cv2.erode(depth, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_REPLICATE)
    cand_y, cand_x = np.nonzero(nearest < depth - np.maximum(30.0, 0.1 * depth))
    if len(cand_y) == 0:
        return key
    pad = np.pad(img, 1, mode="edge")
    neigh = np.stack(
        [
            pad[cand_y + 1 + dy, cand_x + 1 + dx]
            for dy in (-1, 0, 1)
            for dx in (-1, 0, 1)
            if dy or dx
        ]
    )
    d0 = depth[cand_y, cand_x]
    nd = (neigh >> np.uint64(16)).astype(np.float32) / _DEPTH_SCALE
    hole = (nd < d0[None] - np.maximum(30.0, 0.1 * d0[None])).sum(0) >= 6
    out = img.copy()
    out[cand_y[hole], cand_x[hole]] = neigh[:, hole].min(axis=0)
    return out.reshape(-1)


def render_view(
    frame: FramePoints,
    T_world_from_cam: np.ndarray,
    intr: Intrinsics,
    background_key: np.ndarray,
    noise: np.ndarray | None = None,
) -> RenderedView:
    """Render one view; ``noise`` (H, W) float grey levels is added to the image (not to depth)."""
    R = T_world_from_cam[:3, :3].astype(np.float32)
    c = T_world_from_cam[:3, 3].astype(np.float32)
    W, H = intr.width_px, intr.height_px
    P, N = frame.points_mm, frame.normals
    rx, ry, rz = P[0] - c[0], P[1] - c[1], P[2] - c[2]
    facing = rx * N[0] + ry * N[1] + rz * N[2] <= 0.0
    sel = np.flatnonzero(facing | ~frame.cullable)
    pc = R.T @ np.stack([rx[sel], ry[sel], rz[sel]])  # X_cam = R^T (X_world - t), (3, K)
    z = pc[2]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.float32(1.0) / z
    u = intr.fx_px * pc[0] * inv + intr.cx_px
    v = intr.fy_px * pc[1] * inv + intr.cy_px
    ok = (z > _NEAR_MM) & (u > -1.0) & (u < W) & (v > -1.0) & (v < H)
    u, v, z, sel = u[ok], v[ok], z[ok], sel[ok]
    key_pt = pack_lg(z, frame.label_grey[sel])
    ui = u.astype(np.int64)  # u > -1: truncation is floor except on (-1, 0), handled below
    vi = v.astype(np.int64)
    ui[u < 0] = -1
    vi[v < 0] = -1
    key = background_key.copy()
    for du in (0, 1):
        for dv in (0, 1):
            uu, vv = ui + du, vi + dv
            inside = (uu >= 0) & (uu < W) & (vv >= 0) & (vv < H)
            np.minimum.at(key, vv[inside] * W + uu[inside], key_pt[inside])
    key = _fill_holes(key, H, W)
    depth, label, grey = unpack(key)
    img = grey.reshape(H, W).astype(np.float32)
    if noise is not None:
        img = img + noise
    image = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    return RenderedView(image=image, depth_mm=depth.reshape(H, W), label=label.reshape(H, W))
