"""CLI commands of the data area: ingest and extract."""

from __future__ import annotations

from pathlib import Path

import click

from show3d_kit.cli.shared.params import (
    MAX_SIDE_PX,
    POSITIVE_FLOAT,
    POSITIVE_INT,
    STORE_SIZE_PX,
)
from show3d_kit.constants import (
    DEFAULT_VIEW_RULE,
    STORE_FORMATS,
    TEMPORAL_WINDOW,
    VIEW_RULES,
    WINDOW_STRIDE_FRAMES,
)


@click.command("ingest", short_help="Read a mirror and its manifest into raw.parquet.")
@click.option(
    "--root",
    required=True,
    type=click.Path(path_type=Path),
    help="The SHOW3D mirror (reads scenes/, object_pose/v1/, hand_pose/v2/).",
)
@click.option(
    "--manifest",
    required=True,
    type=click.Path(path_type=Path),
    help="Official train manifest (recordings) or test manifest (frames), .jsonl.",
)
@click.option(
    "--fps",
    type=POSITIVE_FLOAT,
    default=10.0,
    show_default=True,
    help="Sampling rate for a recordings manifest: every (60/fps)-th frame.",
)
@click.option(
    "--out",
    required=True,
    type=click.Path(path_type=Path),
    help="raw.parquet to write (atomically).",
)
@click.option(
    "--meshes",
    "meshes_dir",
    type=click.Path(path_type=Path),
    default=None,
    help="Folder of <alias>.glb object meshes [default: MIRROR/objects].",
)
@click.option(
    "--view-rule",
    type=click.Choice(VIEW_RULES),
    default=DEFAULT_VIEW_RULE,
    show_default=True,
    help="Which views' is_synthesized flags remove a frame's targets (headset0: the starter kit's labels.jsonl rule).",
)
def ingest_cmd(
    root: Path, manifest: Path, fps: float, out: Path, meshes_dir: Path | None, view_rule: str
) -> None:
    """Read a mirror and a manifest; write raw.parquet: one row per sampled frame with
    calibration, annotations and labels by the official rule (nearest posed mesh vertex)."""
    from show3d_kit.data.ingest import ingest

    summary = ingest(root, manifest, out, fps=fps, meshes_dir=meshes_dir, view_rule=view_rule)
    click.echo(f"wrote {out}")
    for line in summary.lines():
        click.echo("  " + line)


@click.command("extract", short_help="Decode the videos once into a random-access frame store.")
@click.option(
    "--manifest",
    required=True,
    type=click.Path(path_type=Path),
    help="A kit manifest (raw, clean, train or eval parquet).",
)
@click.option(
    "--out",
    "store",
    required=True,
    type=click.Path(path_type=Path),
    help="The frame store folder to write (STORE/store.json, STORE/<subject>/<scene>/*.npy).",
)
@click.option(
    "--root",
    type=click.Path(path_type=Path),
    default=None,
    help="The mirror [default: the one the manifest was ingested from].",
)
@click.option(
    "--window",
    type=POSITIVE_INT,
    default=TEMPORAL_WINDOW,
    show_default=True,
    help="Frames per temporal window (target in the middle).",
)
@click.option(
    "--stride",
    type=POSITIVE_INT,
    default=WINDOW_STRIDE_FRAMES,
    show_default=True,
    help="Frames of the 60 fps video between window frames.",
)
@click.option(
    "--max-side",
    type=MAX_SIDE_PX,
    default=256,
    show_default=True,
    help="Longest side of stored frames in px, the aspect kept (0: native size).",
)
@click.option(
    "--size",
    "size_px",
    type=STORE_SIZE_PX,
    default=None,
    help="Stored frames' exact WxH instead of --max-side (the aspect not kept). Full scale:"
    " 512x512, the models' input, so the loader never resizes (pipelines/store.toml).",
)
@click.option(
    "--format",
    "store_format",
    type=click.Choice(STORE_FORMATS),
    default="npy",
    show_default=True,
    help="npy: plain uint8, memory-mapped; png: lossless compact; jpeg: visually lossless compact (q95).",
)
@click.option(
    "--workers",
    type=POSITIVE_INT,
    default=1,
    show_default=True,
    help="Recordings decoded in parallel.",
)
@click.option(
    "--shard",
    default="0/1",
    show_default=True,
    help="i/n: extract every n-th recording starting at i.",
)
def extract_cmd(
    manifest: Path,
    store: Path,
    root: Path | None,
    window: int,
    stride: int,
    max_side: int,
    size_px: tuple[int, int] | None,
    store_format: str,
    workers: int,
    shard: str,
) -> None:
    """Decode each video once, sequentially, into a random-access frame store holding
    every row's target frame and temporal neighbours in both views. Resumable; prints the
    projected size first and refuses a store that will not fit on its disk."""
    from show3d_kit.data.extract import ExtractRequest, extract, parse_shard

    given = click.get_current_context().get_parameter_source("max_side")
    if size_px is not None and given is not click.core.ParameterSource.DEFAULT:
        raise click.UsageError("give --size or --max-side, not both")
    request = ExtractRequest(
        manifest,
        store,
        root=root,
        window=window,
        stride=stride,
        max_side=max_side or None,
        size_px=size_px,
        store_format=store_format,
        workers=workers,
        shard=parse_shard(shard),
    )
    counts = extract(request, announce=click.echo)
    click.echo(
        f"store {store}: {counts['extracted']} recordings extracted ({counts['redone']} of them redone), "
        f"{counts['skipped']} already there, "
        f"{counts['frames_per_view']} frames per view"
    )


COMMANDS: list[click.Command] = [ingest_cmd, extract_cmd]
