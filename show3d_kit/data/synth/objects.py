"""Procedural object meshes (mm, object frame) named with official aliases, and
their surface samples for the splat renderer.

Each shape is a surface of revolution (a lathe of a closed profile), a box, a
torus section, or a union of those, with 500 to 4000 vertices and 5 to 25 cm
across. The object frame has its origin at the bounding-box centre. The meshes
are written with :func:`show3d_kit.data.glb.write_glb`; with ``--meshes`` the
official meshes replace them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from show3d_kit.data.glb import Mesh
from show3d_kit.data.synth.texture import object_albedo
from show3d_kit.errors import KitError


def _grid_faces(nu: int, nv: int, wrap_u: bool, wrap_v: bool) -> np.ndarray:
    """Two triangles per cell of an ``nu x nv`` vertex grid (index ``iu * nv + iv``)."""
    cu = nu if wrap_u else nu - 1
    cv = nv if wrap_v else nv - 1
    iu, iv = np.meshgrid(np.arange(cu), np.arange(cv), indexing="ij")
    a = iu * nv + iv
    b = ((iu + 1) % nu) * nv + iv
    c = ((iu + 1) % nu) * nv + (iv + 1) % nv
    d = iu * nv + (iv + 1) % nv
    return np.concatenate(
        [np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)]
    )


def _resample_profile(profile: list[tuple[float, float]], n: int) -> np.ndarray:
    pts = np.asarray(profile, dtype=np.float64)
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    q = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(q, s, pts[:, 0]), np.interp(q, s, pts[:, 1])], -1)


def lathe(profile: list[tuple[float, float]], n_around: int, n_profile: int) -> Mesh:
    """Surface of revolution about z of a (radius, z) profile from the bottom pole to the top pole."""
    rz = _resample_profile(profile, n_profile)
    ang = np.linspace(0.0, 2.0 * np.pi, n_around, endpoint=False)
    r, z = rz[:, 0], rz[:, 1]
    v = np.stack(
        [
            np.cos(ang)[:, None] * r[None],
            np.sin(ang)[:, None] * r[None],
            np.broadcast_to(z, (n_around, len(z))),
        ],
        -1,
    ).reshape(-1, 3)
    faces = _grid_faces(n_around, n_profile, wrap_u=True, wrap_v=False)
    return Mesh(vertices_mm=v, faces=faces[:, ::-1].copy())


def box(size_mm: tuple[float, float, float], n: int) -> Mesh:
    """An axis-aligned box centred at the origin, each face an ``n x n`` grid."""
    half = np.asarray(size_mm, dtype=np.float64) / 2.0
    g = np.linspace(-1.0, 1.0, n)
    a, b = np.meshgrid(g, g, indexing="ij")
    verts, faces = [], []
    base = 0
    for axis in range(3):
        for sign in (-1.0, 1.0):
            p = np.zeros((n, n, 3))
            u_ax, v_ax = (axis + 1) % 3, (axis + 2) % 3
            p[..., axis] = sign
            p[..., u_ax] = a
            p[..., v_ax] = b
            f = _grid_faces(n, n, False, False)
            if sign < 0:
                f = f[:, ::-1]
            verts.append(p.reshape(-1, 3) * half)
            faces.append(f + base)
            base += n * n
    return Mesh(vertices_mm=np.concatenate(verts), faces=np.concatenate(faces))


def torus(
    major_mm: float, minor_mm: float, n_major: int, n_minor: int, arc: float = 2.0 * np.pi
) -> Mesh:
    """A torus (or a section of one, ``arc`` radians) about z in the xy plane."""
    full = arc >= 2.0 * np.pi - 1e-9
    u = np.linspace(0.0, arc, n_major, endpoint=not full)
    w = np.linspace(0.0, 2.0 * np.pi, n_minor, endpoint=False)
    uu, ww = np.meshgrid(u, w, indexing="ij")
    rr = major_mm + minor_mm * np.cos(ww)
    v = np.stack([rr * np.cos(uu), rr * np.sin(uu), minor_mm * np.sin(ww)], -1).reshape(-1, 3)
    return Mesh(vertices_mm=v, faces=_grid_faces(n_major, n_minor, wrap_u=full, wrap_v=True))


def _union(*parts: tuple[Mesh, np.ndarray, np.ndarray]) -> Mesh:
    """Concatenate meshes, each moved by (R, t)."""
    verts, faces, base = [], [], 0
    for mesh, R, t in parts:
        verts.append(mesh.vertices_mm @ R.T + t)
        faces.append(mesh.faces + base)
        base += len(mesh.vertices_mm)
    return Mesh(vertices_mm=np.concatenate(verts), faces=np.concatenate(faces))


def _rot_x(deg: float) -> np.ndarray:
    a = np.deg2rad(deg)
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def _rot_z(deg: float) -> np.ndarray:
    a = np.deg2rad(deg)
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


_I = np.eye(3)
_O = np.zeros(3)


def _cylinder_profile(r: float, h: float) -> list[tuple[float, float]]:
    return [(0.0, -h / 2), (r, -h / 2), (r, h / 2), (0.0, h / 2)]


def _build(alias: str) -> Mesh:
    if alias == "mug":
        body = lathe(_cylinder_profile(41.0, 96.0), 40, 34)
        handle = torus(27.0, 7.0, 20, 10, arc=np.pi)
        # the half-torus in the xz plane, its ends on the body's side
        return _union(
            (body, _I, _O), (handle, _rot_x(90.0) @ _rot_z(-90.0), np.array([38.0, 0.0, 0.0]))
        )
    if alias == "cansoup":
        return lathe(
            [(0.0, -51.0), (31.0, -51.0), (34.0, -47.0), (34.0, 47.0), (31.0, 51.0), (0.0, 51.0)],
            40,
            36,
        )
    if alias == "keyboard":
        return box((240.0, 90.0, 24.0), 20)
    if alias == "milk":
        return box((70.0, 70.0, 190.0), 16)
    if alias == "mustard":
        return lathe(
            [
                (0.0, -92.0),
                (30.0, -92.0),
                (31.0, 30.0),
                (22.0, 58.0),
                (11.0, 66.0),
                (11.0, 84.0),
                (6.0, 92.0),
                (0.0, 92.0),
            ],
            36,
            48,
        )
    if alias == "dumbbell":
        return lathe(
            [
                (0.0, -100.0),
                (34.0, -100.0),
                (36.0, -55.0),
                (14.0, -52.0),
                (13.0, 52.0),
                (36.0, 55.0),
                (34.0, 100.0),
                (0.0, 100.0),
            ],
            32,
            56,
        )
    raise KitError(
        f"no procedural mesh for object alias {alias!r}; known: {', '.join(PROCEDURAL_ALIASES)}"
    )


PROCEDURAL_ALIASES: tuple[str, ...] = ("mug", "cansoup", "keyboard", "milk", "mustard", "dumbbell")
#: How each object rests on the table (world-from-object rotation before the yaw):
#: the dumbbell lies on its side, the others stand on their base.
REST_TILT_DEG: dict[str, float] = {"dumbbell": 90.0}


def procedural_mesh(alias: str) -> Mesh:
    """The procedural mesh of ``alias``, centred at its bounding-box centre (mm)."""
    mesh = _build(alias)
    v = mesh.vertices_mm
    centre = (v.min(0) + v.max(0)) / 2.0
    return Mesh(vertices_mm=v - centre, faces=mesh.faces.astype(np.int64))


def rest_rotation(alias: str) -> np.ndarray:
    """World-from-object rotation of the object resting upright (before its yaw)."""
    return _rot_x(REST_TILT_DEG.get(alias, 0.0))


@dataclass(frozen=True)
class SurfaceSamples:
    """Points on a surface in its own frame, with outward normals and grey albedo."""

    points: np.ndarray  # (N, 3) float64
    normals: np.ndarray  # (N, 3) float64, unit
    albedo: np.ndarray  # (N,) float32 in [0, 1]
    cull: bool  # whether normals are reliable enough for back-face culling


def sample_mesh(
    mesh: Mesh, spacing_mm: float, salt: int, rng: np.random.Generator
) -> SurfaceSamples:
    """About ``area / spacing^2`` points spread over the triangles by area; flat normals.

    Normals are oriented outwards by the sign of the enclosed volume; they are
    used for back-face culling only when the mesh looks closed (volume clearly
    non-zero), otherwise every sample is kept and the z-buffer alone decides.
    """
    v, f = mesh.vertices_mm, mesh.faces
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    cross = np.cross(b - a, c - a)
    area2 = np.linalg.norm(cross, axis=1)
    total = float(area2.sum()) / 2.0
    volume = float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum()) / 6.0
    extent = v.max(0) - v.min(0)
    closed = abs(volume) > 0.05 * float(np.prod(extent))
    sign = 1.0 if volume >= 0 else -1.0
    n = max(int(total / spacing_mm**2), 100)
    prob = area2 / area2.sum()
    tri = rng.choice(len(f), size=n, p=prob)
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    w0, w1, w2 = 1.0 - s, s * (1.0 - r2), s * r2
    pts = w0[:, None] * a[tri] + w1[:, None] * b[tri] + w2[:, None] * c[tri]
    nrm = sign * cross[tri] / np.maximum(area2[tri], 1e-12)[:, None]
    return SurfaceSamples(
        points=pts, normals=nrm, albedo=object_albedo(pts, salt).astype(np.float32), cull=closed
    )
