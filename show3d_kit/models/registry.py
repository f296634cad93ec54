"""The variant registry: the five rows of Table 1, the one list of variant names.

``VARIANTS`` (the paper's order, from ``constants.ABLATION_VARIANTS``) and its checks
:func:`require_variant` and :func:`variant_choice` live in :mod:`show3d_kit.models.variants`
(imported by the model config too) and are re-exported here. ``build_model(variant, config)`` builds
one; each variant's configs are ``pipelines/variants/<variant>.<scale>.toml``:
``smoke`` (tiny, CPU), ``full`` (the paper's scale: DINOv3 ViT-B/16 at 512x512;
ResNet-50 at 224x224 for the official row) and ``science`` (a pretrained
EfficientNet-Lite0 encoder for the four DINO rows; see docs/models.md).

How a training stage gets its model goes through a :class:`ModelFactory`: a model-config
file to its resolved dict (every field, ``--set model.key=value`` overrides applied, unknown
keys refused) and a variant plus that dict to a ``torch.nn.Module`` following the model API
(``variant``, ``window``, ``input_size_px``, ``backbone_parameters()``,
``head_parameters()``, ``forward(batch)``, ``loss(batch, outputs)``). :func:`registry_factory`
is this registry's; a test hands the stages a stand-in factory of its own. Checkpoints store
the resolved dict, so a model is rebuilt from a checkpoint alone.

Importing this module does not import torch (the CLI builds its options from it).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from show3d_kit.errors import KitError
from show3d_kit.models.model_config import ModelConfig, load_model_config
from show3d_kit.models.variants import VARIANTS, require_variant, unknown_variant, variant_choice

if TYPE_CHECKING:
    from torch import nn

SCALES: tuple[str, ...] = ("smoke", "full", "science")
#: The scales with train configs (pipelines/train/<scale>.toml, finetune_<scale>.toml).
TRAIN_SCALES: tuple[str, ...] = ("smoke", "full")
#: The variant configs' folder under the kit's default configs (show3d_kit/resources.py).
VARIANTS_SUBDIR = "variants"

__all__ = [
    "VARIANTS",
    "SCALES",
    "TRAIN_SCALES",
    "ModelConfig",
    "load_model_config",
    "require_variant",
    "unknown_variant",
    "variant_choice",
    "train_all_model_overrides",
    "check_variant_configs",
    "build_model",
    "variant_config_path",
    "load_variant_config",
    "count_parameters",
    "ModelFactory",
    "registry_factory",
    "default_model_config_path",
]


#: The row with its own encoder (ResNet-50): train-all gives it ``--resnet-weights``.
OFFICIAL_VARIANT = "official_resnet50"


def train_all_model_overrides(
    variants: tuple[str, ...], overrides: dict[str, Any], resnet_weights: str | None = None
) -> dict[str, dict[str, Any]]:
    """Each row's model overrides for train-all: ``model.weights`` is the DINOv3 rows'
    encoder file, ``resnet_weights`` the official row's; other keys go to every row."""
    out: dict[str, dict[str, Any]] = {}
    for variant in variants:
        require_variant(variant)
        mine = dict(overrides)
        if variant == OFFICIAL_VARIANT:
            mine.pop("weights", None)
            if resnet_weights is not None:
                mine["weights"] = resnet_weights
        out[variant] = mine
    return out


def check_variant_configs(scale: str, overrides: dict[str, dict[str, Any]]) -> None:
    """Load every row's config with its overrides and apply the weights policy, so that
    train-all refuses a missing weights file before the first row trains."""
    from show3d_kit.models.encoders.weights import check_weights_policy

    for variant, mine in overrides.items():
        path = variant_config_path(variant, scale)
        check_weights_policy(load_model_config(path, mine), path)


def variant_config_path(variant: str, scale: str, root: str | Path | None = None) -> Path:
    """``<root>/<variant>.<scale>.toml`` (root: ``pipelines/variants``)."""
    require_variant(variant)
    if scale not in SCALES:
        raise KitError(f"unknown scale {scale!r}; expected one of {', '.join(SCALES)}")
    if root is None:
        from show3d_kit.resources import pipeline_file

        return pipeline_file(f"{VARIANTS_SUBDIR}/{variant}.{scale}.toml")
    return Path(root) / f"{variant}.{scale}.toml"


