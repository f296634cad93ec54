"""The official ResNet-50 baseline (docs/format.md "Reference numbers";
Table 1 row "Official ResNet-50").

headset0 only (view 0 of the target frame), the whole frame resized to 224x224
by the dataset, grayscale repeated to 3 channels and ImageNet-normalised
(:class:`~show3d_kit.models.encoders.backbones.Backbone`); global-average-pooled ResNet-50
features, an MLP (512, 512, ReLU, dropout 0.5) and a linear layer regressing
(2, 21, 3) in the camera-0 frame, in units of 100 mm (a fixed output scale).
Loss: the masked mean joint L2 of the field, in mm, divided by ``main_loss_scale_mm``.
"""

from __future__ import annotations

import torch
from torch import nn

from show3d_kit.constants import NUM_JOINTS
from show3d_kit.models.batch import check_inputs, check_targets, images_to_float
from show3d_kit.models.encoders.image_encoder import FrozenEncoder, make_encoder
from show3d_kit.models.heads import OUTPUT_SCALE_MM
from show3d_kit.models.losses import masked_mean_l2
from show3d_kit.models.model_config import ModelConfig
from show3d_kit.models.precision import float32_region


class OfficialResNet(nn.Module):
    window = 1

    def __init__(self, config: ModelConfig, variant: str = "official_resnet50"):
        super().__init__()
        self.variant = variant
        self.config = config
        self.input_size_px = tuple(config.input_size_px)
        self.backbone, self.weights_report = make_encoder(config)
        layers: list[nn.Module] = []
        d = self.backbone.out_channels
        for width in config.official_mlp:
            layers += [
                nn.Linear(d, width),
                nn.ReLU(inplace=True),
                nn.Dropout(config.official_dropout),
            ]
            d = width
        layers.append(nn.Linear(d, 2 * NUM_JOINTS * 3))
        self.mlp = nn.Sequential(*layers)

    def backbone_parameters(self) -> list[nn.Parameter]:
        return list(self.backbone.parameters())

    def head_parameters(self) -> list[nn.Parameter]:
        return list(self.mlp.parameters())

    def forward(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        B, _, _ = check_inputs(batch, self.window, self.variant, self.input_size_px)
        if isinstance(self.backbone, FrozenEncoder):  # cached maps of view 0
            fmap = self.backbone(batch["features"][:, self.window // 2, 0].float()).feature_map
        else:
            view0 = images_to_float(batch["images"][:, self.window // 2, 0])  # (B, H, W)
            fmap = self.backbone(view0[:, None]).feature_map
        pooled = fmap.mean(dim=(2, 3))
        with float32_region(pooled.device):  # mm outputs in float32 under bf16 autocast
            field = self.mlp(pooled.float()).reshape(B, 2, NUM_JOINTS, 3) * OUTPUT_SCALE_MM
        return {"field_cam0_mm": field}

    def loss(
        self, batch: dict[str, torch.Tensor], outputs: dict[str, torch.Tensor]
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        check_targets(batch, self.variant)
        with float32_region(outputs["field_cam0_mm"].device):
            field = masked_mean_l2(
                outputs["field_cam0_mm"].float(),
                batch["field_cam0_mm"].float(),
                batch["has_target"].bool(),
            )
        total = field / self.config.main_loss_scale_mm
        return total, {"field_mm": field, "main": total, "total": total}
