"""The model configuration: one frozen dataclass for all five variants,
loaded from ``pipelines/variants/<variant>.<scale>.toml`` with
:func:`show3d_kit.config.load_config` (unknown keys rejected).

Fields that a variant does not use are ignored by it (e.g. the official
ResNet-50 ignores the decoder sizes). Units in names; ``input_size_px`` is
``(width, height)`` of the images the dataset hands the model.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from show3d_kit.config import in_range, load_config
from show3d_kit.constants import (
    OFFICIAL_BASELINE_DROPOUT,
    OFFICIAL_BASELINE_MLP,
    SELECTOR_WARMUP_STEPS,
    SOFT_TARGET_SIGMA_MM,
    SURF_LOSS_KL_WEIGHT,
)

#: Where the epipolar ray goes through (``epipolar_ray``): "view0_endpoint" (the paper: the
#: predicted camera-0 2D endpoint) or "coarse_endpoint" (the fused two-view endpoint projected
#: into camera 0; the kit's rule before issue 18).
EPIPOLAR_RAYS: tuple[str, ...] = ("view0_endpoint", "coarse_endpoint")

#: The ray of a config written before ``epipolar_ray`` existed (a checkpoint of the kit
#: before issue 18): :func:`with_legacy_defaults` gives it back, so the model predicts as trained.
LEGACY_EPIPOLAR_RAY = "coarse_endpoint"

#: What a selector warm-up may train (``selector_warmup_trains``): the modules of each.
WARMUP_TRAINS: dict[str, tuple[str, ...]] = {
    "selector": ("surface",),
    "selector_gate": ("surface", "gate"),
    "jssr_stage": ("epipolar", "surface", "gate"),
}

#: Strides a CNN encoder's feature map may be taken at (``feature_stride``).
FEATURE_STRIDES: tuple[int, ...] = (4, 8, 16, 32)


@dataclass(frozen=True)
class ModelConfig:
    #: timm architecture, built with pretrained=False (e.g. "vit_base_patch16_dinov3", "resnet50").
    backbone: str
    #: (width, height) of the model input, pixels.
    input_size_px: tuple[int, int] = field(metadata=in_range(ge=1))
    #: The variant this file is for ("" = any); build_model refuses a mismatch.
    variant: str = ""
    #: "finetune" (the default: the encoder trains) or "frozen": the model reads the encoder's
    #: cached maps from ``feature_store`` (show3d_kit/models/feature_cache.py).
    encoder: str = "finetune"
    #: Feature store written by ``show3d-kit features`` (needed by encoder = "frozen").
    feature_store: str | None = None
    #: Local backbone checkpoint (.safetensors / .pth / .pt) in timm's, torchvision's,
    #: Meta's DINOv3 or EfficientNet-PyTorch's layout; None: random initialisation.
    #: Every encoder tensor must load (see show3d_kit/models/encoders/weights.py).
    weights: str | None = None
    #: Load a weights file that leaves encoder tensors at their initial values
    #: (``--allow-partial-weights``); the load report still names them.
    allow_partial_weights: bool = False
    #: This config is meant to start from pretrained weights (the full scale): training
    #: refuses it without ``weights`` unless ``allow_random_init`` (``--allow-random-init``).
    require_weights: bool = False
    allow_random_init: bool = False
    #: CNN encoders: the stride (px) of the feature map used (the deepest stage at that
    #: stride; later layers are removed). None: the last stage (ResNet-50: 32). ViTs: the patch.
    feature_stride: int | None = None
    #: Recompute the encoder's blocks in the backward pass (less memory, same result).
    grad_checkpointing: bool = False
    #: timm create_model overrides for tiny CPU architectures (None: the architecture's own).
    backbone_embed_dim: int | None = field(default=None, metadata=in_range(ge=1))
    backbone_depth: int | None = field(default=None, metadata=in_range(ge=1))
    backbone_num_heads: int | None = field(default=None, metadata=in_range(ge=1))
    #: ViT patch size override (None: the architecture's 16); a smaller patch gives a
    #: tiny CPU input more tokens.
    backbone_patch_size: int | None = field(default=None, metadata=in_range(ge=1))
    #: Width of the tokens, decoder and heads.
    embed_dim: int = field(default=256, metadata=in_range(ge=4))
    decoder_layers: int = field(default=2, metadata=in_range(ge=1))
    decoder_heads: int = field(default=8, metadata=in_range(ge=1))
    #: Hand-aware temporal aggregation: summary queries per hand and layers.
    temporal_queries_per_hand: int = field(default=8, metadata=in_range(ge=1))
    temporal_layers: int = field(default=1, metadata=in_range(ge=1))
    #: Hidden width of the small MLPs (heads, depth, confidence, phi, gate).
    mlp_hidden: int = field(default=256, metadata=in_range(ge=1))
    dropout: float = field(default=0.0, metadata=in_range(ge=0.0, lt=1.0))
    #: Initial depth of the joints and endpoints in front of the cameras (m).
    depth_prior_m: float = field(default=0.4, metadata=in_range(gt=0.0))
    #: Epipolar candidates: depths z0 * exp(linspace(-r, r, 32)).
    epipolar_log_depth_half_range: float = field(default=0.5, metadata=in_range(gt=0.0))
    #: The pixel the camera-0 ray goes through (EPIPOLAR_RAYS; docs/models.md "Epipolar search").
    epipolar_ray: str = "view0_endpoint"
    #: The D4RT hook: add logits of the 32 ray depths, made from ``depth_prior_path`` at run time
    #: (show3d_kit/models/jssr/aux_logits.py), to the epipolar scores with a learned scale.
    #: Needs depth_prior_path.
    use_aux_candidate_logits: bool = False
    #: Depth-prior folder (show3d_kit/data/depth_prior.py; docs/models.md "Depth prior"): per
    #: frame and view a depth map with a reliability, made by any depth model; the datasets
    #: attach each sample's maps. Needs use_aux_candidate_logits.
    depth_prior_path: str | None = None
    #: Width σ of the agreement between a ray depth and the prior's depth, mm.
    prior_sigma_mm: float = field(default=10.0, metadata=in_range(gt=0.0))
    #: Width σ of the selection's soft target π (eq:soft-target), mm; the paper's 35.
    surface_sigma_mm: float = field(default=SOFT_TARGET_SIGMA_MM, metadata=in_range(gt=0.0))
    #: Weight of KL(π || P) in L_surf (eq:surface-loss); the paper's 0.02.
    surface_kl_weight: float = field(default=SURF_LOSS_KL_WEIGHT, metadata=in_range(ge=0.0))
    #: Optimizer steps at the start during which only the modules ``selector_warmup_trains``
    #: names train (everything else frozen: no update, no weight decay); the loss is the
    #: whole loss. The paper's 0 (full_jssr only; issue 23).
    selector_warmup_steps: int = field(default=SELECTOR_WARMUP_STEPS, metadata=in_range(ge=0))
    #: What trains during the warm-up (WARMUP_TRAINS): "selector" (the surface selection's
    #: φ, q and r), "selector_gate" (and the gate), "jssr_stage" (epipolar search, selection
    #: and gate: the staged schedule's second stage, the parent frozen).
    selector_warmup_trains: str = "selector"
    #: False: the ADE(f̂surf) term of L_surf sends no gradient to P (the term still trains the
    #: joints and the parent; P still learns from the main loss through f̂final and the gate
    #: unless ``selection_grad_from_output`` is False too). The paper's True.
    surface_ade_grad_to_selection: bool = True
    #: False: f̂final and the gate read the selection with its gradient stopped (P, the pooled
    #: candidate feature, the entropy and the expected score), so neither the main loss nor
    #: the gate's term trains φ, q, r; the candidates keep their gradient to the parent. The
    #: outputs are unchanged. With ``surface_ade_grad_to_selection`` False too, P learns from
    #: the KL alone. The paper's True.
    selection_grad_from_output: bool = True
    #: The official baseline's MLP and dropout (docs/format.md "Reference numbers").
    official_mlp: tuple[int, ...] = OFFICIAL_BASELINE_MLP
    official_dropout: float = field(
        default=OFFICIAL_BASELINE_DROPOUT, metadata=in_range(ge=0.0, lt=1.0)
    )
    #: The main loss terms (fields, joints, endpoints: mm) are divided by this before the
    #: weighted L_surf is added, the scale on which the paper's surface weights (0.02 / 0.05 /
    #: 0.05, its ADE "/100") are written: 100 mm = 1 (docs/training.md, "Loss scale").
    main_loss_scale_mm: float = field(default=100.0, metadata=in_range(gt=0.0))
    #: Loss weights (fields and joints in mm; see docs/models.md).
    joint_loss_weight: float = field(default=1.0, metadata=in_range(ge=0.0))
    aux_field_loss_weight: float = field(default=1.0, metadata=in_range(ge=0.0))
    endpoint_loss_weight: float = field(default=1.0, metadata=in_range(ge=0.0))
    view_endpoint_loss_weight: float = field(default=0.1, metadata=in_range(ge=0.0))
    surface_loss_weight: float = field(default=1.0, metadata=in_range(ge=0.0))

    def __post_init__(self) -> None:
        if len(self.input_size_px) != 2 or min(self.input_size_px) <= 0:
            raise ValueError(f"input_size_px must be (width, height) > 0, got {self.input_size_px}")
        from show3d_kit.models.variants import VARIANTS, unknown_variant

        if self.variant and self.variant not in VARIANTS:
            raise ValueError(unknown_variant(self.variant))
        if self.feature_stride is not None and self.feature_stride not in FEATURE_STRIDES:
            raise ValueError(
                f"feature_stride {self.feature_stride}: expected one of {', '.join(map(str, FEATURE_STRIDES))}"
            )
        if not self.main_loss_scale_mm > 0:  # also refuses NaN
            raise ValueError(f"main_loss_scale_mm must be positive, got {self.main_loss_scale_mm}")
        if self.selector_warmup_trains not in WARMUP_TRAINS:
            raise ValueError(
                f"selector_warmup_trains must be one of {', '.join(WARMUP_TRAINS)}, "
                f"got {self.selector_warmup_trains!r}"
            )
        if self.epipolar_ray not in EPIPOLAR_RAYS:
            raise ValueError(
                f"epipolar_ray must be one of {', '.join(EPIPOLAR_RAYS)}, got {self.epipolar_ray!r}"
            )
        if self.use_aux_candidate_logits and not self.depth_prior_path:
            raise ValueError(
                "use_aux_candidate_logits = true needs depth_prior_path (a depth-prior folder,"
                " docs/models.md 'Depth prior'); without one the term would be dropped"
            )
        if self.depth_prior_path and not self.use_aux_candidate_logits:
            raise ValueError("depth_prior_path needs use_aux_candidate_logits = true")
        if self.encoder not in ("finetune", "frozen"):
            raise ValueError(f"encoder must be 'finetune' or 'frozen', got {self.encoder!r}")
        if self.embed_dim % 4 or self.embed_dim % self.decoder_heads:
            raise ValueError(
                f"embed_dim {self.embed_dim} must be a multiple of 4 and of decoder_heads {self.decoder_heads}"
            )

    def backbone_overrides(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        if self.backbone_embed_dim is not None:
            out["embed_dim"] = self.backbone_embed_dim
        if self.backbone_depth is not None:
            out["depth"] = self.backbone_depth
        if self.backbone_num_heads is not None:
            out["num_heads"] = self.backbone_num_heads
        if self.backbone_patch_size is not None:
            out["patch_size"] = self.backbone_patch_size
        return out


def with_legacy_defaults(config: dict[str, Any]) -> dict[str, Any]:
    """A resolved model config (a checkpoint's) with the values of keys it predates: a config
    without ``epipolar_ray`` was trained with :data:`LEGACY_EPIPOLAR_RAY`; an unset
    ``aux_ray_logits`` (the removed side file) is dropped."""
    out = dict(config)
    out.setdefault("epipolar_ray", LEGACY_EPIPOLAR_RAY)
    if out.get("aux_ray_logits") is None:  # the side file of fixed logits, before issue 24
        out.pop("aux_ray_logits", None)
    return out


def load_model_config(path: str | Path, overrides: dict[str, Any] | None = None) -> ModelConfig:
    """Load a ``pipelines/variants/*.toml`` file (dotted ``overrides`` on top).

    A relative ``weights`` path is taken as given (relative to the working directory)."""
    return load_config(ModelConfig, path, overrides)
