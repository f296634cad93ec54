"""The temporal-stereo joint-query network: the four DINOv3 rows of Table 1.

Paper, "Network Overview" and Sec. 2.2-2.3; one class, with the stages each row
adds switched on by the variant:

- ``dino_direct``: the target stereo pair (window 1) through the shared encoder;
  42 joint queries decode the tokens of both views (each token carries its 2D
  position and a view embedding); heads give ``p̂`` and ``f̂dir``; the output field
  is ``f̂dir``.
- ``temporal7``: window 7; the six neighbouring pairs are summarised per hand
  (:mod:`show3d_kit.models.temporal`) and join the decoder's memory.
- ``twoview_endpoints``: adds :mod:`show3d_kit.models.twoview`; the coarse field
  ``1000 ê_coarse - p̂`` and the direct field are fused per joint by a learned
  convex weight ``w_c = sigmoid(MLP(joint representation))`` (``f = w_c f̂dir +
  (1 - w_c) f̂coarse``; the kit's design, the twin of the full model's direct-epipolar
  parent), so that the row keeps the direct prediction as a fallback.
- ``full_jssr``: adds the epipolar search and parent (``eq:epipolar``), the shared
  support (``eq:support``), the learned surface selection (``eq:pair-feature``,
  ``eq:surface-score``, ``eq:surface-endpoint``) and the gate (``eq:final``,
  ``eq:gate``); the output field is ``f̂final``.

Every field is in the camera-0 frame, mm; endpoints and candidates in metres.
"""

from __future__ import annotations

import torch
from torch import nn

from show3d_kit.constants import MM_PER_M
from show3d_kit.errors import KitError
from show3d_kit.geometry.camera import inverse_transform, project, transform_points
from show3d_kit.models.batch import StereoRig, check_inputs, check_targets
from show3d_kit.models.decoder import JointQueryDecoder
from show3d_kit.models.encoders.image_encoder import batch_maps, make_encoder
from show3d_kit.models.heads import JointFieldHeads, mlp
from show3d_kit.models.jssr.epipolar import EpipolarStage
from show3d_kit.models.jssr.gate import ResidualGate, gated_field
from show3d_kit.models.jssr.support import build_support
from show3d_kit.models.jssr.surface import (
    SurfaceSelector,
    normalised_coords,
    without_selection_grad,
)
from show3d_kit.models.losses import (
    SelectionTarget,
    ade_surface_field,
    masked_mean_l2,
    surface_loss,
)
from show3d_kit.models.model_config import WARMUP_TRAINS, ModelConfig
from show3d_kit.models.precision import float32_region
from show3d_kit.models.temporal import HandTemporalAggregator
from show3d_kit.models.tokens import TokenLayout
from show3d_kit.models.twoview import TwoViewEndpoints

#: Stages switched on by each variant: (window, two-view endpoints, geometric stage).
VARIANT_STAGES: dict[str, tuple[int, bool, bool]] = {
    "dino_direct": (1, False, False),
    "temporal7": (7, False, False),
    "twoview_endpoints": (7, True, False),
    "full_jssr": (7, True, True),
}

#: Scale of the per-view 2D endpoint loss: normalised image coordinates x 1000
#: (about millimetres at one metre), independent of the image size.
VIEW_ENDPOINT_SCALE: float = 1000.0


