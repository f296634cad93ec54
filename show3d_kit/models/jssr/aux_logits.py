"""The D4RT hook: auxiliary logits of the 32 ray depths from a depth prior.

The paper adds "a reliability-weighted D4RT descriptor" logit to the epipolar scores,
one per ray depth, which "only reorders these fixed candidates". The kit computes no D4RT
descriptor; it reads a *depth prior* that any depth or 4D model can write
(:mod:`show3d_kit.data.depth_prior`: per frame and view, a depth map, mm along the
camera's z, with a per-pixel reliability in [0, 1]) and turns it into the 32 logits here,
at run time, from the candidates the search actually looks at.

The batch carries ``depth_prior_maps (B, V=2, 2, H, W)`` at the model's input size (channel 0
the depth in mm, 0 where none; channel 1 the reliability), the views and pixels those of
``images`` (so paired flipping mirrors it with them, :mod:`show3d_kit.datasets.flip`).
For candidate ``c_jk`` and view ``v``:

- ``z_vjk``: the candidate's depth in camera ``v`` (mm); the prior is sampled at its
  projection, bilinearly over the pixels that have a value (``d̂ = sum w r d / sum w r``,
  ``r̂ = sum w r``; a pixel without a value or off the image weighs 0);
- the prior as an inlier-outlier likelihood against a flat one over the ray's depth span
  in that camera ``L_vj = max_k z_vjk - min_k z_vjk``: with probability ``r̂`` the candidate's depth is
  ``N(d̂, σ²)`` (``σ = prior_sigma_mm``), otherwise uniform on the span, so

      a_vjk = log(1 - r̂ + r̂ ρ exp(-(z_vjk - d̂)² / (2 σ²))),   ρ = max(1, L_vj / (sqrt(2π) σ)),

  floored at ``log 1e-4``; ``a = 0`` where the prior has no value (``r̂ = 0``): no term;
- ``aux_jk = sum_v a_vjk``, added to ``s_jk`` times the learned scale (initialised to 1).

The log likelihood ratio is bounded below by ``log(1 - r̂)``: a prior that is wrong at a
pixel it calls unreliable cannot veto a candidate.
"""

from __future__ import annotations

import math

import torch

from show3d_kit.constants import MM_PER_M
from show3d_kit.models.sampling import project_to_views, sample_at_pixels

#: The floor of a view's term (a reliability of 1 that disagrees).
PRIOR_LOGIT_FLOOR = math.log(1e-4)
#: Channels of ``batch["depth_prior_maps"]``.
PRIOR_DEPTH, PRIOR_RELIABILITY = 0, 1


def sample_prior(
    prior: torch.Tensor,
    points_cam0_m: torch.Tensor,
    K_px: torch.Tensor,
    T_cam0_from_cam_m: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The prior at the projections of ``points_cam0_m (B, P, 3)``: its depth ``d̂ (B, V, P)``
    (mm), reliability ``r̂ (B, V, P)`` and the points' own depths ``z (B, V, P)`` (mm).
    ``prior (B, V, 2, H, W)``, the intrinsics for that ``(W, H)``."""
    B, V, _, H, W = prior.shape
    pixels, z_m, valid = project_to_views(points_cam0_m, K_px, T_cam0_from_cam_m, (W, H))
    depth = torch.nan_to_num(prior[:, :, PRIOR_DEPTH].float(), nan=0.0, posinf=0.0, neginf=0.0)
    rel = torch.nan_to_num(prior[:, :, PRIOR_RELIABILITY].float(), nan=0.0).clamp(0.0, 1.0)
    rel = torch.where(depth > 0, rel, torch.zeros_like(rel))
    maps = torch.stack([depth * rel, rel], dim=2).reshape(B * V, 2, H, W)
    P = points_cam0_m.shape[1]
    s = sample_at_pixels(maps, pixels.reshape(B * V, P, 2), (W, H)).reshape(B, V, P, 2)
    r_hat = torch.where(valid, s[..., 1], torch.zeros_like(s[..., 1]))
    d_hat = s[..., 0] / r_hat.clamp(min=1e-6)
    r_hat = torch.where(r_hat > 1e-6, r_hat, torch.zeros_like(r_hat)).clamp(max=1.0)
    return d_hat, r_hat, MM_PER_M * z_m


def prior_ray_logits(
    candidates_cam0_m: torch.Tensor,
    prior: torch.Tensor,
    K_px: torch.Tensor,
    T_cam0_from_cam_m: torch.Tensor,
    sigma_mm: float,
) -> torch.Tensor:
    """``aux (B, H, J, K)`` of the ray candidates ``(B, H, J, K, 3)`` (module docstring)."""
    B, Hh, J, K, _ = candidates_cam0_m.shape
    pts = candidates_cam0_m.detach().reshape(B, -1, 3)
    d_hat, r_hat, z = sample_prior(prior, pts, K_px, T_cam0_from_cam_m)
    V = z.shape[1]
    zk = z.reshape(B, V, Hh * J, K)  # each view's own depths of a ray's candidates, mm
    span_mm = zk.amax(-1, keepdim=True) - zk.amin(-1, keepdim=True)
    rho = (span_mm / (math.sqrt(2.0 * math.pi) * sigma_mm)).clamp(min=1.0)
    rho = rho.expand(B, V, Hh * J, K).reshape(r_hat.shape)
    agree = torch.exp(-0.5 * ((z - d_hat) / sigma_mm) ** 2)
    like = 1.0 - r_hat + r_hat * rho * agree
    term = torch.log(like.clamp(min=1e-30)).clamp(min=PRIOR_LOGIT_FLOOR)
    term = torch.where((r_hat > 0) & torch.isfinite(term), term, torch.zeros_like(term))
    return term.sum(dim=1).reshape(B, Hh, J, K)
