"""Two-view endpoints (paper, "Network Overview", last three sentences; Table 1
row "+ Two-view Endpoints").

For each view, every joint query attends to that view's current-frame tokens
(one scaled dot-product attention head with a learned per-view query offset).
The attention map gives a soft 2D endpoint (soft-argmax: the attention-weighted
mean of the cell centres, in pixels of that view) and a pooled feature; from
``[pooled, joint representation]`` MLPs predict the endpoint depth
(``depth_prior_m * exp(.)``, positive by construction, metres along that view's
optical axis) and a confidence logit. Calibration back-projects each view's
estimate and moves it into camera 0 (``T_cam0_from_cam_m``); a softmax over the
two confidences fuses them into the coarse endpoint (camera 0, metres).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn

from show3d_kit.geometry.camera import backproject, transform_points
from show3d_kit.models.heads import mlp
from show3d_kit.models.tokens import patch_centres_px, sine_position_code


@dataclass
class TwoViewResult:
    uv_px: torch.Tensor  # (B, 2 hands, 21, V, 2) soft 2D endpoint in each view
    depth_m: torch.Tensor  # (B, 2, 21, V) depth along each view's axis
    view_weight: torch.Tensor  # (B, 2, 21, V) softmax of the confidences
    per_view_cam0_m: torch.Tensor  # (B, 2, 21, V, 3) each view's estimate in camera 0
    endpoint_cam0_m: torch.Tensor  # (B, 2, 21, 3) the fused coarse endpoint


def fuse_views(
    uv_px: torch.Tensor,
    depth_m: torch.Tensor,
    weight: torch.Tensor,
    K_px: torch.Tensor,
    T_cam0_from_cam_m: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Each view's estimate in camera 0 ``(B, V, P, 3)`` and their fusion ``(B, P, 3)``.

    ``uv_px (B, V, P, 2)`` pixels of view v, ``depth_m (B, V, P)`` along view v's axis,
    ``weight (B, V, P)`` summing to 1 over views; back-project with ``K_px (B, V, 3, 3)``,
    move into camera 0 with ``T_cam0_from_cam_m (B, V, 4, 4)``, take the weighted mean."""
    pts_v = backproject(K_px[:, :, None], uv_px, depth_m)
    pts0 = transform_points(T_cam0_from_cam_m[:, :, None], pts_v)
    return pts0, (weight[..., None] * pts0).sum(dim=1)


class TwoViewEndpoints(nn.Module):
    def __init__(self, dim: int, hidden: int, depth_prior_m: float):
        super().__init__()
        self.dim = dim
        self.depth_prior_m = depth_prior_m
        self.q = nn.Linear(dim, dim)
        self.k = nn.Linear(dim, dim)
        self.v = nn.Linear(dim, dim)
        self.view_query = nn.Parameter(torch.zeros(2, dim))
        self.depth = mlp(2 * dim, hidden, 1)
        self.confidence = mlp(2 * dim, hidden, 1)

    def forward(
        self,
        rep: torch.Tensor,
        current_maps: torch.Tensor,
        K_px: torch.Tensor,
        T_cam0_from_cam_m: torch.Tensor,
        image_size_px: tuple[int, int],
    ) -> TwoViewResult:
        """``rep (B, 2, 21, D)``; ``current_maps (B, V, D, h, w)``, the target frame."""
        B, V, D, h, w = current_maps.shape
        H, J = rep.shape[1], rep.shape[2]
        tokens = current_maps.flatten(3).transpose(2, 3) + sine_position_code(
            h, w, D, rep.device
        )  # (B, V, hw, D)
        keys, values = self.k(tokens), self.v(tokens)
        q = self.q(rep).reshape(B, 1, H * J, D) + self.view_query[None, :V, None]  # (B, V, HJ, D)
        attn = torch.softmax(q @ keys.transpose(-1, -2) / math.sqrt(D), dim=-1)  # (B, V, HJ, hw)
        centres = patch_centres_px(h, w, image_size_px, rep.device)  # (hw, 2)
        uv = attn @ centres  # (B, V, HJ, 2)
        pooled = attn @ values  # (B, V, HJ, D)
        feat = torch.cat([pooled, rep.reshape(B, 1, H * J, D).expand(B, V, -1, -1)], dim=-1)
        depth = self.depth_prior_m * torch.exp(self.depth(feat)[..., 0])  # (B, V, HJ)
        weight = torch.softmax(self.confidence(feat)[..., 0], dim=1)  # over views
        pts0, fused = fuse_views(uv, depth, weight, K_px, T_cam0_from_cam_m)

        def hands_first(x: torch.Tensor) -> torch.Tensor:  # (B, V, HJ, ...) -> (B, H, J, V, ...)
            x = x.reshape(B, V, H, J, *x.shape[3:])
            return x.permute(0, 2, 3, 1, *range(4, x.ndim))

        return TwoViewResult(
            uv_px=hands_first(uv),
            depth_m=hands_first(depth),
            view_weight=hands_first(weight),
            per_view_cam0_m=hands_first(pts0),
            endpoint_cam0_m=fused.reshape(B, H, J, 3),
        )
