"""The hand-shared local surface support (supplement, ``eq:support``).

Each hand's 21 parent endpoints ``ē_j = p̂_j + f̂par_j`` (camera 0, metres) are
projected into camera 0 in *normalised image coordinates* ``n = (x/z, y/z)``
(the ray slope, equal to ``(pixel - principal point) / focal``; independent of
the image size). Around each, 5 image-plane offsets (``constants.SUPPORT_OFFSETS``:
centre, left, right, up, down; "up" is -y, image rows grow downwards) of radius
``rho`` and 9 log-spaced depth multipliers ``exp(linspace(-0.25, 0.25, 9))`` are
back-projected: ``c = (n_x', n_y', 1) z_j m_l`` with ``n' = n_j + rho o_p``.

Candidate order (a fixed fact the tests rely on): ``k = j * 45 + p * 9 + l``;
the centre offset at multiplier 1 (``p = 0, l = 4``) is the parent endpoint itself.
The joint index is discarded afterwards: all 21 queries score all 945.

Radius (design choice): ``rho = clamp(0.5 * RMS distance of the hand's valid
projected endpoints from their mean, 0.04, 0.08)``: half the hand's endpoint
spread in the image, at least a few millimetres at arm's length. Construction
is from detached parent endpoints (candidates are hypotheses, not outputs).

Masking: candidates with non-finite coordinates or non-positive camera-0 depth
are invalid here; those projecting outside either view (or behind camera 1) are
masked by :func:`show3d_kit.models.sampling.sample_views` in the scorer.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from show3d_kit.constants import (
    NUM_JOINTS,
    SUPPORT_DEPTH_MULTIPLIERS,
    SUPPORT_LOG_DEPTH_HALF_RANGE,
    SUPPORT_OFFSETS,
    SUPPORT_RADIUS_MAX,
    SUPPORT_RADIUS_MIN,
)

#: Radius as a fraction of the RMS spread of the projected endpoints.
RADIUS_SPREAD_FRACTION: float = 0.5
#: Floor of z_base (metres), so that log(z_k / z_base) stays finite.
MIN_BASE_DEPTH_M: float = 1e-3


@dataclass
class SupportSet:
    candidates_cam0_m: torch.Tensor  # (B, H, 945, 3)
    valid: torch.Tensor  # (B, H, 945): finite and in front of camera 0
    z_base_m: torch.Tensor  # (B, H) median parent-endpoint depth
    radius: torch.Tensor  # (B, H) offset radius, normalised image coordinates
    source_joint: (
        torch.Tensor
    )  # (945,) the joint each candidate was built from (for tests and plots)


def support_radius(norm_xy: torch.Tensor, ok: torch.Tensor) -> torch.Tensor:
    """``rho (B, H)`` from projected endpoints ``norm_xy (B, H, J, 2)`` valid where ``ok (B, H, J)``."""
    w = ok.to(norm_xy.dtype)[..., None]
    safe = torch.where(ok[..., None], norm_xy, torch.zeros_like(norm_xy))
    count = w.sum(dim=-2).clamp(min=1.0)
    mean = (safe * w).sum(dim=-2) / count
    var = (((safe - mean[..., None, :]) ** 2).sum(-1, keepdim=True) * w).sum(dim=-2) / count
    rms = var[..., 0].sqrt()
    return (RADIUS_SPREAD_FRACTION * rms).clamp(SUPPORT_RADIUS_MIN, SUPPORT_RADIUS_MAX)


def build_support(parent_cam0_m: torch.Tensor) -> SupportSet:
    """``eq:support``: 21 x 5 x 9 = 945 candidates per hand from ``parent_cam0_m (B, H, 21, 3)``."""
    e = parent_cam0_m.detach()
    B, H, J, _ = e.shape
    z = e[..., 2]
    ok = torch.isfinite(e).all(-1) & (z > 0)
    zs = torch.where(ok, z, torch.ones_like(z))
    norm_xy = e[..., :2] / zs[..., None]  # (B, H, J, 2)
    rho = support_radius(norm_xy, ok)
    offsets = torch.tensor(SUPPORT_OFFSETS, dtype=e.dtype, device=e.device)  # (5, 2)
    mult = torch.exp(
        torch.linspace(
            -SUPPORT_LOG_DEPTH_HALF_RANGE,
            SUPPORT_LOG_DEPTH_HALF_RANGE,
            SUPPORT_DEPTH_MULTIPLIERS,
            dtype=e.dtype,
            device=e.device,
        )
    )  # (9,)
    n = norm_xy[:, :, :, None, :] + rho[:, :, None, None, None] * offsets  # (B, H, J, 5, 2)
    depth = z[:, :, :, None, None] * mult  # (B, H, J, 1, 9)
    P, L = offsets.shape[0], mult.shape[0]
    xyz = torch.stack(
        [
            n[..., 0:1].expand(B, H, J, P, L) * depth,
            n[..., 1:2].expand(B, H, J, P, L) * depth,
            depth.expand(B, H, J, P, L),
        ],
        dim=-1,
    )
    cands = xyz.reshape(B, H, J * P * L, 3)
    valid = (
        torch.isfinite(cands).all(-1)
        & (cands[..., 2] > 0)
        & ok[..., None, None].expand(B, H, J, P, L).reshape(B, H, -1)
    )
    safe_z = torch.where(ok, z, torch.full_like(z, float("nan")))
    z_base = torch.nanmedian(safe_z, dim=-1).values
    z_base = torch.where(torch.isfinite(z_base), z_base, torch.ones_like(z_base)).clamp(
        min=MIN_BASE_DEPTH_M
    )
    source = torch.arange(J, device=e.device).repeat_interleave(P * L)
    assert cands.shape[2] == NUM_JOINTS * P * L or J != NUM_JOINTS
    return SupportSet(cands, valid, z_base, rho, source)