class StereoJointNet(nn.Module):
    def __init__(self, variant: str, config: ModelConfig):
        super().__init__()
        if variant not in VARIANT_STAGES:
            raise ValueError(f"StereoJointNet has no variant {variant!r}")
        self.variant = variant
        self.config = config
        self.window, use_twoview, use_geometry = VARIANT_STAGES[variant]
        #: The optimizer step being trained (set by the training loop); the selector
        #: warm-up (``selector_warmup_steps``, :meth:`frozen_at`) compares it with the config.
        self.training_step = 0
        self.input_size_px = tuple(config.input_size_px)
        D, hidden = config.embed_dim, config.mlp_hidden
        self.backbone, self.weights_report = make_encoder(config)
        self.layout = TokenLayout(self.backbone.out_channels, D, self.window)
        self.temporal = (
            HandTemporalAggregator(
                D,
                config.temporal_queries_per_hand,
                config.decoder_heads,
                config.temporal_layers,
                config.dropout,
            )
            if self.window > 1
            else None
        )
        self.decoder = JointQueryDecoder(
            D, config.decoder_heads, config.decoder_layers, config.dropout
        )
        self.heads = JointFieldHeads(D, hidden, config.depth_prior_m)
        self.twoview = TwoViewEndpoints(D, hidden, config.depth_prior_m) if use_twoview else None
        #: Per-joint convex weight of the direct and coarse fields (two-view row only).
        self.coarse_weight = mlp(D, hidden, 1) if use_twoview and not use_geometry else None
        if use_geometry:
            self.epipolar: EpipolarStage | None = EpipolarStage(
                D,
                hidden,
                config.epipolar_log_depth_half_range,
                use_aux_logits=config.use_aux_candidate_logits,
                prior_sigma_mm=config.prior_sigma_mm,
            )
            self.surface: SurfaceSelector | None = SurfaceSelector(D, hidden)
            self.gate: ResidualGate | None = ResidualGate(D, hidden)
        else:
            self.epipolar = self.surface = self.gate = None

    # -- parameter groups (two learning rates) --------------------------------
    def backbone_parameters(self) -> list[nn.Parameter]:
        return list(self.backbone.parameters())

    def head_parameters(self) -> list[nn.Parameter]:
        ids = {id(p) for p in self.backbone.parameters()}
        return [p for p in self.parameters() if id(p) not in ids]

    def frozen_at(self, step: int) -> list[nn.Parameter]:
        """The parameters that do not train at optimizer step ``step``: during the selector
        warm-up (``selector_warmup_steps``) all but those of the modules that
        ``selector_warmup_trains`` names (WARMUP_TRAINS); none after it, nor in other variants."""
        if self.surface is None or step >= self.config.selector_warmup_steps:
            return []
        modules = WARMUP_TRAINS[self.config.selector_warmup_trains]
        keep = {id(p) for name in modules for p in getattr(self, name).parameters()}
        return [p for p in self.parameters() if id(p) not in keep]

    # -- forward --------------------------------------------------------------
    def encode(self, images: torch.Tensor) -> torch.Tensor:
        """``(B, T, V, H, W)`` to projected maps ``(B, T, V, D, h, w)`` (one encoder pass)."""
        B, T, V, H, W = images.shape
        fmap = self.backbone(images.reshape(B * T * V, 1, H, W)).feature_map
        maps = self.layout.project(fmap)
        return maps.reshape(B, T, V, *maps.shape[1:])

    def forward(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        B, H, W = check_inputs(batch, self.window, self.variant, self.input_size_px)
        image_size = (W, H)
        K_px = batch["K_px"].float()
        T_cam0 = batch["T_cam0_from_cam_m"].float()
        fmaps = batch_maps(batch, self.backbone)  # images encoded, or cached features
        maps = self.layout.project(fmaps.flatten(0, 2)).unflatten(0, fmaps.shape[:3])
        t0 = self.window // 2
        current = maps[:, t0]  # (B, V, D, h, w)
        dev = maps.device
        memory = self.layout.tokens(maps[:, t0 : t0 + 1], torch.tensor([t0], device=dev))
        mask = None
        if self.temporal is not None:
            others = torch.tensor([t for t in range(self.window) if t != t0], device=dev)
            neighbours = self.layout.tokens(maps[:, others], others)
            summaries = self.temporal(neighbours)
            mask = self.temporal.memory_mask(memory.shape[1], dev)
            memory = torch.cat([memory, summaries], dim=1)
        rep = self.decoder(memory, mask)  # (B, 2, 21, D)
        with float32_region(dev):
            return self._geometric_stage(
                batch, rep.float(), current.float(), K_px, T_cam0, image_size
            )

    def _geometric_stage(
        self,
        batch: dict[str, torch.Tensor],
        rep: torch.Tensor,
        current: torch.Tensor,
        K_px: torch.Tensor,
        T_cam0: torch.Tensor,
        image_size: tuple[int, int],
    ) -> dict[str, torch.Tensor]:
        """Heads and everything after them, in float32 (:mod:`show3d_kit.models.precision`)."""
        out = self.heads(rep)
        joints, field_dir = out["joints_cam0_mm"], out["field_dir_cam0_mm"]
        out["field_cam0_mm"] = field_dir
        if self.twoview is None:
            return out

        tv = self.twoview(rep, current, K_px, T_cam0, image_size)
        out["endpoint_uv_px"] = tv.uv_px
        out["endpoint_view_weight"] = tv.view_weight
        out["endpoint_coarse_cam0_m"] = tv.endpoint_cam0_m
        field_coarse = MM_PER_M * tv.endpoint_cam0_m - joints
        out["field_coarse_cam0_mm"] = field_coarse
        if self.epipolar is None:
            assert self.coarse_weight is not None
            w = torch.sigmoid(self.coarse_weight(rep)[..., 0])[..., None]
            out["coarse_weight"] = w[..., 0]
            out["field_cam0_mm"] = w * field_dir + (1 - w) * field_coarse
            return out

        assert self.surface is not None and self.gate is not None
        prior = self._depth_prior(batch, image_size)
        view0 = self.config.epipolar_ray == "view0_endpoint"
        ray, field_ray, w, field_par = self.epipolar(
            rep,
            tv.endpoint_cam0_m,
            joints,
            field_dir,
            current,
            StereoRig(K_px, T_cam0, image_size),
            ray_uv0_px=tv.uv_px[..., 0, :] if view0 else None,
            depth_prior=prior,
        )
        out["ray_prob"] = ray.prob
        out["ray_valid"] = ray.valid
        out["field_ray_cam0_mm"] = field_ray
        out["parent_weight"] = w
        out["field_par_cam0_mm"] = field_par
        parent_m = (joints + field_par) / MM_PER_M
        support = build_support(parent_m)
        surf = self.surface(rep, support, current, K_px, T_cam0, image_size)
        field_surf = MM_PER_M * surf.endpoint_cam0_m - joints
        # What f̂final and the gate read: the selection, or its values alone.
        read, field_read = surf, field_surf
        if not self.config.selection_grad_from_output:
            read = without_selection_grad(surf, support.candidates_cam0_m)
            field_read = MM_PER_M * read.endpoint_cam0_m - joints
        gamma = self.gate(rep, read.pooled, read.entropy, read.expected_score, read.any_valid)
        out["support_cam0_m"] = support.candidates_cam0_m
        out["support_valid"] = surf.valid
        out["surface_logits"] = surf.logits
        out["surface_prob"] = surf.prob
        out["field_surf_cam0_mm"] = field_surf
        out["gamma"] = gamma
        out["field_cam0_mm"] = gated_field(field_par, field_read, gamma)
        return out

    def _depth_prior(
        self, batch: dict[str, torch.Tensor], image_size: tuple[int, int]
    ) -> torch.Tensor | None:
        """``batch["depth_prior_maps"] (B, 2, 2, H, W)`` as float32 when the model uses it (the
        D4RT hook, :mod:`show3d_kit.models.jssr.aux_logits`); a model built to use it refuses
        a batch without it (the term is never dropped silently)."""
        if not self.config.use_aux_candidate_logits:
            return None
        prior = batch.get("depth_prior_maps")
        W, H = image_size
        if prior is None:
            raise KitError(
                "batch has no 'depth_prior_maps' (use_aux_candidate_logits = true: the datasets"
                " attach the model config's depth_prior_path)",
                where=f"model {self.variant}",
            )
        if prior.ndim != 5 or tuple(prior.shape[1:]) != (2, 2, H, W):
            raise KitError(
                f"depth_prior_maps must be (B, 2, 2, {H}, {W}), got {tuple(prior.shape)}",
                where=f"model {self.variant}",
            )
        return prior.float()

    # -- loss -----------------------------------------------------------------
    def loss(
        self, batch: dict[str, torch.Tensor], outputs: dict[str, torch.Tensor]
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Masked field loss of the output + joints + the variant's extra terms (all returned)."""
        check_targets(batch, self.variant)
        with float32_region(outputs["field_cam0_mm"].device):
            return self._loss(batch, outputs)

    def _loss(
        self, batch: dict[str, torch.Tensor], outputs: dict[str, torch.Tensor]
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        cfg = self.config
        f_gt, has_t = batch["field_cam0_mm"].float(), batch["has_target"].bool()
        p_gt, has_j = batch["joints_cam0_mm"].float(), batch["has_joints"].bool()
        parts: dict[str, torch.Tensor] = {}
        parts["field_mm"] = masked_mean_l2(outputs["field_cam0_mm"], f_gt, has_t)
        parts["joints_mm"] = masked_mean_l2(outputs["joints_cam0_mm"], p_gt, has_j)
        total = parts["field_mm"] + cfg.joint_loss_weight * parts["joints_mm"]
        if self.twoview is not None:
            parts["field_dir_mm"] = masked_mean_l2(outputs["field_dir_cam0_mm"], f_gt, has_t)
            both = has_t & has_j
            e_gt_m = (p_gt + f_gt) / MM_PER_M  # camera 0
            parts["endpoint_mm"] = masked_mean_l2(
                MM_PER_M * outputs["endpoint_coarse_cam0_m"], MM_PER_M * e_gt_m, both
            )
            parts["view_endpoint"] = self._view_endpoint_loss(
                batch, outputs["endpoint_uv_px"], e_gt_m, both
            )
            total = (
                total
                + cfg.aux_field_loss_weight * parts["field_dir_mm"]
                + cfg.endpoint_loss_weight * parts["endpoint_mm"]
                + cfg.view_endpoint_loss_weight * parts["view_endpoint"]
            )
        if self.epipolar is not None:
            parts["field_par_mm"] = masked_mean_l2(outputs["field_par_cam0_mm"], f_gt, has_t)
            parts["field_coarse_mm"] = masked_mean_l2(outputs["field_coarse_cam0_mm"], f_gt, has_t)
            surf = surface_loss(
                candidates_cam0_m=outputs["support_cam0_m"],
                candidate_valid=outputs["support_valid"],
                logits=outputs["surface_logits"],
                joints_pred_cam0_mm=outputs["joints_cam0_mm"],
                field_gt_cam0_mm=f_gt,
                field_par_mm=outputs["field_par_cam0_mm"],
                field_surf_mm=ade_surface_field(
                    outputs["field_surf_cam0_mm"],
                    outputs["surface_prob"],
                    outputs["support_cam0_m"],
                    outputs["support_valid"],
                    outputs["joints_cam0_mm"],
                    cfg.surface_ade_grad_to_selection,
                ),
                gamma=outputs["gamma"],
                has_target=has_t,
                target=SelectionTarget(cfg.surface_sigma_mm, cfg.surface_kl_weight),
            )
            parts.update(surf)
            total = total + cfg.aux_field_loss_weight * (
                parts["field_par_mm"] + parts["field_coarse_mm"]
            )
            parts["main"] = total / cfg.main_loss_scale_mm
            total = parts["main"] + cfg.surface_loss_weight * surf["surf"]
        else:
            parts["main"] = total = total / cfg.main_loss_scale_mm
        parts["total"] = total
        return total, parts

    @staticmethod
    def _view_endpoint_loss(
        batch: dict[str, torch.Tensor],
        uv_px: torch.Tensor,
        e_gt_cam0_m: torch.Tensor,
        mask: torch.Tensor,
    ) -> torch.Tensor:
        """Mean distance of each view's soft 2D endpoint to the projected true endpoint,
        in normalised image coordinates x :data:`VIEW_ENDPOINT_SCALE`; hands in ``mask``,
        views where the true endpoint is in front of the camera."""
        K_px = batch["K_px"].float()
        T_cam_from_cam0 = inverse_transform(batch["T_cam0_from_cam_m"].float())  # (B, V, 4, 4)
        pts = transform_points(
            T_cam_from_cam0[:, None, None], e_gt_cam0_m[..., None, :]
        )  # (B, H, J, V, 3)
        px, z = project(K_px[:, None, None], pts)
        ok = (z > 1e-3) & mask[..., None, None]
        err = normalised_coords(uv_px, K_px[:, None, None]) - normalised_coords(
            torch.where(ok[..., None], px, torch.zeros_like(px)), K_px[:, None, None]
        )
        dist = torch.sqrt((err**2).sum(-1) + 1e-12) * VIEW_ENDPOINT_SCALE
        w = ok.to(dist.dtype)
        return (dist * w).sum() / w.sum().clamp(min=1.0)
