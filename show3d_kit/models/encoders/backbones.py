"""The shared, trainable image encoder (paper, "Network Overview": a DINOv3 encoder
processes both views; the official baseline's ResNet-50).

Built with ``timm.create_model(name, pretrained=False)``: never a download. Weights
come only from a local file (:mod:`show3d_kit.models.encoders.weights`); without one the
encoder is randomly initialised (:func:`show3d_kit.models.encoders.image_encoder.build_image_encoder`
builds an encoder and loads its file). Input is grayscale in [0, 1], repeated to three
channels and ImageNet-normalised. Output: a dense feature map ``(N, C, h, w)``
(ViT patch tokens reshaped to the patch grid; a CNN's last stage, or its deepest
stage at ``feature_stride``) and the
tokens ``(N, L, C)`` (ViT: prefix tokens first, then patches; CNN: flattened map).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import timm
import torch
from torch import nn

from show3d_kit.constants import IMAGENET_MEAN, IMAGENET_STD
from show3d_kit.errors import KitError

if TYPE_CHECKING:
    from show3d_kit.models.model_config import ModelConfig

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class BackboneOutput:
    feature_map: torch.Tensor  # (N, C, h, w)
    tokens: torch.Tensor  # (N, L, C)
    num_prefix_tokens: int


def is_vit(name: str) -> bool:
    return name.startswith("vit_") or "dinov3" in name


class Backbone(nn.Module):
    """A timm encoder with grayscale input and a dense output.

    ``overrides`` are passed to ``timm.create_model`` (e.g. ``embed_dim``, ``depth``,
    ``num_heads`` for tiny CPU-sized DINOv3 architectures). ``feature_stride_px``
    (CNNs only; None: the last stage) picks the deepest stage at that stride and
    removes the layers after it, so that every encoder tensor is used.
    ``grad_checkpointing`` recomputes the encoder's blocks in the backward pass
    (timm's ``set_grad_checkpointing``): less activation memory, same numbers.
    """

    def __init__(
        self,
        name: str,
        input_size_px: tuple[int, int],
        overrides: dict[str, Any] | None = None,
        *,
        feature_stride_px: int | None = None,
        grad_checkpointing: bool = False,
    ):
        super().__init__()
        self.name = name
        self.vit = is_vit(name)
        self.net = _create(name, input_size_px, self.vit, dict(overrides or {}))
        #: The architecture's tensor names before any pruning (weights of pruned layers are ignored).
        self.unpruned_keys: tuple[str, ...] = tuple(self.net.state_dict())
        self.feature_index: int | None = None
        if self.vit:
            ps = self.net.patch_embed.patch_size
            self.stride_px: int = int(ps[0] if isinstance(ps, (tuple, list)) else ps)
            self.num_prefix_tokens: int = int(getattr(self.net, "num_prefix_tokens", 1))
            self.out_channels: int = int(self.net.num_features)
            if feature_stride_px not in (None, self.stride_px):
                raise KitError(
                    f"feature_stride {feature_stride_px} of {name}: a ViT's features are at its patch size {self.stride_px}"
                )
        else:
            self.num_prefix_tokens = 0
            self.stride_px, self.out_channels = self._choose_stage(feature_stride_px)
        if grad_checkpointing:
            self.net.set_grad_checkpointing(True)
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    def _choose_stage(self, stride_px: int | None) -> tuple[int, int]:
        info = list(self.net.feature_info)
        if stride_px is None:
            return int(info[-1]["reduction"]), int(self.net.num_features)
        at = [i for i, f in enumerate(info) if int(f["reduction"]) == stride_px]
        if not at:
            strides = sorted({int(f["reduction"]) for f in info})
            raise KitError(
                f"feature_stride {stride_px} of {self.name}: its stages have strides {strides}"
            )
        self.feature_index = at[-1]
        self.net.prune_intermediate_layers(indices=[at[-1]], prune_head=True)
        return stride_px, int(info[at[-1]]["num_chs"])

    def forward(self, gray: torch.Tensor) -> BackboneOutput:
        """``gray`` is ``(N, 1, H, W)`` or ``(N, H, W)`` in [0, 1]."""
        if gray.ndim == 3:
            gray = gray[:, None]
        N, _, H, W = gray.shape
        if self.vit and (H % self.stride_px or W % self.stride_px):
            raise KitError(
                f"image size {W}x{H} is not a multiple of the patch size {self.stride_px} of {self.name}"
            )
        x = (gray.expand(N, 3, H, W) - self.mean) / self.std
        if self.vit:
            tokens = self.net.forward_features(x)
            h, w = H // self.stride_px, W // self.stride_px
            patches = tokens[:, self.num_prefix_tokens :]
            fmap = patches.transpose(1, 2).reshape(N, -1, h, w)
            return BackboneOutput(fmap, tokens, self.num_prefix_tokens)
        if self.feature_index is None:
            fmap = self.net.forward_features(x)
        else:
            fmap = self.net.forward_intermediates(
                x, indices=[self.feature_index], intermediates_only=True
            )[-1]
        return BackboneOutput(fmap, fmap.flatten(2).transpose(1, 2), 0)


def _create(
    name: str, input_size_px: tuple[int, int], vit: bool, kwargs: dict[str, Any]
) -> nn.Module:
    width_px, height_px = input_size_px
    try:
        if vit:
            return timm.create_model(
                name,
                pretrained=False,
                num_classes=0,
                dynamic_img_size=True,
                img_size=(height_px, width_px),
                **kwargs,
            )
        return timm.create_model(name, pretrained=False, num_classes=0, global_pool="", **kwargs)
    except (RuntimeError, TypeError, ValueError) as err:
        raise KitError(f"cannot build backbone {name!r} with {kwargs}: {err}") from None


def encoder_of(config: ModelConfig) -> Backbone:
    """The encoder a model config describes, randomly initialised (its ``weights`` not read)."""
    return Backbone(
        config.backbone,
        tuple(config.input_size_px),
        config.backbone_overrides(),
        feature_stride_px=config.feature_stride,
        grad_checkpointing=config.grad_checkpointing,
    )