def load_variant_config(variant: str, scale: str, root: str | Path | None = None) -> ModelConfig:
    return load_model_config(variant_config_path(variant, scale, root))


def build_model(variant: str, config: ModelConfig) -> nn.Module:
    """The model of one Table 1 row; KitError on an unknown variant or a config for another."""
    require_variant(variant)
    if config.variant and config.variant != variant:
        raise KitError(f"config is for variant {config.variant!r}, not {variant!r}")
    if variant == "official_resnet50":
        from show3d_kit.models.official_resnet import OfficialResNet

        return OfficialResNet(config, variant)
    from show3d_kit.models.network import StereoJointNet

    return StereoJointNet(variant, config)


def count_parameters(model: nn.Module) -> dict[str, int]:
    """Trainable parameter counts: backbone (encoder), head (everything else) and total."""
    backbone = sum(p.numel() for p in model.backbone_parameters() if p.requires_grad)  # type: ignore[operator]
    head = sum(p.numel() for p in model.head_parameters() if p.requires_grad)  # type: ignore[operator]
    return {"backbone": backbone, "head": head, "total": backbone + head}


def describe_variants(
    scale: str, root: str | Path | None = None, weights: str | None = None
) -> list[str]:
    """One line per variant: name, Table 1 row, backbone, input size, window and parameter counts."""
    from dataclasses import replace

    from show3d_kit.constants import ABLATION_ROW_NAMES

    lines = [
        f"{'variant':<19} {'row':<22} {'backbone':<26} {'input':>9} {'T':>2} {'encoder':>12} {'rest':>11} {'total':>12}"
    ]
    for variant in VARIANTS:
        cfg = load_variant_config(variant, scale, root)
        if weights is not None and variant != OFFICIAL_VARIANT:
            cfg = replace(cfg, weights=weights)
        model = build_model(variant, cfg)
        n = count_parameters(model)
        w, h = cfg.input_size_px
        lines.append(
            f"{variant:<19} {ABLATION_ROW_NAMES[variant]:<22} {cfg.backbone:<26} {f'{w}x{h}':>9} {model.window:>2} "
            f"{n['backbone']:>12,} {n['head']:>11,} {n['total']:>12,}"
        )
    return lines


@dataclass(frozen=True)
class ModelFactory:
    """``resolve(path, overrides) -> dict`` and ``build(variant, dict) -> Module``, with the known variants."""

    resolve: Callable[[Path, dict[str, Any]], dict[str, Any]]
    build: Callable[[str, dict[str, Any]], nn.Module]
    variants: tuple[str, ...]

    def check_variant(self, variant: str) -> None:
        if variant not in self.variants:
            raise KitError(
                f"unknown variant {variant!r}; expected one of {', '.join(self.variants)}"
            )


def default_model_config_path(variant: str, scale: str = "smoke") -> Path:
    """``pipelines/variants/<variant>.<scale>.toml`` (the kit's default configs)."""
    from show3d_kit.resources import pipeline_file

    return pipeline_file(f"{VARIANTS_SUBDIR}/{variant}.{scale}.toml")


def registry_factory() -> ModelFactory:
    """The kit's models: :func:`load_model_config` and :func:`build_model` of this registry."""
    from show3d_kit.config import from_dict, to_dict

    def resolve(path: Path, overrides: dict[str, Any]) -> dict[str, Any]:
        from show3d_kit.models.encoders.weights import check_weights_policy

        config = load_model_config(path)
        if overrides:
            data = to_dict(config)
            data.update(overrides)
            config = from_dict(ModelConfig, data, path=Path(path))
        check_weights_policy(config, path)  # full scale: weights, or allow_random_init
        return to_dict(config)

    def build(variant: str, config: dict[str, Any]) -> nn.Module:
        from show3d_kit.models.model_config import with_legacy_defaults  # older checkpoints

        return build_model(variant, from_dict(ModelConfig, with_legacy_defaults(config)))

    return ModelFactory(resolve=resolve, build=build, variants=VARIANTS)
