"""CLI command of the full-scale tools: ``rehearse`` (``make rehearse-full``)."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from show3d_kit.exit_codes import CHECK_FAILED

_PATH = click.Path(path_type=Path)


@click.command("rehearse", short_help="Rehearse the full-scale path on this CPU, stage by stage.")
@click.option(
    "--run",
    "run",
    type=_PATH,
    default=Path("work/rehearse"),
    show_default=True,
    help="RUN folder: every stage's outputs, RUN/logs/, RUN/rehearse.json and rehearse.md.",
)
@click.option(
    "--global-batch",
    type=click.IntRange(min=1),
    default=1,
    show_default=True,
    help="Global batch of each step (micro-batch 1; 2 accumulates two).",
)
@click.option("--shrink", is_flag=True, help="Narrow, shallow encoders (width and depth only).")
@click.option(
    "--resume", is_flag=True, help="Skip the stages a previous rehearsal in RUN finished."
)
@click.option(
    "--synth-config",
    type=_PATH,
    default=None,
    help="The mirror's settings [default: pipelines/synth_rehearse.toml].",
)
@click.option(
    "--mirror",
    type=_PATH,
    default=None,
    help="An existing small mirror instead of synthesizing one.",
)
@click.option("--make-weights", is_flag=True, hidden=True)  # the rehearsal's own "weights" stage
def rehearse_cmd(
    run: Path,
    global_batch: int,
    shrink: bool,
    resume: bool,
    synth_config: Path | None,
    mirror: Path | None,
    make_weights: bool,
) -> None:
    """Rehearse the whole full-scale path on this CPU, each stage one show3d-kit process
    (synth, ingest, extract, train and predict the five variants, finetune, ensemble,
    package, validate); exit 1 at the first stage that fails."""
    from show3d_kit.fullscale import rehearse

    if make_weights:
        rehearse.make_weights(run, shrink)
        return
    status = rehearse.rehearse(
        run.resolve(),
        global_batch=global_batch,
        shrink=shrink,
        resume=resume,
        synth_config=synth_config.resolve() if synth_config else None,
        mirror=mirror.resolve() if mirror else None,
    )
    if status:
        sys.exit(CHECK_FAILED)


COMMANDS = [rehearse_cmd]
