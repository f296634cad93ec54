"""``show3d-kit finetune``: object-specific experts from a base checkpoint (experiments/finetune.py)."""

from __future__ import annotations

from pathlib import Path

import click

from show3d_kit.cli.shared.launching import launch_options, launcher_options
from show3d_kit.cli.shared.params import (
    CONFIG_PATH,
    POSITIVE_INT,
    config_set_option,
    loader_workers_option,
)
from show3d_kit.errors import KitError
from show3d_kit.models.registry import TRAIN_SCALES


@click.command("finetune", short_help="Fine-tune BASE on one object's targets, or one per object.")
@click.option(
    "--base",
    "base",
    required=True,
    type=click.Path(path_type=Path),
    help="Base checkpoint.pt (any variant) to continue.",
)
@click.option(
    "--object", "object_alias", default=None, help="Object alias to fine-tune on (one expert)."
)
@click.option(
    "--all-objects", is_flag=True, help="One expert per object with at least --min-targets targets."
)
@click.option(
    "--min-targets",
    type=POSITIVE_INT,
    default=40,
    show_default=True,
    help="With --all-objects: fewest training targets for an expert.",
)
@click.option(
    "--train",
    "train_manifest",
    required=True,
    type=click.Path(path_type=Path),
    help="train.parquet of `show3d-kit split`.",
)
@click.option(
    "--store",
    required=True,
    type=click.Path(path_type=Path),
    help="Frame store written by `show3d-kit extract`.",
)
@click.option(
    "--out",
    required=True,
    type=click.Path(path_type=Path),
    help="Expert run folder (--object) or experts folder DIR/<alias>/ (--all-objects).",
)
@click.option(
    "--config",
    "config_path",
    type=CONFIG_PATH,
    default=None,
    help="Train config [default: pipelines/train/finetune_<SCALE>.toml].",
)
@click.option(
    "--scale",
    type=click.Choice(TRAIN_SCALES),
    default="smoke",
    show_default=True,
    help="Picks the fine-tuning settings pipelines/train/finetune_<SCALE>.toml.",
)
@loader_workers_option()
@config_set_option(
    "Override a train config key (KEY=VALUE); model.KEY=VALUE a key of the base's model "
    "config (e.g. model.weights=PATH where the backbone file now lives)."
)
@click.option(
    "--force", is_flag=True, help="Redo a run made for another request (instead of refusing)."
)
@launcher_options
def finetune_cmd(
    base: Path,
    object_alias: str | None,
    all_objects: bool,
    min_targets: int,
    train_manifest: Path,
    store: Path,
    out: Path,
    config_path: Path | None,
    scale: str,
    workers: int | None,
    sets: tuple[str, ...],
    force: bool,
    launch: dict,
) -> None:
    """Object-specific fine-tuning: continue BASE on one object's training targets (or every
    object's, one expert each). Writes OUT/checkpoint.pt, run.json, log.jsonl (per expert);
    `predict --experts DIR` then routes each sample to its object's expert."""
    from show3d_kit.experiments.finetune import finetune, finetune_all
    from show3d_kit.training.config import parse_overrides
    from show3d_kit.training.requests import FinetuneRequest

    if all_objects == (object_alias is not None):
        raise KitError("give exactly one of --object ALIAS and --all-objects")
    overrides, model_overrides = parse_overrides(sets)
    request = FinetuneRequest(
        base_checkpoint=base,
        train_manifest=train_manifest,
        store=store,
        out=out,
        object_alias=object_alias,
        config_path=config_path,
        scale=scale,
        overrides=overrides,
        model_overrides=model_overrides,
        workers=workers,
        force=force,
    )
    options = launch_options(launch, out)
    if object_alias is not None:
        if options is not None:
            raise KitError("--launcher fans out --all-objects; one --object runs here")
        click.echo(f"expert {object_alias}: {finetune(request)}")
        return
    if options is None:
        experts = finetune_all(request, min_targets)
    else:
        from show3d_kit.launch import fanout

        experts = fanout.finetune_all(request, min_targets, options)
    click.echo(
        f"{len(experts)} experts in {out}: {', '.join(sorted(experts)) or 'none (no object has enough targets)'}"
    )


COMMANDS: list[click.Command] = [finetune_cmd]
