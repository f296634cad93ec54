"""Checks of the model batch contract (shapes the models rely on).

``images (B, T, 2, H, W)`` uint8 (as the DataLoader sends them) or float in [0, 1],
with the target frame at ``T // 2`` (models call :func:`images_to_float` first);
``K_px (B, 2, 3, 3)``; ``T_cam0_from_cam_m (B, 2, 4, 4)``; targets
``field_cam0_mm``/``joints_cam0_mm`` ``(B, 2, 21, 3)`` with ``has_target``/``has_joints (B, 2)``.
"""

from __future__ import annotations

from typing import NamedTuple

import torch

from show3d_kit.constants import NUM_JOINTS
from show3d_kit.errors import KitError


class StereoRig(NamedTuple):
    """The batch's two calibrated cameras: ``K_px (B, 2, 3, 3)``, ``T_cam0_from_cam_m
    (B, 2, 4, 4)`` and the image size ``(W, H)`` in pixels the intrinsics are for."""

    K_px: torch.Tensor
    T_cam0_from_cam_m: torch.Tensor
    image_size_px: tuple[int, int]


def images_to_float(images: torch.Tensor) -> torch.Tensor:
    """Images as float32 in [0, 1] on their device: uint8 is scaled by 1/255, float kept.

    The dataset sends uint8 (a quarter of float32's bytes through the workers' IPC,
    pinned memory and the host-to-device copy); the scaling happens here, on the
    device, with the same float32 arithmetic the dataset used before.
    """
    if images.dtype == torch.uint8:
        return images.float() * (1.0 / 255.0)
    return images.float()


def check_inputs(
    batch: dict[str, torch.Tensor],
    window: int,
    variant: str,
    input_size_px: tuple[int, int] | None = None,
) -> tuple[int, int, int]:
    """``(B, H, W)`` of a valid batch for a model of ``window``; KitError otherwise.

    A frozen-encoder batch carries ``features (B, T, 2, C, h, w)`` instead of
    ``images``; its ``(H, W)`` is the model's ``input_size_px`` (width, height)."""
    image_key = "features" if "features" in batch and "images" not in batch else "images"
    for key in (image_key, "K_px", "T_cam0_from_cam_m"):
        if key not in batch:
            raise KitError(f"batch has no {key!r}", where=f"model {variant}")
    images = batch[image_key]
    ndim = 6 if image_key == "features" else 5
    if images.ndim != ndim or images.shape[2] != 2 or images.shape[1] != window:
        raise KitError(
            f"{image_key} must be (B, {window}, 2, {'C, h, w' if ndim == 6 else 'H, W'}), got {tuple(images.shape)}",
            where=f"model {variant}",
        )
    if image_key == "features":
        if input_size_px is None:
            raise KitError(
                "a batch of cached features needs the model's input size", where=f"model {variant}"
            )
        B, H, W = images.shape[0], int(input_size_px[1]), int(input_size_px[0])
    else:
        B, H, W = images.shape[0], images.shape[3], images.shape[4]
    if tuple(batch["K_px"].shape) != (B, 2, 3, 3) or tuple(batch["T_cam0_from_cam_m"].shape) != (
        B,
        2,
        4,
        4,
    ):
        raise KitError(
            "K_px must be (B, 2, 3, 3) and T_cam0_from_cam_m (B, 2, 4, 4)", where=f"model {variant}"
        )
    return B, H, W


def check_targets(batch: dict[str, torch.Tensor], variant: str) -> None:
    B = batch["K_px"].shape[0]
    for key, flag in (("field_cam0_mm", "has_target"), ("joints_cam0_mm", "has_joints")):
        if key not in batch or flag not in batch:
            raise KitError(
                f"batch has no {key!r} / {flag!r} for the loss", where=f"model {variant}"
            )
        if tuple(batch[key].shape) != (B, 2, NUM_JOINTS, 3) or tuple(batch[flag].shape) != (B, 2):
            raise KitError(
                f"{key} must be (B, 2, 21, 3) and {flag} (B, 2)", where=f"model {variant}"
            )


def synthetic_batch(
    batch_size: int,
    window: int,
    input_size_px: tuple[int, int],
    seed: int = 0,
    with_depth_prior: bool = False,
) -> dict[str, torch.Tensor]:
    """A random batch following the contract (for tests, smoke runs and benchmarks).

    A stereo rig with camera 1 8 cm to the right of camera 0 and turned 10 degrees
    inwards; hands about 0.4 m in front; fields of a few centimetres; the right
    hand of the last sample has no target and its joints are absent."""
    g = torch.Generator().manual_seed(seed)
    W, H = input_size_px
    B = batch_size
    f = 0.9 * max(W, H)
    K = torch.tensor([[f, 0.0, (W - 1) / 2], [0.0, f, (H - 1) / 2], [0.0, 0.0, 1.0]])
    K_px = K.expand(B, 2, 3, 3).clone()
    a = torch.deg2rad(torch.tensor(-10.0))
    R = torch.tensor(
        [[torch.cos(a), 0.0, torch.sin(a)], [0.0, 1.0, 0.0], [-torch.sin(a), 0.0, torch.cos(a)]]
    )
    T1 = torch.eye(4)
    T1[:3, :3] = R
    T1[:3, 3] = torch.tensor([0.08, 0.0, 0.0])
    T = torch.stack([torch.eye(4), T1]).expand(B, 2, 4, 4).clone()
    centre = torch.tensor([[-60.0, 20.0, 400.0], [60.0, 20.0, 420.0]])  # mm, left and right hand
    joints = centre[None, :, None] + 25.0 * torch.randn(B, 2, NUM_JOINTS, 3, generator=g)
    field = 30.0 * torch.randn(B, 2, NUM_JOINTS, 3, generator=g)
    has_target = torch.ones(B, 2, dtype=torch.bool)
    has_joints = torch.ones(B, 2, dtype=torch.bool)
    has_target[-1, 1] = False
    has_joints[-1, 1] = False
    field[~has_target] = 0.0
    joints[~has_joints] = 0.0
    batch = {
        "images": torch.rand(B, window, 2, H, W, generator=g),
        "K_px": K_px,
        "T_cam0_from_cam_m": T,
        "R_world_from_cam0": torch.eye(3).expand(B, 3, 3).clone(),
        "field_cam0_mm": field,
        "has_target": has_target,
        "joints_cam0_mm": joints,
        "has_joints": has_joints,
    }
    if with_depth_prior:  # depth about the hands' (mm), reliability in [0.5, 1], 10 % holes
        depth = 410.0 + 40.0 * torch.randn(B, 2, H, W, generator=g)
        rel = 0.5 + 0.5 * torch.rand(B, 2, H, W, generator=g)
        rel = torch.where(torch.rand(B, 2, H, W, generator=g) < 0.1, 0.0, rel)
        batch["depth_prior_maps"] = torch.stack([depth, rel], dim=2)
    return batch
