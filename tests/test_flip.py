"""Paired flipping keeps the stereo geometry right (flip.py)."""

from __future__ import annotations

import numpy as np
import torch

from show3d_kit.datasets.flip import flip_batch, flip_decisions
from show3d_kit.geometry.camera import inverse_transform, project, transform_points
from show3d_kit.models.batch import synthetic_batch

W, H = 40, 30


def _rotation(rng: np.random.Generator, scale: float = 0.3) -> np.ndarray:
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = rng.uniform(-scale, scale)
    Kx = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * Kx + (1 - np.cos(angle)) * Kx @ Kx


def random_batch(rng: np.random.Generator, B: int = 6, T: int = 3) -> dict[str, torch.Tensor]:
    K = np.zeros((B, 2, 3, 3))
    K[..., 0, 0] = rng.uniform(20, 60, size=(B, 2))
    K[..., 1, 1] = rng.uniform(20, 60, size=(B, 2))
    K[..., 0, 2] = rng.uniform(10, 30, size=(B, 2))
    K[..., 1, 2] = rng.uniform(8, 22, size=(B, 2))
    K[..., 2, 2] = 1
    Tc = np.tile(np.eye(4), (B, 2, 1, 1))
    for b in range(B):
        Tc[b, 1, :3, :3] = _rotation(rng)
        Tc[b, 1, :3, 3] = rng.normal(scale=0.05, size=3) + [0.1, 0, 0]
    has_joints = rng.random((B, 2)) < 0.5
    joints = rng.normal(scale=50, size=(B, 2, 21, 3)) + [0, 0, 500.0]
    joints[~has_joints] = 0.0  # the batch contract: absent joints are zero
    return {
        "images": torch.rand(
            B, T, 2, H, W, generator=torch.Generator().manual_seed(int(rng.integers(1 << 30)))
        ),
        "K_px": torch.tensor(K, dtype=torch.float64),
        "T_cam0_from_cam_m": torch.tensor(Tc, dtype=torch.float64),
        "R_world_from_cam0": torch.tensor(np.stack([_rotation(rng, 3.0) for _ in range(B)])),
        "field_cam0_mm": torch.tensor(rng.normal(scale=30, size=(B, 2, 21, 3))),
        "joints_cam0_mm": torch.tensor(joints),
        "has_target": torch.tensor(rng.random((B, 2)) < 0.5),
        "has_joints": torch.tensor(has_joints),
    }


def _pixels(batch: dict[str, torch.Tensor], points_cam0_m: torch.Tensor) -> list[torch.Tensor]:
    """Pixels (B, N, 2) of camera-0 points in each view."""
    out = []
    for v in range(2):
        T_cam_from_cam0 = inverse_transform(batch["T_cam0_from_cam_m"][:, v])
        pts = transform_points(T_cam_from_cam0[:, None], points_cam0_m)
        uv, z = project(batch["K_px"][:, v][:, None], pts)
        assert bool((z > 0).all())
        out.append(uv)
    return out


def _mirrored(batch: dict[str, torch.Tensor], points_cam0_m: torch.Tensor) -> torch.Tensor:
    """The mirrored scene's points in the flipped sample's camera 0 (the mirrored camera 1):
    ``M T_cam1_from_cam0 X`` (written out here, independently of flip.py)."""
    T_cam1_from_cam0 = inverse_transform(batch["T_cam0_from_cam_m"][:, 1])
    in_cam1 = transform_points(T_cam1_from_cam0[:, None], points_cam0_m)
    return in_cam1 * torch.tensor([-1.0, 1.0, 1.0], dtype=in_cam1.dtype)


def test_flipped_rig_keeps_its_handedness() -> None:
    """Camera 1's centre stays on the same side of camera 0: the baseline's x component (left/right
    in camera 0) keeps its sign and the baseline its length, for random rigs; for a headset-like rig
    the baseline points the same way (a mirrored rig of views kept in place would point the other way)."""
    rng = np.random.default_rng(4)
    for _ in range(10):
        batch = random_batch(rng)
        flipped = flip_batch(batch, torch.ones(6, dtype=torch.bool))
        before = batch["T_cam0_from_cam_m"][:, 1, :3, 3]
        after = flipped["T_cam0_from_cam_m"][:, 1, :3, 3]
        assert bool((torch.sign(after[:, 0]) == torch.sign(before[:, 0])).all())
        torch.testing.assert_close(after.norm(dim=-1), before.norm(dim=-1))
    batch = synthetic_batch(4, 1, (W, H))
    flipped = flip_batch(batch, torch.ones(4, dtype=torch.bool))
    before = batch["T_cam0_from_cam_m"][:, 1, :3, 3]
    after = flipped["T_cam0_from_cam_m"][:, 1, :3, 3]
    cos = (before * after).sum(-1) / (before.norm(dim=-1) * after.norm(dim=-1))
    assert bool((cos > 0.9).all()), cos
    # the toe-in of a rig turned about its vertical axis is kept exactly
    torch.testing.assert_close(
        flipped["T_cam0_from_cam_m"][:, 1, :3, :3], batch["T_cam0_from_cam_m"][:, 1, :3, :3]
    )


def test_mirrored_points_project_to_flipped_pixels_in_both_views() -> None:
    """A point seen at u in view 1 is seen at W-1-u in the new view 0, and likewise view 0 -> 1."""
    rng = np.random.default_rng(0)
    for _ in range(5):
        batch = random_batch(rng)
        B = batch["K_px"].shape[0]
        pts = torch.tensor(rng.normal(scale=0.1, size=(B, 50, 3)) + [0, 0, 0.8])
        before = _pixels(batch, pts)
        flipped = flip_batch(batch, torch.ones(B, dtype=torch.bool))
        after = _pixels(flipped, _mirrored(batch, pts))
        for v in range(2):
            torch.testing.assert_close(after[v][..., 0], (W - 1) - before[1 - v][..., 0])
            torch.testing.assert_close(after[v][..., 1], before[1 - v][..., 1])


