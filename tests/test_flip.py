"""Paired flipping keeps the stereo geometry right (flip.py)."""

from __future__ import annotations

import numpy as np
import torch

from show3d_kit.geometry.camera import inverse_transform, project, transform_points
from show3d_kit.training.flip import flip_batch, flip_decisions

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
    return {
        "images": torch.rand(
            B, T, 2, H, W, generator=torch.Generator().manual_seed(int(rng.integers(1 << 30)))
        ),
        "K_px": torch.tensor(K, dtype=torch.float64),
        "T_cam0_from_cam_m": torch.tensor(Tc, dtype=torch.float64),
        "R_world_from_cam0": torch.tensor(np.stack([_rotation(rng, 3.0) for _ in range(B)])),
        "field_cam0_mm": torch.tensor(rng.normal(scale=30, size=(B, 2, 21, 3))),
        "joints_cam0_mm": torch.tensor(rng.normal(scale=50, size=(B, 2, 21, 3)) + [0, 0, 500.0]),
        "has_target": torch.tensor(rng.random((B, 2)) < 0.5),
        "has_joints": torch.tensor(rng.random((B, 2)) < 0.5),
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


def test_mirrored_points_project_to_flipped_pixels_in_both_views() -> None:
    rng = np.random.default_rng(0)
    for _ in range(5):
        batch = random_batch(rng)
        B = batch["K_px"].shape[0]
        pts = torch.tensor(rng.normal(scale=0.1, size=(B, 50, 3)) + [0, 0, 0.8])
        before = _pixels(batch, pts)
        flip = torch.ones(B, dtype=torch.bool)
        flipped = flip_batch(batch, flip)
        after = _pixels(flipped, pts * torch.tensor([-1.0, 1.0, 1.0], dtype=pts.dtype))
        for v in range(2):
            torch.testing.assert_close(after[v][..., 0], (W - 1) - before[v][..., 0])
            torch.testing.assert_close(after[v][..., 1], before[v][..., 1])


def test_flipped_extrinsics_are_proper_rigid_and_images_mirror() -> None:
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
    # pixel (u, v) of the input lands on (W - 1 - u, v)
    for b in range(6):
        if flip[b]:
            torch.testing.assert_close(
                out["images"][b, ..., :, 3], batch["images"][b, ..., :, W - 1 - 3]
            )
        else:
            torch.testing.assert_close(out["images"][b], batch["images"][b])
            torch.testing.assert_close(out["K_px"][b], batch["K_px"][b])
    torch.testing.assert_close(out["R_world_from_cam0"], batch["R_world_from_cam0"])


def test_hands_swap_and_mirror_with_their_masks() -> None:
    rng = np.random.default_rng(2)
    batch = random_batch(rng)
    flip = torch.tensor([True, False] * 3)
    out = flip_batch(batch, flip)
    m = torch.tensor([-1.0, 1.0, 1.0], dtype=torch.float64)
    for key in ("field_cam0_mm", "joints_cam0_mm"):
        torch.testing.assert_close(
            out[key][0, 0], batch[key][0, 1] * m
        )  # new left = mirrored old right
        torch.testing.assert_close(out[key][0, 1], batch[key][0, 0] * m)
        torch.testing.assert_close(out[key][1], batch[key][1])
    for key in ("has_target", "has_joints"):
        assert torch.equal(out[key][0], batch[key][0].flip(0))
        assert torch.equal(out[key][1], batch[key][1])
    twice = flip_batch(out, flip)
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
