"""CLI commands of the synth area: ``synth``."""

from __future__ import annotations

from pathlib import Path

import click

from show3d_kit import strict_json
from show3d_kit.cli.shared.params import CONFIG_PATH, POSITIVE_INT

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


@click.command("synth-prior", short_help="Write a depth prior for a synthetic mirror's store.")
@click.option(
    "--mirror",
    "mirror_dir",
    type=click.Path(path_type=Path, exists=True, file_okay=False),
    required=True,
    help="synthetic mirror (made by `show3d-kit synth`; its synth_truth.json is read)",
)
@click.option(
    "--manifest",
    "manifests",
    type=click.Path(path_type=Path, exists=True, dir_okay=False),
    multiple=True,
    required=True,
    help="manifest whose rows need the prior (repeat: train and eval)",
)
@click.option(
    "--store",
    type=click.Path(path_type=Path, exists=True, file_okay=False),
    required=True,
    help="frame store extracted from the mirror (its frames are checked against the render)",
)
@click.option("--out", "out_dir", type=_PATH, required=True, help="depth-prior folder to write")
@click.option(
    "--noise-mm",
    type=click.FloatRange(min=0.0),
    required=True,
    help="Gaussian depth noise per pixel, mm",
)
@click.option(
    "--holes",
    type=click.FloatRange(min=0.0, max=1.0, max_open=True),
    default=0.0,
    show_default=True,
    help="fraction of each map without a value (blobs)",
)
@click.option(
    "--reliability",
    type=click.FloatRange(min=0.0, max=1.0, min_open=True),
    default=0.9,
    show_default=True,
    help="reliability of every pixel with a value",
)
@click.option("--seed", type=int, default=0, show_default=True, help="seed of the noise and holes")
def synth_prior_cmd(
    mirror_dir: Path,
    manifests: tuple[Path, ...],
    store: Path,
    out_dir: Path,
    noise_mm: float,
    holes: float,
    reliability: float,
    seed: int,
) -> None:
    """Write a depth prior (docs/models.md, "Depth prior") for a synthetic mirror.

    Renders the frames of the manifests' rows again (the renderer knows the true depth),
    adds --noise-mm and --holes, and writes the prior into --out at the videos' size with
    their intrinsics, for `use_aux_candidate_logits` with `depth_prior_path = --out`.
    Prints a JSON summary.
    """
    from show3d_kit.data.schema import read_manifest
    from show3d_kit.data.synth.prior import PriorSpec, write_synth_prior

    frames = [read_manifest(p, ("train", "eval", "clean", "raw")) for p in manifests]
    spec = PriorSpec(out_dir, noise_mm, holes, reliability, seed)
    (summary,) = write_synth_prior(mirror_dir, frames, store, [spec])
    click.echo(strict_json.dumps(summary, indent=1))


COMMANDS.append(synth_prior_cmd)
