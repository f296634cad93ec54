"""Paired horizontal flipping of stereo samples (the paper's "paired flipping").

A mirrored stereo pair is a pair of the mirrored scene only once the views are
exchanged: mirroring both images left-right moves camera 1 to the other side of
camera 0, a rig that never occurs at test time (the disparity changes sign). So a
flip mirrors both views *and exchanges them*: the mirrored headset-1 image becomes
view 0, and the rig keeps its handedness (camera 1 stays on the same side).

With ``M = diag(-1, 1, 1)`` (mirror the x axis of a camera frame) and the old
rig ``T_v = T_cam0_from_cam_v`` (``T_0 = I``), the new cameras are ``cam0' = M cam1``
and ``cam1' = M cam0``:

- images: ``view'_0 = mirror(view_1)``, ``view'_1 = mirror(view_0)`` with pixels
  ``u -> (W - 1) - u`` (pixel centres at integers), so ``K'_0`` is ``K_1`` with
  ``cx' = (W - 1) - cx`` and ``K'_1`` is ``K_0`` likewise (``fx``, ``fy``, ``cy`` kept);
- a point ``X0`` of the old camera-0 frame is ``X0' = M T_1^-1 X0`` in the new one,
  and ``T'_v = M T_1^-1 T_(1-v) M`` (``T'_0 = I``; a proper rigid transform again);
- fields (vectors) ``f' = M R_1^T f`` and joints ``J' = M T_1^-1 J`` (translation in mm);
- a mirrored left hand looks like a right hand: the hand axis is exchanged
  (fields, joints and their masks);
- the depth prior (``depth_prior_maps (B, V, 2, H, W)``, the images' pixels) is mirrored and
  its views exchanged as the images: a depth along a camera's z is unchanged by ``M``,
  and so is its reliability.

The world of a flipped sample is the old world mirrored by the reflection ``S``
across the rig's mid-plane: the plane through the rig whose normal (in camera 0)
is ``n = (x_0 + x_1) / |x_0 + x_1|``, the mean of the two cameras' x axes. Then
``R'_world_from_cam0 = S R_0 R_1 M = R_0 (I - 2 n n^T) R_1 M``, a proper rotation,
and a field turned to the (mirrored) world is ``S`` times the old world field.
The mid-plane is the same plane for the flipped rig (its normal changes sign
only), so flipping twice is the identity. The loss is taken in camera 0, so the
mirrored world only has to be consistent, which it is.
"""

from __future__ import annotations

from typing import Any

import torch

from show3d_kit.constants import MM_PER_M
from show3d_kit.errors import KitError
from show3d_kit.geometry.camera import inverse_transform

#: Keys whose hand axis (axis 1) is exchanged by a flip.
HAND_KEYS = ("field_cam0_mm", "has_target", "joints_cam0_mm", "has_joints")


