"""CLI commands of the models area."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

import click

from show3d_kit.cli.shared.params import CONFIG_PATH
from show3d_kit.errors import KitError
from show3d_kit.models.registry import SCALES

COMMANDS: list[click.Command] = []

F = TypeVar("F", bound=Callable[..., Any])


def weights_flags(fn: F) -> F:
    """``--allow-random-init`` and ``--allow-partial-weights`` for the training commands:
    the model-config switches ``allow_random_init`` / ``allow_partial_weights``."""
    fn = click.option(
        "--allow-partial-weights",
        is_flag=True,
        help="Load a backbone weights file that leaves encoder tensors unloaded (named in the log).",
    )(fn)
    return click.option(
        "--allow-random-init",
        is_flag=True,
        help="Train a full-scale config without backbone weights (random initialisation).",
    )(fn)


def backbone_weights_option(help: str) -> Callable[[F], F]:
    """``--backbone-weights FILE``: a local backbone (encoder) weights file (.safetensors,
    .pth, .pt, or package:MODULE/PATH), the model config's ``weights``. One name for this one
    meaning in every command (``train``'s init checkpoint is ``--init-checkpoint``,
    ``ensemble``'s numbers ``--input-weights``; the official row's file ``--resnet-weights``)."""
    return click.option(
        "--backbone-weights", type=click.Path(dir_okay=False), default=None, help=help
    )


def with_weights_flags(
    model_overrides: dict[str, Any],
    allow_random_init: bool,
    allow_partial_weights: bool,
    backbone_weights: Any = None,
) -> dict[str, Any]:
    """The model overrides with the flags and ``--backbone-weights`` set (in place; returned)."""
    if backbone_weights is not None:
        model_overrides["weights"] = str(backbone_weights)
    if allow_random_init:
        model_overrides["allow_random_init"] = True
    if allow_partial_weights:
        model_overrides["allow_partial_weights"] = True
    return model_overrides


@click.command("models", short_help="List the five variants with their parameter counts.")
@click.option(
    "--scale",
    type=click.Choice(SCALES),
    default="smoke",
    show_default=True,
    help="Which config of each variant: pipelines/variants/<variant>.<scale>.toml.",
)
@click.option(
    "--config-dir",
    type=click.Path(file_okay=False),
    default=None,
    help="Folder of the variant configs (default: the kit's pipelines/variants).",
)
@backbone_weights_option(
    "Local backbone file (.safetensors/.pth/.pt) to load into the four DINO rows (all tensors, or refused)."
)
def models_command(scale: str, config_dir: str | None, backbone_weights: str | None) -> None:
    """List the five model variants of the paper's Table 1 with their parameter counts.

    Reads pipelines/variants/<variant>.<scale>.toml for every variant and builds
    the model (random initialisation unless --backbone-weights; never a download).
    Writes nothing; prints one line per variant to stdout."""
    from show3d_kit.models.registry import describe_variants

    for line in describe_variants(scale, config_dir, backbone_weights):
        click.echo(line)


COMMANDS.append(models_command)


@click.command("weights", short_help="Check that a weights FILE loads into the encoder.")
@click.argument("file")
@click.option(
    "--model-config",
    "model_config",
    required=True,
    type=CONFIG_PATH,
    help="Model config whose encoder the file is for (pipelines/variants/<variant>.<scale>.toml).",
)
def weights_command(file: str, model_config: str) -> None:
    """Check that FILE (.safetensors/.pth/.pt, or package:MODULE/PATH for a file inside an
    installed package) loads into the encoder of MODEL_CONFIG.

    Recognises the layout (timm, torchvision ResNet, Meta's DINOv3 release,
    EfficientNet-PyTorch), converts the names and prints `loaded N of M encoder
    tensors`. Exit 0 only when all M load with the model's shapes and nothing in
    the file is left unplaced; exit 2 otherwise (missing, mismatched, unexpected
    tensors, or an unreadable file), with the reason. Loads nothing anywhere."""
    from show3d_kit.models.encoders.backbones import encoder_of
    from show3d_kit.models.encoders.weights import match_weights
    from show3d_kit.models.model_config import load_model_config

    config = load_model_config(model_config)
    report, _ = match_weights(encoder_of(config), file)
    if not report.complete:
        raise KitError(f"refused: {report.line()}", path=file)
    click.echo(f"{file}: {report.line()}")


COMMANDS.append(weights_command)
