"""Losses: the masked joint/field losses of every variant and the surface
objective of the supplement (``eq:soft-target``, ``eq:gate-target``,
``eq:surface-loss``).

Units as the paper: candidates and endpoints in metres (camera 0), fields and
joints in millimetres. Hands without a target (``has_target`` False) contribute
nothing to field terms; joints are supervised where ``has_joints``; endpoint
terms need both.

Detached (targets, no gradient): the soft target ``π`` and the gate target ``α``
(both built from the current predictions but treated as constants, as targets
are). Gradients of ``L_surf`` reach the selection logits (KL), the selection and
the joints (the ADE of ``f̂surf = 1000 ê_surf - p̂``) and the gate (Smooth-L1).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from show3d_kit.constants import (
    GATE_TARGET_EPS,
    MM_PER_M,
    SOFT_TARGET_SIGMA_MM,
    SURF_LOSS_ADE_SCALE_MM,
    SURF_LOSS_ADE_WEIGHT,
    SURF_LOSS_GATE_WEIGHT,
    SURF_LOSS_KL_WEIGHT,
)
from show3d_kit.models.jssr.surface import surface_endpoint
from show3d_kit.models.sampling import masked_log_softmax, masked_softmax


def _masked_mean(per_hand: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean of ``per_hand (B, H)`` over ``mask``; a zero that keeps the graph when empty."""
    m = mask.to(per_hand.dtype)
    safe = torch.where(mask, per_hand, torch.zeros_like(per_hand))
    return (safe * m).sum() / m.sum().clamp(min=1.0)


