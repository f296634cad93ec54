"""Paired horizontal flipping of stereo samples (the paper's "paired flipping").

Both views are mirrored left-right together and the geometry is kept right.
With ``M = diag(-1, 1, 1)`` (mirror the x axis of every camera frame):

- pixels ``u -> (W - 1) - u`` (pixel centres at integers), so each view's
  intrinsics become ``cx' = (W - 1) - cx`` (``fx``, ``fy``, ``cy`` unchanged);
- a camera-0 point ``X0`` becomes ``M X0``; since ``X0 = T X1`` for a view's
  ``T = T_cam0_from_cam``, the mirrored pair satisfies ``M X0 = (M T M)(M X1)``:
  ``T' = M T M``, which is again a proper rigid transform (``det(M R M) = det R``);
- fields and joints in camera 0 are mirrored (``x -> -x``);
- a mirrored left hand looks like a right hand: the hand axis is swapped
  (fields, joints and their masks).

``R_world_from_cam0`` stays as it is: mirroring the world by the reflection
``S = R0 M R0^T`` together with the cameras gives the mirrored scene the same
camera-0 rotation.
"""

from __future__ import annotations

from typing import Any

import torch

from show3d_kit.errors import KitError

#: Keys whose hand axis (axis 1) is swapped by a flip.
HAND_KEYS = ("field_cam0_mm", "has_target", "joints_cam0_mm", "has_joints")


def mirror_matrix(dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """``M = diag(-1, 1, 1, 1)`` as a 4x4 acting on homogeneous camera coordinates."""
    return torch.diag(torch.tensor([-1.0, 1.0, 1.0, 1.0], dtype=dtype))


def flip_batch(batch: dict[str, Any], flip: torch.Tensor) -> dict[str, Any]:
    """A new batch in which the samples where ``flip`` (bool ``(B,)``) holds are mirrored.

    ``batch`` follows the model batch contract; images ``(B, T, 2, H, W)``.
    Other keys are passed through unchanged.
    """
    if "candidate_logits_aux" in batch and bool(flip.any()):
        raise KitError(
            "paired flipping of precomputed candidate logits is not supported; set flip_probability = 0"
        )
    flip = flip.to(torch.bool)
    if not bool(flip.any()):
        return dict(batch)
    if "images" not in batch:
        raise KitError(
            "paired flipping needs images; cached encoder features cannot be mirrored: "
            'set flip_probability = 0 for an encoder = "frozen" model'
        )
    out = dict(batch)
    sel = flip.view(-1, *([1] * 4))
    images = batch["images"]
    width = images.shape[-1]
    out["images"] = torch.where(sel, images.flip(-1), images)

    K = batch["K_px"].clone()
    K_flipped = K.clone()
    K_flipped[..., 0, 2] = (width - 1) - K[..., 0, 2]
    out["K_px"] = torch.where(flip.view(-1, 1, 1, 1), K_flipped, K)

    T = batch["T_cam0_from_cam_m"]
    M = mirror_matrix(T.dtype).to(T.device)
    out["T_cam0_from_cam_m"] = torch.where(flip.view(-1, 1, 1, 1), M @ T @ M, T)

    mirror3 = torch.tensor([-1.0, 1.0, 1.0], dtype=batch["field_cam0_mm"].dtype, device=T.device)
    for key in HAND_KEYS:
        value = batch[key]
        if key in ("field_cam0_mm", "joints_cam0_mm"):
            flipped = (value * mirror3).flip(1)
        else:
            flipped = value.flip(1)
        shape = (-1,) + (1,) * (value.dim() - 1)
        out[key] = torch.where(flip.view(shape), flipped, value)
    return out


def flip_decisions(seed: int, step: int, global_batch: int, probability: float) -> torch.Tensor:
    """Which samples of optimizer step ``step``'s global batch are flipped (bool ``(global_batch,)``).

    Drawn from a generator seeded by ``(seed, step)`` alone, so the decision does
    not depend on how many processes share the batch nor on a resumption.
    """
    gen = torch.Generator().manual_seed((int(seed) * 1_000_003 + int(step) * 7919 + 17) % (2**63))
    return torch.rand(global_batch, generator=gen) < probability
