"""Learned stereo candidate score and surface endpoint (supplement,
``eq:pair-feature``, ``eq:surface-score``, ``eq:surface-endpoint``).

For candidate ``k`` of a hand's support, features ``x^L_k``, ``x^R_k`` are sampled
from the two current-frame maps at its projections, and

    g_k = [u^L_k, u^R_k - u^L_k, log(z_k / z_base)]          (u: normalised image coords of each view)
    z_k = phi([(x^L + x^R)/2, |x^L - x^R|, x^L * x^R, g_k])  (phi: MLP to 48 dims)
    a_jk = <q_j, z_k> / sqrt(48) + r(z_k)  [+ s_aux * aux_jk]
    P_jk = masked softmax_k a_jk,    ê_surf_j = sum_k P_jk c_k.

``z_k`` in ``g_k`` is the candidate's camera-0 depth. The paper's D4RT auxiliary
logit is not added here: it "only reorders" the epipolar stage's 32 ray depths
(:mod:`show3d_kit.models.jssr.epipolar`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import torch
from torch import nn

from show3d_kit.constants import PAIR_FEATURE_DIM
from show3d_kit.models.heads import mlp
from show3d_kit.models.jssr.support import SupportSet
from show3d_kit.models.sampling import masked_softmax, sample_views


@dataclass
class SurfaceResult:
    logits: torch.Tensor  # (B, H, J, N) a_jk (unmasked)
    valid: torch.Tensor  # (B, H, N) valid in both views
    prob: torch.Tensor  # (B, H, J, N) P_jk
    endpoint_cam0_m: torch.Tensor  # (B, H, J, 3) ê_surf
    pooled: torch.Tensor  # (B, H, J, 48) sum_k P_jk z_k
    entropy: torch.Tensor  # (B, H, J) selection entropy
    expected_score: torch.Tensor  # (B, H, J) sum_k P_jk a_jk
    any_valid: torch.Tensor  # (B, H, J)


def normalised_coords(pixels_px: torch.Tensor, K_px: torch.Tensor) -> torch.Tensor:
    """``(pixel - principal point) / focal`` (the ray slope x/z); ``K_px`` broadcasts."""
    c = torch.stack([K_px[..., 0, 2], K_px[..., 1, 2]], dim=-1)
    f = torch.stack([K_px[..., 0, 0], K_px[..., 1, 1]], dim=-1)
    return (pixels_px - c) / f


def select_from_support(
    logits: torch.Tensor, valid: torch.Tensor, candidates_cam0_m: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """``eq:surface-endpoint``: ``P (B, H, J, N)`` and ``ê_surf (B, H, J, 3)``.

    ``logits (B, H, J, N)``, ``valid (B, H, N)``, ``candidates_cam0_m (B, H, N, 3)``:
    every joint of a hand selects from the same N candidates."""
    prob = masked_softmax(logits, valid[:, :, None, :])
    return prob, surface_endpoint(prob, valid, candidates_cam0_m)


def surface_endpoint(
    prob: torch.Tensor, valid: torch.Tensor, candidates_cam0_m: torch.Tensor
) -> torch.Tensor:
    """``eq:surface-endpoint``'s ``ê_surf = sum_k P_jk c_k`` (B, H, J, 3), the invalid
    candidates (where P is 0) read as the origin so that they add nothing."""
    safe = torch.where(valid[..., None], candidates_cam0_m, torch.zeros_like(candidates_cam0_m))
    return prob @ safe


def without_selection_grad(result: SurfaceResult, candidates_cam0_m: torch.Tensor) -> SurfaceResult:
    """``result`` with the selection's gradient stopped (model key ``selection_grad_from_output``
    false): the same values, but P, the pooled feature, the entropy and the expected score
    are detached; ``ê_surf = sg(P) c`` keeps the candidates' gradient (to the parent)."""
    return replace(
        result,
        endpoint_cam0_m=surface_endpoint(result.prob.detach(), result.valid, candidates_cam0_m),
        pooled=result.pooled.detach(),
        entropy=result.entropy.detach(),
        expected_score=result.expected_score.detach(),
    )


class SurfaceSelector(nn.Module):
    def __init__(self, dim: int, hidden: int):
        super().__init__()
        self.phi = mlp(3 * dim + 5, hidden, PAIR_FEATURE_DIM)
        self.query = nn.Linear(dim, PAIR_FEATURE_DIM)
        self.quality = nn.Linear(PAIR_FEATURE_DIM, 1)

    def forward(
        self,
        rep: torch.Tensor,
        support: SupportSet,
        current_maps: torch.Tensor,
        K_px: torch.Tensor,
        T_cam0_from_cam_m: torch.Tensor,
        image_size_px: tuple[int, int],
    ) -> SurfaceResult:
        cands = support.candidates_cam0_m  # (B, H, N, 3)
        B, H, N, _ = cands.shape
        feats, pixels, valid_v = sample_views(
            current_maps, cands.reshape(B, H * N, 3), K_px, T_cam0_from_cam_m, image_size_px
        )
        V = feats.shape[1]
        valid = valid_v.all(dim=1).reshape(B, H, N) & support.valid
        xL = feats[:, 0].reshape(B, H, N, -1)
        xR = feats[:, 1].reshape(B, H, N, -1)
        u = normalised_coords(pixels, K_px[:, :, None])  # (B, V, HN, 2)
        u = torch.where(valid_v[..., None], u, torch.zeros_like(u)).reshape(B, V, H, N, 2)
        safe_z = torch.where(support.valid, cands[..., 2], support.z_base_m[..., None])
        g = torch.cat(
            [
                u[:, 0],
                u[:, 1] - u[:, 0],
                torch.log(safe_z / support.z_base_m[..., None])[..., None],
            ],
            dim=-1,
        )
        z = self.phi(
            torch.cat([0.5 * (xL + xR), (xL - xR).abs(), xL * xR, g], dim=-1)
        )  # (B, H, N, 48)
        q = self.query(rep)  # (B, H, J, 48)
        logits = (
            q @ z.transpose(-1, -2) / math.sqrt(PAIR_FEATURE_DIM)
            + self.quality(z)[..., 0][:, :, None, :]
        )
        prob, endpoint = select_from_support(logits, valid, cands)
        pooled = prob @ z
        logp = torch.log(prob.clamp(min=1e-30))
        entropy = -(prob * logp).sum(-1)
        expected = (prob * torch.where(valid[:, :, None], logits, torch.zeros_like(logits))).sum(-1)
        any_valid = valid.any(-1)[:, :, None].expand(-1, -1, rep.shape[2])
        return SurfaceResult(logits, valid, prob, endpoint, pooled, entropy, expected, any_valid)