def mirror_matrix(dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """``M = diag(-1, 1, 1, 1)`` as a 4x4 acting on homogeneous camera coordinates."""
    return torch.diag(torch.tensor([-1.0, 1.0, 1.0, 1.0], dtype=dtype))


def flipped_rig(T_cam0_from_cam_m: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(T', A)`` for a rig ``(B, 2, 4, 4)``: the flipped rig ``T'_v = M T_1^-1 T_(1-v) M`` and
    ``A = M T_1^-1`` (``(B, 4, 4)``, metres), which takes old camera-0 points to the new camera 0."""
    M = mirror_matrix(T_cam0_from_cam_m.dtype).to(T_cam0_from_cam_m.device)
    A = M @ inverse_transform(T_cam0_from_cam_m[:, 1])
    new = torch.stack([A @ T_cam0_from_cam_m[:, 1] @ M, A @ T_cam0_from_cam_m[:, 0] @ M], dim=1)
    return new, A


def mirror_plane_normal_cam0(T_cam0_from_cam_m: torch.Tensor) -> torch.Tensor:
    """``(B, 3)``: unit normal of the rig's mid-plane in camera 0 (mean of the two x axes)."""
    x1 = T_cam0_from_cam_m[:, 1, :3, 0]
    x0 = T_cam0_from_cam_m[:, 0, :3, 0]
    n = x0 + x1
    return n / n.norm(dim=-1, keepdim=True).clamp(min=1e-12)


def flipped_world_rotation(
    R_world_from_cam0: torch.Tensor, T_cam0_from_cam_m: torch.Tensor
) -> torch.Tensor:
    """``R'_world_from_cam0 = R_0 (I - 2 n n^T) R_1 M`` of the flipped sample (``(B, 3, 3)``)."""
    n = mirror_plane_normal_cam0(T_cam0_from_cam_m).to(R_world_from_cam0.dtype)
    eye = torch.eye(3, dtype=n.dtype, device=n.device)
    H = eye - 2.0 * n[:, :, None] * n[:, None, :]
    R1 = T_cam0_from_cam_m[:, 1, :3, :3].to(n.dtype)
    M3 = torch.diag(torch.tensor([-1.0, 1.0, 1.0], dtype=n.dtype, device=n.device))
    return R_world_from_cam0 @ H @ R1 @ M3


def _flip_all(batch: dict[str, Any]) -> dict[str, Any]:
    """Every sample of ``batch`` flipped (the keys a flip changes only)."""
    out: dict[str, Any] = {}
    images = batch["images"]
    width = images.shape[-1]
    out["images"] = images.flip(2).flip(-1)
    if "depth_prior_maps" in batch:  # (B, V, 2, H, W): mirrored and exchanged as the images
        out["depth_prior_maps"] = batch["depth_prior_maps"].flip(1).flip(-1)
    K = batch["K_px"].flip(1).clone()
    K[..., 0, 2] = (width - 1) - K[..., 0, 2]
    out["K_px"] = K
    T = batch["T_cam0_from_cam_m"]
    out["T_cam0_from_cam_m"], A = flipped_rig(T)
    if "R_world_from_cam0" in batch:
        out["R_world_from_cam0"] = flipped_world_rotation(batch["R_world_from_cam0"], T)
    R = A[:, None, None, :3, :3]
    t_mm = A[:, None, None, :3, 3] * MM_PER_M
    for key in HAND_KEYS:
        if key not in batch:
            continue
        value = batch[key]
        if key == "field_cam0_mm":
            value = (R.to(value.dtype) @ value[..., None])[..., 0]
        elif key == "joints_cam0_mm":
            value = (R.to(value.dtype) @ value[..., None])[..., 0] + t_mm.to(value.dtype)
            if "has_joints" in batch:  # absent joints stay zero
                value = torch.where(batch["has_joints"][:, :, None, None], value, 0.0 * value)
        out[key] = value.flip(1)
    return out


def flip_batch(batch: dict[str, Any], flip: torch.Tensor) -> dict[str, Any]:
    """A new batch in which the samples where ``flip`` (bool ``(B,)``) holds are flipped.

    ``batch`` follows the model batch contract; images ``(B, T, 2, H, W)``.
    Other keys are passed through unchanged. Give ``flip`` on the host (as the loop
    does): whether any sample flips is then decided without a device sync, and the
    mask goes to the batch's device without one (pinned, non-blocking).
    """
    flip = flip.to(torch.bool)
    any_flip = bool(flip.any())
    if any_flip and "images" not in batch:
        raise KitError(
            "paired flipping needs images; cached encoder features cannot be mirrored: "
            'set flip_probability = 0 for an encoder = "frozen" model'
        )
    out = dict(batch)
    if not any_flip:
        return out
    device = batch["images"].device
    if flip.device != device:
        flip = (flip.pin_memory() if device.type == "cuda" else flip).to(device, non_blocking=True)
    for key, flipped in _flip_all(batch).items():
        value = batch[key]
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
