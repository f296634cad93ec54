"""Calibrated epipolar search along the camera-0 endpoint ray (``eq:epipolar``),
and the direct-epipolar parent field.

The ray goes through the predicted camera-0 2D endpoint (the paper: the view-0
soft 2D endpoint of the two-view stage; ``epipolar_ray = "view0_endpoint"``, the
default) or, with ``epipolar_ray = "coarse_endpoint"``, through the fused two-view
endpoint projected into camera 0 (the kit's rule before issue 18). Either way ``K = 32``
candidate depths are log-spaced around the coarse endpoint's camera-0 depth ``z0``:
``c_jk = backproject(K0, uv0_j, z0_j m_k)``
with ``m_k = exp(linspace(-r, r, K))``, ``r = epipolar_log_depth_half_range``
(design choice; 0.5 covers x0.61 to x1.65 with a constant 3.3 % step). Features
of both views are sampled at each candidate's projection and scored by

    s_jk = 1/(2 sqrt(d)) sum_v <q_j, x^v_jk> + cos(x^L_jk, x^R_jk),

plus, with ``use_aux_candidate_logits``, ``s_aux * aux_jk`` (the paper's D4RT descriptor
logit, which "only reorders these fixed candidates": ``aux (B, H, J, 32)``, one per ray
depth, computed from the batch's depth prior at the candidates by
:func:`show3d_kit.models.jssr.aux_logits.prior_ray_logits`, learned scale ``s_aux``
initialised to 1), masked (non-finite, behind a camera, outside an image) before the softmax;
``ê_ray_j = sum_k P_jk c_jk``. The candidate geometry is built from detached
inputs: gradients reach the ray estimate through ``P`` (the features and
queries), not through the positions the features are read at.

Parent (design choice): ``f̂par = w f̂dir + (1 - w) f̂ray`` with ``f̂ray = 1000 ê_ray - p̂``
and a learned per-joint convex weight ``w = sigmoid(MLP(joint representation))``;
``w = 1`` (direct only) where a ray has no valid candidate.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from show3d_kit.constants import EPIPOLAR_CANDIDATES_K, MM_PER_M
from show3d_kit.geometry.camera import backproject, project
from show3d_kit.models.batch import StereoRig
from show3d_kit.models.heads import mlp
from show3d_kit.models.jssr.aux_logits import prior_ray_logits
from show3d_kit.models.sampling import masked_softmax, sample_views


@dataclass
class RayResult:
    candidates_cam0_m: torch.Tensor  # (B, H, J, K, 3)
    scores: torch.Tensor  # (B, H, J, K) s_jk (unmasked)
    valid: torch.Tensor  # (B, H, J, K) valid in both views
    prob: torch.Tensor  # (B, H, J, K) P_jk, zero where invalid
    endpoint_cam0_m: torch.Tensor  # (B, H, J, 3) ê_ray (zero where no candidate is valid)
    any_valid: torch.Tensor  # (B, H, J)


def depth_multipliers(k: int, log_half_range: float) -> torch.Tensor:
    """``exp(linspace(-r, r, k))``."""
    return torch.exp(torch.linspace(-log_half_range, log_half_range, k))


def ray_candidates(
    uv0_px: torch.Tensor, depth0_m: torch.Tensor, K0_px: torch.Tensor, multipliers: torch.Tensor
) -> torch.Tensor:
    """Candidates ``(B, H, J, K, 3)`` (camera 0, m) on the rays through ``uv0_px (B, H, J, 2)``.

    Depths ``depth0_m (B, H, J) * multipliers (K,)``; ``K0_px (B, 3, 3)``."""
    z = depth0_m[..., None] * multipliers.to(depth0_m)  # (B, H, J, K)
    uv = uv0_px[..., None, :].expand(*z.shape, 2)
    return backproject(K0_px[:, None, None, None], uv, z)


def epipolar_scores(q: torch.Tensor, feats: torch.Tensor) -> torch.Tensor:
    """``s_jk`` of ``eq:epipolar``: ``q (..., d)``, ``feats (..., V=2, K, d)`` -> ``(..., K)``."""
    d = q.shape[-1]
    compat = (feats * q[..., None, None, :]).sum(-1).sum(-2) / (2.0 * math.sqrt(d))
    agree = F.cosine_similarity(feats[..., 0, :, :], feats[..., 1, :, :], dim=-1, eps=1e-6)
    return compat + agree


def epipolar_search(
    q: torch.Tensor,
    uv0_px: torch.Tensor,
    depth0_m: torch.Tensor,
    current_maps: torch.Tensor,
    K_px: torch.Tensor,
    T_cam0_from_cam_m: torch.Tensor,
    image_size_px: tuple[int, int],
    multipliers: torch.Tensor,
    aux: Callable[[torch.Tensor], torch.Tensor] | None = None,
) -> RayResult:
    """``eq:epipolar`` for every joint at once (no loop over joints or candidates).

    ``q (B, H, J, d)`` joint queries; ``current_maps (B, V=2, d, h, w)``; ``aux``: the
    scaled auxiliary logits ``(B, H, J, K)`` of the candidates ``(B, H, J, K, 3)``, added to
    the scores (None: none)."""
    B, H, J, d = q.shape
    cands = ray_candidates(uv0_px, depth0_m, K_px[:, 0], multipliers)  # (B, H, J, K, 3)
    Kc = cands.shape[3]
    feats, _, valid_v = sample_views(
        current_maps, cands.reshape(B, -1, 3), K_px, T_cam0_from_cam_m, image_size_px
    )
    V = feats.shape[1]
    feats = feats.reshape(B, V, H, J, Kc, d).permute(0, 2, 3, 1, 4, 5)  # (B, H, J, V, K, d)
    valid = valid_v.all(dim=1).reshape(B, H, J, Kc)
    scores = epipolar_scores(q, feats)
    if aux is not None:
        scores = scores + aux(cands)
    prob = masked_softmax(scores, valid)
    safe = torch.where(valid[..., None], cands, torch.zeros_like(cands))
    endpoint = (prob[..., None] * safe).sum(dim=-2)
    return RayResult(cands, scores, valid, prob, endpoint, valid.any(dim=-1))


class EpipolarStage(nn.Module):
    """Joint queries, the search, and the convex direct-epipolar parent."""

    def __init__(
        self,
        dim: int,
        hidden: int,
        log_half_range: float,
        k: int = EPIPOLAR_CANDIDATES_K,
        use_aux_logits: bool = False,
        prior_sigma_mm: float = 10.0,
    ):
        super().__init__()
        self.query = nn.Linear(dim, dim)
        self.aux_scale = nn.Parameter(torch.ones(())) if use_aux_logits else None
        self.prior_sigma_mm = float(prior_sigma_mm)
        self.parent_weight = mlp(dim, hidden, 1)
        self.register_buffer("multipliers", depth_multipliers(k, log_half_range), persistent=False)

    def forward(
        self,
        rep: torch.Tensor,
        coarse_cam0_m: torch.Tensor,
        joints_cam0_mm: torch.Tensor,
        field_dir_cam0_mm: torch.Tensor,
        current_maps: torch.Tensor,
        rig: StereoRig,
        ray_uv0_px: torch.Tensor | None = None,
        depth_prior: torch.Tensor | None = None,
    ) -> tuple[RayResult, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Returns the search, ``f̂ray`` (mm), the parent weight ``w`` and ``f̂par`` (mm).

        ``ray_uv0_px (B, H, J, 2)``: the camera-0 pixel the ray goes through (detached
        here); None: the coarse endpoint's projection. ``depth_prior_maps (B, V, 2, H, W)``: the
        batch's depth prior at the rig's image size (:mod:`.aux_logits`), turned into the
        per-depth auxiliary logits (ignored unless the stage was built to use them)."""
        K_px, T_cam0_from_cam_m, image_size_px = rig
        coarse = coarse_cam0_m.detach()
        uv0, z0 = project(K_px[:, 0, None, None], coarse)
        if ray_uv0_px is not None:
            uv0 = ray_uv0_px.detach()
        aux: Callable[[torch.Tensor], torch.Tensor] | None = None
        if self.aux_scale is not None and depth_prior is not None:
            scale, prior, sigma = self.aux_scale, depth_prior, self.prior_sigma_mm

            def prior_logits(cands: torch.Tensor) -> torch.Tensor:
                return scale * prior_ray_logits(cands, prior, K_px, T_cam0_from_cam_m, sigma)

            aux = prior_logits
        ray = epipolar_search(
            self.query(rep),
            uv0,
            z0,
            current_maps,
            K_px,
            T_cam0_from_cam_m,
            image_size_px,
            self.multipliers,
            aux,
        )
        field_ray = MM_PER_M * ray.endpoint_cam0_m - joints_cam0_mm
        w = torch.sigmoid(self.parent_weight(rep)[..., 0])
        w = torch.where(ray.any_valid, w, torch.ones_like(w))
        field_par = w[..., None] * field_dir_cam0_mm + (1.0 - w[..., None]) * field_ray
        return ray, field_ray, w, field_par