def masked_mean_l2(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean joint L2 ``(B, H, J, 3)`` over joints, then over hands where ``mask (B, H)``.

    For fields in mm this is the masked ADE (the official baseline's loss)."""
    diff = torch.where(mask[..., None, None], pred - target, torch.zeros_like(pred))
    per_hand = torch.sqrt((diff**2).sum(-1) + 1e-12).mean(-1)
    return _masked_mean(per_hand, mask)


def soft_target(
    candidates_cam0_m: torch.Tensor,
    joints_pred_cam0_mm: torch.Tensor,
    field_gt_cam0_mm: torch.Tensor,
    valid: torch.Tensor,
    sigma_mm: float = SOFT_TARGET_SIGMA_MM,
) -> torch.Tensor:
    """``eq:soft-target``: ``π (B, H, J, N) ∝ exp(-||f^(k) - f^gt||² / 2σ²)``, ``f^(k) = 1000 c_k - p̂``.

    ``candidates (B, H, N, 3)`` m; ``valid (B, H, N)``. Detached; zero on invalid
    candidates (and everywhere for a hand with none)."""
    with torch.no_grad():
        B, H, N, _ = candidates_cam0_m.shape
        J = joints_pred_cam0_mm.shape[2]
        cand_mm = torch.where(
            valid[..., None], MM_PER_M * candidates_cam0_m, torch.zeros_like(candidates_cam0_m)
        )
        goal_mm = joints_pred_cam0_mm + field_gt_cam0_mm  # f^(k) - f^gt = 1000 c_k - (p̂ + f^gt)
        d2 = (
            torch.cdist(
                goal_mm.reshape(B * H, J, 3).double(), cand_mm.reshape(B * H, N, 3).double()
            )
            ** 2
        )
        logits = (-d2 / (2.0 * sigma_mm**2)).reshape(B, H, J, N).to(candidates_cam0_m.dtype)
        return masked_softmax(logits, valid[:, :, None, :])


def kl_to_selection(pi: torch.Tensor, logits: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """``D_KL(π || P)`` per joint ``(B, H, J)``; ``P = masked softmax(logits)``."""
    v = valid[:, :, None, :].expand_as(logits)
    logp = masked_log_softmax(logits, v)
    pos = v & (pi > 0)
    logpi = torch.log(torch.where(pos, pi, torch.ones_like(pi)))
    return torch.where(pos, pi * (logpi - logp), torch.zeros_like(pi)).sum(-1)


def ade_surface_field(
    field_surf_mm: torch.Tensor,
    prob: torch.Tensor,
    candidates_cam0_m: torch.Tensor,
    valid: torch.Tensor,
    joints_pred_cam0_mm: torch.Tensor,
    grad_to_selection: bool = True,
) -> torch.Tensor:
    """The f̂surf that L_surf's ADE term reads: ``field_surf_mm`` itself (the paper's), or, with
    ``grad_to_selection`` False (model config ``surface_ade_grad_to_selection``), the same value
    ``1000 (sg(P) c) - p̂`` with P's gradient stopped: this term then trains P not at all
    (the main loss still does, through f̂final, unless ``selection_grad_from_output`` is off)."""
    if grad_to_selection:
        return field_surf_mm
    endpoint_m = surface_endpoint(prob.detach(), valid, candidates_cam0_m)
    return MM_PER_M * endpoint_m - joints_pred_cam0_mm


def gate_target(
    field_gt_mm: torch.Tensor,
    field_par_mm: torch.Tensor,
    field_surf_mm: torch.Tensor,
    eps: float = GATE_TARGET_EPS,
) -> torch.Tensor:
    """``eq:gate-target``: ``α = clip_[0,1]((f^gt - f̂par)ᵀ d / (||d||² + ε))``, ``d = f̂surf - f̂par``; detached."""
    with torch.no_grad():
        d = field_surf_mm - field_par_mm
        num = ((field_gt_mm - field_par_mm) * d).sum(-1)
        return (num / ((d * d).sum(-1) + eps)).clamp(0.0, 1.0)


@dataclass(frozen=True)
class SelectionTarget:
    """The selection's training target of ``eq:soft-target`` and its weights: π's width
    ``sigma_mm`` and ``kl_weight`` (model config ``surface_sigma_mm``, ``surface_kl_weight``;
    the paper's 35 mm and 0.02 by default)."""

    sigma_mm: float = SOFT_TARGET_SIGMA_MM
    kl_weight: float = SURF_LOSS_KL_WEIGHT


def surface_loss(
    *,
    candidates_cam0_m: torch.Tensor,
    candidate_valid: torch.Tensor,
    logits: torch.Tensor,
    joints_pred_cam0_mm: torch.Tensor,
    field_gt_cam0_mm: torch.Tensor,
    field_par_mm: torch.Tensor,
    field_surf_mm: torch.Tensor,
    gamma: torch.Tensor,
    has_target: torch.Tensor,
    target: SelectionTarget = SelectionTarget(),
) -> dict[str, torch.Tensor]:
    """``eq:surface-loss``: ``0.02 KL(π||P) + 0.05 ADE(f̂surf, f^gt)/100 + 0.05 SmoothL1(γ, α)``.

    ``target`` holds π's width and the KL's weight (:class:`SelectionTarget`). Averaged over hands with a
    target and at least one valid candidate. Returns the weighted total ``surf`` and its
    raw parts. ``field_surf_mm`` is the field the ADE term reads (:func:`ade_surface_field`)."""
    mask = has_target & candidate_valid.any(-1)
    pi = soft_target(
        candidates_cam0_m, joints_pred_cam0_mm, field_gt_cam0_mm, candidate_valid, target.sigma_mm
    )
    kl = _masked_mean(kl_to_selection(pi, logits, candidate_valid).mean(-1), mask)
    ade = masked_mean_l2(field_surf_mm, field_gt_cam0_mm, mask)
    alpha = gate_target(field_gt_cam0_mm, field_par_mm, field_surf_mm)
    gate = _masked_mean(F.smooth_l1_loss(gamma, alpha, reduction="none").mean(-1), mask)
    total = (
        target.kl_weight * kl
        + SURF_LOSS_ADE_WEIGHT * ade / SURF_LOSS_ADE_SCALE_MM
        + SURF_LOSS_GATE_WEIGHT * gate
    )
    return {"surf": total, "surf_kl": kl, "surf_ade_mm": ade, "surf_gate": gate}
