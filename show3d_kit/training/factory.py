"""How the training stages get a model: the model registry, or a stand-in for tests.

A :class:`ModelFactory` turns a model-config file into its resolved dict (every
field, ``--set model.key=value`` overrides applied, unknown keys refused) and a
variant plus that dict into a ``torch.nn.Module`` following the model API
(``variant``, ``window``, ``input_size_px``, ``backbone_parameters()``,
``head_parameters()``, ``forward(batch)``, ``loss(batch, outputs)``).
Checkpoints store the resolved dict, so a model is rebuilt from a checkpoint alone.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from show3d_kit.errors import KitError


@dataclass(frozen=True)
class ModelFactory:
    """``resolve(path, overrides) -> dict`` and ``build(variant, dict) -> Module``, with the known variants."""

    resolve: Callable[[Path, dict[str, Any]], dict[str, Any]]
    build: Callable[[str, dict[str, Any]], torch.nn.Module]
    variants: tuple[str, ...]

    def check_variant(self, variant: str) -> None:
        if variant not in self.variants:
            raise KitError(
                f"unknown variant {variant!r}; expected one of {', '.join(self.variants)}"
            )


def default_model_config_path(variant: str, scale: str = "smoke") -> Path:
    """``pipelines/variants/<variant>.<scale>.toml`` (the kit's default configs)."""
    from show3d_kit.resources import pipeline_file

    return pipeline_file(f"variants/{variant}.{scale}.toml")


def registry_factory() -> ModelFactory:
    """The kit's models (``show3d_kit.models.registry``)."""
    from show3d_kit.config import from_dict, to_dict
    from show3d_kit.models import registry

    def resolve(path: Path, overrides: dict[str, Any]) -> dict[str, Any]:
        from show3d_kit.models.weights import check_weights_policy

        config = registry.load_model_config(path)
        if overrides:
            data = to_dict(config)
            data.update(overrides)
            config = from_dict(registry.ModelConfig, data, path=Path(path))
        check_weights_policy(config, path)  # full scale: weights, or allow_random_init
        return to_dict(config)

    def build(variant: str, config: dict[str, Any]) -> torch.nn.Module:
        from show3d_kit.models.model_config import with_legacy_defaults  # older checkpoints

        return registry.build_model(
            variant, from_dict(registry.ModelConfig, with_legacy_defaults(config))
        )

    return ModelFactory(
        resolve=resolve,
        build=build,
        variants=registry.VARIANTS,
    )
