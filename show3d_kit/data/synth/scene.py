"""A recording's surfaces (object and skin samples) and their world points per frame."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from show3d_kit.data.glb import Mesh
from show3d_kit.data.synth.config import SynthConfig
from show3d_kit.data.synth.hands import HandModel, HandSkin, make_skin, skin_points
from show3d_kit.data.synth.headset import intrinsics
from show3d_kit.data.synth.motion import RecordingTruth
from show3d_kit.data.synth.objects import SurfaceSamples, sample_mesh
from show3d_kit.data.synth.render import LEFT_HAND, OBJECT, RIGHT_HAND, FramePoints, shade

#: Depth at which ``samples_per_px`` holds (closer surfaces get fewer samples per pixel).
REFERENCE_DEPTH_MM = 300.0


def sample_spacing_mm(config: SynthConfig) -> float:
    """Distance between surface samples: ``samples_per_px`` per pixel footprint at 30 cm."""
    footprint = REFERENCE_DEPTH_MM / intrinsics(config).fx_px
    return footprint / float(np.sqrt(config.samples_per_px))


@dataclass(frozen=True)
class SceneSurfaces:
    """Everything drawn of one recording, sampled once."""

    obj: SurfaceSamples
    skins: tuple[HandSkin, HandSkin]
    obj_points_t: np.ndarray  # (3, No) float32, object frame
    obj_normals_t: np.ndarray  # (3, No) float32
    albedo: np.ndarray  # (No + Nleft + Nright,): object, then left, then right skin
    labels: np.ndarray  # (No + Nleft + Nright,) uint8
    cullable: np.ndarray  # (No + Nleft + Nright,) bool


def make_surfaces(
    config: SynthConfig,
    mesh: Mesh,
    hands: tuple[HandModel, HandModel],
    skin_tone: float,
    salt: int,
    rng: np.random.Generator,
) -> SceneSurfaces:
    spacing = sample_spacing_mm(config)
    obj = sample_mesh(mesh, spacing, salt, rng)
    skins = tuple(
        make_skin(hands[h], h == 0, spacing, skin_tone, salt + 100 + h, rng) for h in (0, 1)
    )
    n_obj, n_left, n_right = len(obj.points), skins[0].size, skins[1].size
    return SceneSurfaces(
        obj=obj,
        skins=skins,  # type: ignore[arg-type]
        obj_points_t=np.ascontiguousarray(obj.points.T, dtype=np.float32),
        obj_normals_t=np.ascontiguousarray(obj.normals.T, dtype=np.float32),
        albedo=np.concatenate([obj.albedo, skins[0].albedo, skins[1].albedo]),
        labels=np.concatenate(
            [
                np.full(n_obj, OBJECT, np.uint8),
                np.full(n_left, LEFT_HAND, np.uint8),
                np.full(n_right, RIGHT_HAND, np.uint8),
            ]
        ),
        cullable=np.concatenate([np.full(n_obj, obj.cull), np.ones(n_left + n_right, bool)]),
    )


def frame_points(surf: SceneSurfaces, truth: RecordingTruth, frame: int) -> FramePoints:
    """World samples of ``frame``, shaded, labelled object / left hand / right hand."""
    R, t = truth.R_obj[frame].astype(np.float32), truth.t_obj_mm[frame].astype(np.float32)
    pts = [R @ surf.obj_points_t + t[:, None]]
    nrm = [R @ surf.obj_normals_t]
    for h in (0, 1):
        p, n = skin_points(surf.skins[h], truth.joints_mm[h, frame], truth.hand_R[h, frame])
        pts.append(p)
        nrm.append(n)
    normals = np.concatenate(nrm, axis=1)
    return FramePoints(
        points_mm=np.concatenate(pts, axis=1),
        normals=normals,
        grey=shade(surf.albedo, normals),
        label=surf.labels,
        cullable=surf.cullable,
    )
