"""The shared, trainable image encoder (paper, "Network Overview": a DINOv3 encoder
processes both views; the official baseline's ResNet-50).

Built with ``timm.create_model(name, pretrained=False)``: never a download. Weights
come only from a local file (:func:`load_backbone_weights`); without one the
encoder is randomly initialised. Input is grayscale in [0, 1], repeated to three
channels and ImageNet-normalised. Output: a dense feature map ``(N, C, h, w)``
(ViT patch tokens reshaped to the patch grid; a CNN's last stage) and the
tokens ``(N, L, C)`` (ViT: prefix tokens first, then patches; CNN: flattened map).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import timm
import torch
from torch import nn

from show3d_kit.constants import IMAGENET_MEAN, IMAGENET_STD
from show3d_kit.errors import KitError

log = logging.getLogger(__name__)

#: Prefixes stripped (repeatedly) from checkpoint keys.
STRIP_PREFIXES: tuple[str, ...] = (
    "module.",
    "model.",
    "backbone.",
    "encoder.",
    "trunk.",
    "student.",
    "teacher.",
)


@dataclass(frozen=True)
class BackboneOutput:
    feature_map: torch.Tensor  # (N, C, h, w)
    tokens: torch.Tensor  # (N, L, C)
    num_prefix_tokens: int


@dataclass(frozen=True)
class LoadReport:
    path: str
    loaded: int
    missing: tuple[str, ...]
    unexpected: tuple[str, ...]

    def line(self) -> str:
        def few(keys: tuple[str, ...]) -> str:
            return ", ".join(keys[:5]) + (" ..." if len(keys) > 5 else "")

        return (
            f"{self.path}: loaded {self.loaded} tensors; missing {len(self.missing)}"
            + (f" ({few(self.missing)})" if self.missing else "")
            + f"; unexpected {len(self.unexpected)}"
            + (f" ({few(self.unexpected)})" if self.unexpected else "")
        )


def is_vit(name: str) -> bool:
    return name.startswith("vit_") or "dinov3" in name


class Backbone(nn.Module):
    """A timm encoder with grayscale input and a dense output.

    ``overrides`` are passed to ``timm.create_model`` (e.g. ``embed_dim``, ``depth``,
    ``num_heads`` for tiny CPU-sized DINOv3 architectures).
    """

    def __init__(
        self, name: str, input_size_px: tuple[int, int], overrides: dict[str, Any] | None = None
    ):
        super().__init__()
        self.name = name
        self.vit = is_vit(name)
        kwargs: dict[str, Any] = dict(overrides or {})
        width_px, height_px = input_size_px
        try:
            if self.vit:
                self.net = timm.create_model(
                    name,
                    pretrained=False,
                    num_classes=0,
                    dynamic_img_size=True,
                    img_size=(height_px, width_px),
                    **kwargs,
                )
            else:
                self.net = timm.create_model(
                    name, pretrained=False, num_classes=0, global_pool="", **kwargs
                )
        except (RuntimeError, TypeError, ValueError) as err:
            raise KitError(f"cannot build backbone {name!r} with {kwargs}: {err}") from None
        self.out_channels: int = int(self.net.num_features)
        if self.vit:
            ps = self.net.patch_embed.patch_size
            self.stride_px: int = int(ps[0] if isinstance(ps, (tuple, list)) else ps)
            self.num_prefix_tokens: int = int(getattr(self.net, "num_prefix_tokens", 1))
        else:
            self.stride_px = int(self.net.feature_info[-1]["reduction"])
            self.num_prefix_tokens = 0
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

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
        fmap = self.net.forward_features(x)
        return BackboneOutput(fmap, fmap.flatten(2).transpose(1, 2), 0)


def _read_state_dict(path: Path) -> dict[str, torch.Tensor]:
    if not path.is_file():
        raise KitError("backbone weights file not found", path=path)
    try:
        if path.suffix == ".safetensors":
            from safetensors.torch import load_file

            sd: Any = load_file(str(path))
        elif path.suffix in (".pth", ".pt", ".bin"):
            sd = torch.load(str(path), map_location="cpu", weights_only=True)
        else:
            raise KitError("backbone weights must be .safetensors, .pth or .pt", path=path)
    except KitError:
        raise
    except Exception as err:  # noqa: BLE001 - any unreadable file is bad input
        raise KitError(f"cannot read backbone weights: {err}", path=path) from None
    for key in ("state_dict", "model", "teacher", "student"):
        if isinstance(sd, dict) and key in sd and isinstance(sd[key], dict):
            sd = sd[key]
            break
    if not isinstance(sd, dict):
        raise KitError("backbone weights file holds no state dict", path=path)
    return {k: v for k, v in sd.items() if isinstance(v, torch.Tensor)}


def _strip(key: str) -> str:
    changed = True
    while changed:
        changed = False
        for p in STRIP_PREFIXES:
            if key.startswith(p):
                key, changed = key[len(p) :], True
    return key


def load_backbone_weights(backbone: Backbone, path: str | Path) -> LoadReport:
    """Load a local checkpoint into ``backbone.net``; a shape mismatch is a KitError.

    Common prefixes (``module.``, ``backbone.``, ...) are stripped; checkpoints in
    another layout (e.g. Meta's DINOv3 release) go through timm's own
    ``checkpoint_filter_fn`` of the model's module where it has one. Missing and
    unexpected keys are reported in one log line (and returned).
    """
    path = Path(path)
    sd = {_strip(k): v for k, v in _read_state_dict(path).items()}
    target = backbone.net.state_dict()
    if not (set(sd) & set(target)):
        import importlib

        module = importlib.import_module(type(backbone.net).__module__)
        filt = getattr(module, "checkpoint_filter_fn", None)
        if filt is not None:
            try:
                sd = filt(sd, backbone.net)
            except Exception as err:  # noqa: BLE001
                raise KitError(
                    f"cannot convert backbone weights for {backbone.name}: {err}", path=path
                ) from None
    for k, v in sd.items():
        if k in target and tuple(target[k].shape) != tuple(v.shape):
            raise KitError(
                f"weight {k!r} has shape {tuple(v.shape)}, {backbone.name} expects {tuple(target[k].shape)}",
                path=path,
            )
    result = backbone.net.load_state_dict(sd, strict=False)
    report = LoadReport(
        str(path),
        loaded=len(set(sd) & set(target)),
        missing=tuple(sorted(result.missing_keys)),
        unexpected=tuple(sorted(result.unexpected_keys)),
    )
    (log.warning if report.missing or report.unexpected else log.info)(
        "backbone weights %s", report.line()
    )
    return report
