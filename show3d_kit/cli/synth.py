"""CLI commands of the synth area: ``synth``."""

from __future__ import annotations

from pathlib import Path

import click

from show3d_kit import strict_json
from show3d_kit.cli.params import CONFIG_PATH, POSITIVE_INT

COMMANDS: list[click.Command] = []

_PATH = click.Path(path_type=Path)


@click.command("synth", short_help="Render a synthetic SHOW3D mirror into --out.")
@click.option(
    "--out", "out_dir", type=_PATH, required=True, help="mirror folder to write (official layout)"
)
@click.option(
    "--seed",
    type=int,
    default=0,
    show_default=True,
    help="seed: the same seed gives the same mirror",
)
@click.option(
    "--config",
    "config_path",
    type=CONFIG_PATH,
    default=None,
    help="settings (default: pipelines/synth.toml)",
)
@click.option(
    "--meshes",
    "meshes_dir",
    type=_PATH,
    default=None,
    help="folder of official <alias>.glb meshes to use instead of the procedural ones",
)
@click.option(
    "--force",
    is_flag=True,
    help="replace --out if it is a mirror the kit made (never another folder)",
)
@click.option(
    "--workers",
    type=POSITIVE_INT,
    default=2,
    show_default=True,
    help="processes rendering recordings in parallel",
)
def synth_cmd(
    out_dir: Path,
    seed: int,
    config_path: Path | None,
    meshes_dir: Path | None,
    force: bool,
    workers: int,
) -> None:
    """Render a synthetic SHOW3D mirror into --out.

    Reads --config (and --meshes). Writes, atomically, the official layout
    (scenes/<subject>/<scene>/headset{0,1}.mp4, camera_calibration/, metadata/,
    object_pose/v1/, hand_pose/v2/), objects/<alias>.glb, train_manifest.jsonl,
    test_manifest.jsonl and synth_truth.json (the planted inconsistencies, read
    by `show3d-kit clean-score` only). Prints a JSON summary.
    """
    from show3d_kit.data.synth import generate_mirror, load_synth_config

    summary = generate_mirror(
        out_dir,
        load_synth_config(config_path),
        seed,
        meshes_dir,
        force=force,
        workers=workers,
    )
    click.echo(strict_json.dumps(summary, indent=1))


COMMANDS.append(synth_cmd)
