"""CLI commands of the cleaning area: ``clean``, ``clean-score``, ``split``, ``split-check``."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from show3d_kit.cli.shared.params import CONFIG_PATH, POSITIVE_INT
from show3d_kit.exit_codes import CHECK_FAILED

COMMANDS: list[click.Command] = []

_PATH = click.Path(path_type=Path)
_EXISTING = click.Path(exists=False, path_type=Path)


@click.command("clean", short_help="Drop geometrically inconsistent annotations from RAW.")
@click.argument("raw", type=_EXISTING)
@click.option(
    "--out", "out_clean", type=_PATH, required=True, help="clean manifest to write (kind clean)"
)
@click.option(
    "--out-rejected", type=_PATH, required=True, help="rejected rows to write (kind rejected)"
)
@click.option(
    "--config",
    "config_path",
    type=CONFIG_PATH,
    default=None,
    help="thresholds (default: pipelines/clean.toml values)",
)
@click.option(
    "--summary", "summary_path", type=_PATH, default=None, help="write the summary as JSON here"
)
@click.option(
    "--meshes",
    "meshes_dir",
    type=_PATH,
    default=None,
    help="folder of <alias>.glb meshes: check exactly that every label endpoint is a mesh vertex",
)
def clean_cmd(
    raw: Path,
    out_clean: Path,
    out_rejected: Path,
    config_path: Path | None,
    summary_path: Path | None,
    meshes_dir: Path | None,
) -> None:
    """Drop geometrically inconsistent annotations from RAW (a raw manifest).

    Reads RAW (and --config, --meshes). Writes --out (inconsistent hands'
    labels nulled, inconsistent frames dropped), --out-rejected (one row per
    rejected frame/hand with reason codes and measured values) and, with
    --summary, the counts as JSON; prints the counts as a table.
    """
    from show3d_kit.clean import clean_manifest, format_summary, load_clean_config

    summary = clean_manifest(
        raw,
        out_clean,
        out_rejected,
        load_clean_config(config_path),
        meshes_dir=meshes_dir,
        summary_path=summary_path,
    )
    click.echo(format_summary(summary))


@click.command("clean-score", short_help="Score a rejected set against a synthetic mirror's truth.")
@click.option(
    "--rejected",
    "rejected_path",
    type=_EXISTING,
    required=True,
    help="rejected manifest (from clean)",
)
@click.option(
    "--truth",
    "truth_path",
    type=_EXISTING,
    required=True,
    help="synth_truth.json of a synthetic mirror",
)
@click.option(
    "--raw",
    "raw_path",
    type=_EXISTING,
    default=None,
    help="raw manifest: count only truth frames it holds",
)
@click.option(
    "--json", "json_path", type=_PATH, default=None, help="also write the scores as JSON here"
)
@click.option(
    "--min-precision",
    type=click.FloatRange(0, 1),
    default=None,
    help="exit 1 if the precision is below this",
)
@click.option(
    "--min-recall",
    type=click.FloatRange(0, 1),
    default=None,
    help="exit 1 if the recall is below this",
)
def clean_score_cmd(
    rejected_path: Path,
    truth_path: Path,
    raw_path: Path | None,
    json_path: Path | None,
    min_precision: float | None,
    min_recall: float | None,
) -> None:
    """Score a rejected set against a synthetic mirror's planted inconsistencies.

    Reads --rejected, --truth (and --raw). Prints precision (rejected rows that
    match a planted entry) and recall (planted entries found), per kind and per
    reason. Exits 1 when a score is below --min-precision / --min-recall, else 0.
    """
    from show3d_kit.atomic import write_json
    from show3d_kit.clean import format_score, score_rejected

    score = score_rejected(rejected_path, truth_path, raw_path)
    click.echo(format_score(score))
    if json_path is not None:
        write_json(json_path, score.as_dict())
    below = [
        f"{name} {value:.4f} < {floor:g}"
        for name, value, floor in (
            ("precision", score.precision, min_precision),
            ("recall", score.recall, min_recall),
        )
        if floor is not None and value < floor
    ]
    if below:
        click.echo(f"clean-score failed: {', '.join(below)}", err=True)
        sys.exit(CHECK_FAILED)


@click.command("split", short_help="Split CLEAN into training and evaluation manifests.")
@click.argument("clean", type=_EXISTING)
@click.option(
    "--out",
    "out_dir",
    type=_PATH,
    required=True,
    help="folder for train.parquet, eval.parquet, split_report.json",
)
@click.option(
    "--config",
    "config_path",
    type=CONFIG_PATH,
    default=None,
    help="split settings (default: pipelines/split.toml values)",
)
@click.option(
    "--by",
    type=click.Choice(["clip", "subject", "object"]),
    default=None,
    help="what is held out (config: by)",
)
@click.option(
    "--holdout",
    default=None,
    help="comma-separated subjects (--by subject) or objects (--by object) to hold out",
)
@click.option(
    "--seed", type=int, default=None, help="seed of the clip / subject / object hash (config: seed)"
)
def split_cmd(
    clean: Path,
    out_dir: Path,
    config_path: Path | None,
    by: str | None,
    holdout: str | None,
    seed: int | None,
) -> None:
    """Split CLEAN (a clean manifest, from `show3d-kit clean`) into training and evaluation sets.

    Reads CLEAN (and --config). Writes OUT/train.parquet and
    OUT/eval.parquet (kinds train and eval, with clip_id) and
    OUT/split_report.json; prints the counts. Clip splits drop targets whose
    temporal window reaches into a clip of the other side.
    """
    from show3d_kit.clean.split import format_report, load_split_config, split_manifest

    overrides: dict[str, object] = {}
    if by is not None:
        overrides["by"] = by
    if holdout is not None:
        overrides["holdout"] = [h.strip() for h in holdout.split(",") if h.strip()]
    if seed is not None:
        overrides["seed"] = seed
    report = split_manifest(clean, out_dir, load_split_config(config_path, overrides))
    click.echo(format_report(report))


@click.command("split-check", short_help="Prove that TRAIN and EVAL do not overlap.")
@click.argument("train", type=_EXISTING)
@click.argument("eval_", metavar="EVAL", type=_EXISTING)
@click.option(
    "--stride",
    type=POSITIVE_INT,
    default=None,
    help="temporal window stride in 60 fps frames (default: the one recorded by split)",
)
def split_check_cmd(train: Path, eval_: Path, stride: int | None) -> None:
    """Prove that TRAIN and EVAL do not overlap.

    Reads TRAIN and EVAL (kinds train and eval). No shared sample or clip; for
    clip splits no training window frame inside an evaluation clip's frames or
    their window neighbours; for subject / object splits no shared subject /
    object. Prints every problem and exits 1 if there is any, else 0.
    """
    from show3d_kit.clean.split import check_split

    problems = check_split(train, eval_, stride_frames=stride)
    if problems:
        for p in problems:
            click.echo(p)
        click.echo(f"{len(problems)} problem(s)", err=True)
        sys.exit(CHECK_FAILED)
    click.echo("split ok: no overlap")


COMMANDS.extend([clean_cmd, clean_score_cmd, split_cmd, split_check_cmd])
