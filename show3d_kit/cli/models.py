"""CLI commands of the models area."""

from __future__ import annotations

import click

COMMANDS: list[click.Command] = []


@click.command("models")
@click.option(
    "--scale",
    type=click.Choice(["smoke", "full"]),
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
    help="Local backbone checkpoint (.safetensors/.pth/.pt) to load into each variant (reports missing/unexpected keys).",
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
