"""CLI commands of the models area."""

from __future__ import annotations

import click

from show3d_kit.errors import KitError
from show3d_kit.models.registry import SCALES

COMMANDS: list[click.Command] = []


@click.command("models")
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
    help="Folder of the variant configs (default: the repository's pipelines/variants).",
)
@click.option(
    "--weights",
    type=click.Path(dir_okay=False),
    default=None,
    help="Local backbone checkpoint (.safetensors/.pth/.pt) to load into the four DINO rows (all tensors, or refused).",
)
def models_command(scale: str, config_dir: str | None, weights: str | None) -> None:
    """List the five model variants of the paper's Table 1 with their parameter counts.

    Reads pipelines/variants/<variant>.<scale>.toml for every variant and builds
    the model (random initialisation unless --weights; never a download).
    Writes nothing; prints one line per variant to stdout."""
    from show3d_kit.models.registry import describe_variants

    for line in describe_variants(scale, config_dir, weights):
        click.echo(line)


COMMANDS.append(models_command)


@click.command("weights")
@click.argument("file")
@click.option(
    "--model-config",
    "model_config",
    required=True,
    type=click.Path(dir_okay=False),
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
    from show3d_kit.models.backbones import encoder_of
    from show3d_kit.models.model_config import load_model_config
    from show3d_kit.models.weights import match_weights

    config = load_model_config(model_config)
    report, _ = match_weights(encoder_of(config), file)
    if not report.complete:
        raise KitError(f"refused: {report.line()}", path=file)
    click.echo(f"{file}: {report.line()}")


COMMANDS.append(weights_command)
