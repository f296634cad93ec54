"""Frozen-encoder mode: the encoder's feature maps computed once and read back (a feature store).

``show3d-kit features`` runs a model config's encoder over every stored frame of
both views of a frame store and writes::

    FEATURES/features.json                     {"format", "encoder": identity, "grid_hw",
                                                "dtype", "frame_store", ...}
    FEATURES/<subject>/<scene>/features.npy    float16 (rows, 2, C, h, w): row i is
                                               frame frames[i], views headset0, headset1
    FEATURES/<subject>/<scene>/frames.json     the frame store's row order (written last)

The *encoder identity* is what makes two feature maps comparable: the backbone
name, its create-model overrides, the sha256 of its weights file (``None``:
random initialisation under :data:`RANDOM_INIT_SEED`), the input size and the
feature stride. A model config with ``encoder = "frozen"`` names the store in
``feature_store``; its model then has no image encoder (:class:`FrozenEncoder`),
the dataset hands it ``features (B, T, 2, C, h, w)`` instead of ``images``, and
a store made by another encoder is refused.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from show3d_kit.data.frame_store import window_frames
from show3d_kit.errors import KitError
from show3d_kit.models.backbones import Backbone, BackboneOutput, build_backbone, encoder_of
from show3d_kit.models.batch import images_to_float

FEATURES_META = "features.json"
FEATURES_FILE = "features.npy"
FRAMES_FILE = "frames.json"
FORMAT_NAME = "show3d_kit.features"
FORMAT_VERSION = 1
#: ``encoder`` values of a model config.
ENCODER_MODES: tuple[str, ...] = ("finetune", "frozen")
#: torch seed under which a randomly initialised encoder is built by ``features`` (and its identity).
RANDOM_INIT_SEED = 0


def weights_sha256(spec: str | None) -> str | None:
    """sha256 of a weights file (a path or ``package:...``, :func:`resolve_weights_path`)."""
    if spec is None:
        return None
    from show3d_kit.models.weights import resolve_weights_path
    from show3d_kit.provenance import file_sha256

    path = resolve_weights_path(spec)
    if not path.is_file():
        raise KitError("backbone weights file not found", path=path)
    return file_sha256(path)


def build_image_encoder(config: Any) -> tuple[Backbone, Any]:
    """The config's trainable encoder and its weights load report (``None`` without weights)."""
    backbone = build_backbone(config)
    return backbone, backbone.weights_report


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


def read_meta(path: str | Path) -> dict[str, Any]:
    """``features.json`` of a feature store (KitError when it is not one)."""
    meta_path = Path(path) / FEATURES_META
    if not meta_path.is_file():
        raise KitError(
            "not a feature store (no features.json); run `show3d-kit features` first", path=path
        )
    try:
        meta = json.loads(meta_path.read_text())
    except json.JSONDecodeError as err:
        raise KitError(f"features.json is malformed ({err})", path=meta_path) from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT_NAME:
        raise KitError(f"features.json is not a {FORMAT_NAME} file", path=meta_path)
    return meta


def check_identity(meta: dict[str, Any], expected: dict[str, Any], path: str | Path) -> None:
    """Refuse a feature store whose encoder differs from the config's (names the first difference)."""
    have = meta.get("encoder", {})
    for key, want in expected.items():
        if have.get(key) != want:
            raise KitError(
                f"feature store was made by another encoder: {key} is {have.get(key)!r}, the model "
                f"config's encoder has {want!r} (run `show3d-kit features` with this model config)",
                path=path,
            )


class FrozenEncoder(nn.Module):
    """Stands in for the image encoder of a frozen-encoder model: no parameters, the
    feature store's channels and stride, and a ``forward`` that passes cached maps through."""

    def __init__(self, config: Any):
        super().__init__()
        if not config.feature_store:
            raise KitError(
                'encoder = "frozen" needs feature_store = <folder written by `show3d-kit features`> '
                "in the model config"
            )
        self.feature_store = str(config.feature_store)
        meta = read_meta(self.feature_store)
        self.identity = encoder_identity(config)
        check_identity(meta, self.identity, self.feature_store)
        self.name = config.backbone
        self.out_channels = int(self.identity["channels"])
        self.stride_px = int(self.identity["feature_stride_px"])
        self.grid_hw = tuple(int(v) for v in meta["grid_hw"])

    def forward(self, features: torch.Tensor) -> BackboneOutput:
        """``(N, C, h, w)`` cached maps, returned as the encoder's output."""
        if features.ndim != 4 or features.shape[1] != self.out_channels:
            raise KitError(
                f"cached features must be (N, {self.out_channels}, h, w), got {tuple(features.shape)}"
            )
        return BackboneOutput(features, features.flatten(2).transpose(1, 2), 0)


def make_encoder(config: Any) -> tuple[nn.Module, Any]:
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


class FeatureStore:
    """Random access to cached features with the frame store's window rule
    (:meth:`show3d_kit.data.frame_store.FrameStore.window`: a missing neighbour is the nearest stored frame)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.meta = read_meta(self.path)
        self.stride = int(self.meta["frame_store_meta"]["stride"])
        self._recordings: dict[tuple[str, str], tuple[dict[int, int], np.ndarray, np.ndarray]] = {}

    def _recording(self, subject: str, scene: str) -> tuple[dict[int, int], np.ndarray, np.ndarray]:
        key = (subject, scene)
        if key not in self._recordings:
            folder = self.path / subject / scene
            if not (folder / FRAMES_FILE).is_file():
                raise KitError(
                    f"recording {subject}/{scene} has no cached features; run `show3d-kit features` "
                    "after extracting it",
                    path=self.path,
                )
            frames = json.loads((folder / FRAMES_FILE).read_text())
            array = np.load(folder / FEATURES_FILE, mmap_mode="r")
            self._recordings[key] = ({f: i for i, f in enumerate(frames)}, np.sort(frames), array)
        return self._recordings[key]

    def has(self, subject: str, scene: str, frame_index: int) -> bool:
        if not (self.path / subject / scene / FRAMES_FILE).is_file():
            return False
        return frame_index in self._recording(subject, scene)[0]

    def window(self, subject: str, scene: str, frame_index: int, window: int) -> np.ndarray:
        """``(T, 2, C, h, w)`` float16 around ``frame_index``; the target frame must be cached."""
        row_of, sorted_frames, array = self._recording(subject, scene)
        if frame_index not in row_of:
            raise KitError(
                f"frame {frame_index} of {subject}/{scene} has no cached features", path=self.path
            )
        rows = []
        for f in window_frames(frame_index, window, self.stride):
            row = row_of.get(f)
            if row is None:
                i = int(np.searchsorted(sorted_frames, f))
                near = [int(sorted_frames[j]) for j in (i - 1, i) if 0 <= j < len(sorted_frames)]
                row = row_of[min(near, key=lambda g: (abs(g - f), g))]
            rows.append(row)
        return np.asarray(array[rows])
