"""The image encoder of a model: trainable, or frozen on cached maps (a feature store).

``encoder = "finetune"`` (the default): :func:`build_image_encoder` builds the config's
backbone (:mod:`show3d_kit.models.encoders.backbones`) and loads its weights file, if any
(:mod:`show3d_kit.models.encoders.weights`). ``encoder = "frozen"``: the model has no image
encoder but a :class:`FrozenEncoder`, and the dataset hands it ``features (B, T, 2, C,
h, w)`` from the feature store named by ``feature_store`` instead of ``images``
(the store and the stage that writes it: :mod:`show3d_kit.features`).

The *encoder identity* (:func:`encoder_identity`) is what makes two feature maps
comparable: the backbone name, its create-model overrides, the sha256 of its weights
file (``None``: random initialisation), the input size, the feature stride and the
channels. A feature store records the identity of the encoder that made it, and a
store made by another encoder is refused when it is opened
(:class:`show3d_kit.features.store.FeatureStore`). This module reads no store: a
frozen model knows its store only by name.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from show3d_kit.errors import KitError
from show3d_kit.models.batch import images_to_float
from show3d_kit.models.encoders.backbones import Backbone, BackboneOutput, encoder_of
from show3d_kit.models.encoders.weights import (
    LoadReport,
    load_encoder_weights,
    resolve_weights_path,
)

#: ``encoder`` values of a model config.
ENCODER_MODES: tuple[str, ...] = ("finetune", "frozen")


def weights_sha256(spec: str | None) -> str | None:
    """sha256 of a weights file (a path or ``package:...``, :func:`resolve_weights_path`)."""
    if spec is None:
        return None
    from show3d_kit.provenance import file_sha256

    path = resolve_weights_path(spec)
    if not path.is_file():
        raise KitError("backbone weights file not found", path=path)
    return file_sha256(path)


def build_image_encoder(config: Any) -> tuple[Backbone, LoadReport | None]:
    """The config's trainable encoder with its weights file loaded (all tensors, or a
    KitError), and the load report (``None``: no weights file, random initialisation)."""
    backbone = encoder_of(config)
    report = None
    if config.weights:
        report = load_encoder_weights(
            backbone, config.weights, allow_partial=config.allow_partial_weights
        )
    return backbone, report


def encoder_identity(config: Any, backbone: Backbone | None = None) -> dict[str, Any]:
    """The identity (module docstring) of a model config's encoder; builds it when not given."""
    if backbone is None:
        with torch.device("meta"):
            backbone = encoder_of(config)
    return {
        "backbone": config.backbone,
        "overrides": dict(sorted(config.backbone_overrides().items())),
        "weights_sha256": weights_sha256(config.weights),
        "input_size_px": [int(v) for v in config.input_size_px],
        "feature_stride_px": int(backbone.stride_px),
        "channels": int(backbone.out_channels),
    }


class FrozenEncoder(nn.Module):
    """Stands in for the image encoder of a frozen-encoder model: no parameters, the
    config's encoder's channels and stride, and a ``forward`` that passes cached maps
    through. ``feature_store`` (the folder) and ``identity`` tell the dataset which store
    to open and what encoder it must have been made by."""

    def __init__(self, config: Any):
        super().__init__()
        if not config.feature_store:
            raise KitError(
                'encoder = "frozen" needs feature_store = <folder written by `show3d-kit features`> '
                "in the model config"
            )
        self.feature_store = str(config.feature_store)
        self.identity = encoder_identity(config)
        self.name = config.backbone
        self.out_channels = int(self.identity["channels"])
        self.stride_px = int(self.identity["feature_stride_px"])

    def forward(self, features: torch.Tensor) -> BackboneOutput:
        """``(N, C, h, w)`` cached maps, returned as the encoder's output."""
        if features.ndim != 4 or features.shape[1] != self.out_channels:
            raise KitError(
                f"cached features must be (N, {self.out_channels}, h, w), got {tuple(features.shape)}"
            )
        return BackboneOutput(features, features.flatten(2).transpose(1, 2), 0)


def make_encoder(config: Any) -> tuple[nn.Module, LoadReport | None]:
    """The model's encoder: trainable (``encoder = "finetune"``) or :class:`FrozenEncoder`."""
    mode = getattr(config, "encoder", "finetune")
    if mode not in ENCODER_MODES:
        raise KitError(f"encoder = {mode!r}: expected one of {', '.join(ENCODER_MODES)}")
    if mode == "frozen":
        return FrozenEncoder(config), None
    return build_image_encoder(config)


def batch_maps(batch: dict[str, torch.Tensor], encoder: nn.Module) -> torch.Tensor:
    """Encoder maps ``(B, T, V, C, h, w)`` of a batch: cached ``features`` or ``images`` encoded."""
    if isinstance(encoder, FrozenEncoder):
        if "features" not in batch:
            raise KitError(
                'a frozen-encoder model needs batch["features"] (a dataset over a feature store)'
            )
        feats = batch["features"].float()
        B, T, V = feats.shape[:3]
        fmap = encoder(feats.reshape(B * T * V, *feats.shape[3:])).feature_map
        return fmap.reshape(B, T, V, *fmap.shape[1:])
    if "images" not in batch:
        raise KitError('batch has no "images" (cached features need encoder = "frozen")')
    images = images_to_float(batch["images"])  # uint8 from the workers, scaled on the device
    B, T, V, H, W = images.shape
    fmap = encoder(images.reshape(B * T * V, 1, H, W)).feature_map
    return fmap.reshape(B, T, V, *fmap.shape[1:])