def test_targets_and_joints_follow_the_mirrored_scene() -> None:
    """Joints move with the scene's points, a field joins the same mirrored points, hands exchange."""
    rng = np.random.default_rng(5)
    batch = random_batch(rng)
    flip = torch.tensor([True, False] * 3)
    out = flip_batch(batch, flip)
    joints_m = batch["joints_cam0_mm"] / 1000.0
    ends_m = (batch["joints_cam0_mm"] + batch["field_cam0_mm"]) / 1000.0
    mj = _mirrored(batch, joints_m.flatten(1, 2)).view_as(joints_m) * 1000.0
    me = _mirrored(batch, ends_m.flatten(1, 2)).view_as(ends_m) * 1000.0
    for b in (0, 2, 4):
        for h in range(2):  # new hand h is the mirrored old hand 1 - h
            assert bool(out["has_joints"][b, h] == batch["has_joints"][b, 1 - h])
            assert bool(out["has_target"][b, h] == batch["has_target"][b, 1 - h])
            torch.testing.assert_close(out["field_cam0_mm"][b, h], me[b, 1 - h] - mj[b, 1 - h])
            if batch["has_joints"][b, 1 - h]:
                torch.testing.assert_close(out["joints_cam0_mm"][b, h], mj[b, 1 - h])
            else:
                assert bool((out["joints_cam0_mm"][b, h] == 0).all())
    for b in (1, 3, 5):
        for key in ("field_cam0_mm", "joints_cam0_mm", "has_target", "has_joints"):
            assert torch.equal(out[key][b], batch[key][b])


def test_flipped_world_is_the_world_mirrored() -> None:
    """The world of a flipped sample is the old world reflected: R' f' = S (R f) with S a reflection."""
    rng = np.random.default_rng(6)
    batch = random_batch(rng)
    out = flip_batch(batch, torch.ones(6, dtype=torch.bool))
    R = out["R_world_from_cam0"]
    torch.testing.assert_close(R @ R.mT, torch.eye(3, dtype=R.dtype).expand_as(R))
    torch.testing.assert_close(torch.linalg.det(R), torch.ones(6, dtype=R.dtype))
    old_world = (batch["R_world_from_cam0"][:, None, None] @ batch["field_cam0_mm"][..., None])[
        ..., 0
    ]
    new_world = (R[:, None, None] @ out["field_cam0_mm"][..., None])[..., 0].flip(1)
    # the map from old to new world vectors, fitted per sample, is a reflection (S = S^T, S^2 = I, det -1)
    for b in range(6):
        X = old_world[b].reshape(-1, 3)
        Y = new_world[b].reshape(-1, 3)
        keep = X.norm(dim=-1) > 0
        S = torch.linalg.lstsq(X[keep], Y[keep]).solution.mT
        torch.testing.assert_close(S, S.mT, atol=1e-8, rtol=0)
        torch.testing.assert_close(S @ S, torch.eye(3, dtype=S.dtype), atol=1e-8, rtol=0)
        assert abs(float(torch.linalg.det(S)) + 1.0) < 1e-8


def test_flipped_extrinsics_are_proper_rigid_and_images_exchange_and_mirror() -> None:
    rng = np.random.default_rng(1)
    batch = random_batch(rng)
    flip = torch.tensor([True, False, True, False, True, True])
    out = flip_batch(batch, flip)
    R = out["T_cam0_from_cam_m"][..., :3, :3]
    torch.testing.assert_close(R @ R.mT, torch.eye(3, dtype=R.dtype).expand_as(R))
    assert torch.allclose(torch.linalg.det(R), torch.ones(R.shape[:2], dtype=R.dtype))
    torch.testing.assert_close(
        out["T_cam0_from_cam_m"][:, 0], torch.eye(4, dtype=R.dtype).expand(6, 4, 4)
    )
    # pixel (u, v) of view 1 lands on (W - 1 - u, v) of view 0, and view 0 on view 1
    for b in range(6):
        if flip[b]:
            for v in range(2):
                torch.testing.assert_close(
                    out["images"][b, :, v, :, 3], batch["images"][b, :, 1 - v, :, W - 1 - 3]
                )
                torch.testing.assert_close(
                    out["K_px"][b, v, 0, 2], (W - 1) - batch["K_px"][b, 1 - v, 0, 2]
                )
        else:
            for key in ("images", "K_px", "T_cam0_from_cam_m", "R_world_from_cam0"):
                torch.testing.assert_close(out[key][b], batch[key][b])


def test_flipping_twice_is_the_identity() -> None:
    rng = np.random.default_rng(2)
    for _ in range(5):
        batch = random_batch(rng)
        flip = torch.tensor([True, False] * 3)
        twice = flip_batch(flip_batch(batch, flip), flip)
        for key, value in batch.items():
            torch.testing.assert_close(twice[key], value)


def test_flip_decisions_are_seeded_by_step() -> None:
    a = flip_decisions(3, 10, 16, 0.5)
    assert torch.equal(a, flip_decisions(3, 10, 16, 0.5))
    draws = torch.stack([flip_decisions(3, s, 16, 0.5) for s in range(200)])
    assert not torch.equal(draws[0], draws[1])
    assert 0.4 < float(draws.float().mean()) < 0.6
    assert not bool(flip_decisions(3, 10, 16, 0.0).any()) and bool(
        flip_decisions(3, 10, 16, 1.0).all()
    )
