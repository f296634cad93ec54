"""CLI commands of the submission area: ensemble, package, validate."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from show3d_kit.cli.leaderboard import db_option, open_for_package, record_package
from show3d_kit.exit_codes import CHECK_FAILED


@click.command("ensemble", short_help="Average prediction files per sample and hand.")
@click.argument("inputs", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option(
    "--input-weights",
    "weights",
    default=None,
    help="Comma-separated weights, one per input [default: equal].",
)
@click.option(
    "--out",
    required=True,
    type=click.Path(path_type=Path),
    help="Prediction .npz to write (atomically).",
)
def ensemble_cmd(inputs: tuple[Path, ...], weights: str | None, out: Path) -> None:
    """Average INPUTS (.npz, predictions.jsonl or .zip) per sample and hand with weights;
    aligned by sample_id; writes a .npz recording the inputs (paths, sha256, weights)."""
    from show3d_kit.submission.ensemble import ensemble_files, parse_weights

    preds = ensemble_files(list(inputs), out, parse_weights(weights, len(inputs)))
    click.echo(f"wrote {out}: ensemble of {len(inputs)} files, {len(preds)} samples")


@click.command("package", short_help="Check predictions and write the official submission zip.")
@click.argument("predictions", type=click.Path(path_type=Path))
@click.option(
    "--manifest",
    required=True,
    type=click.Path(path_type=Path),
    help="The test manifest (official .jsonl, or a parquet manifest).",
)
@click.option(
    "--out",
    required=True,
    type=click.Path(path_type=Path),
    help="submissions/NAME.zip to write; NAME.json is written beside it.",
)
@click.option(
    "--view-mode",
    type=click.Choice(["multi-view", "single-view"]),
    default="multi-view",
    show_default=True,
    help="Declared view mode (single-view: headset0 only).",
)
@click.option(
    "--external-data/--no-external-data",
    default=False,
    show_default=True,
    help="Declare external training data.",
)
@click.option("--force", is_flag=True, help="Replace an existing NAME.zip / NAME.json.")
@db_option(default_if_exists=True)
def package_cmd(
    predictions: Path,
    manifest: Path,
    out: Path,
    view_mode: str,
    external_data: bool,
    force: bool,
    db: str | None,
) -> None:
    """Check PREDICTIONS (.npz, predictions.jsonl or .zip) against the manifest (every frame, both hands, finite, nothing
    extra; all problems listed at once) and write the official submission zip
    (predictions.jsonl at its root) plus a report NAME.json."""
    from show3d_kit.submission.package import format_report, package
    from show3d_kit.submission.problems import ProblemsError

    database = open_for_package(db)
    try:
        report = package(
            predictions,
            manifest,
            out,
            view_mode=view_mode,
            external_data=external_data,
            force=force,
        )
    except BaseException as err:
        if database is not None:
            database.close()
        if not isinstance(err, ProblemsError):
            raise
        for line in err.problems.lines():
            click.echo(f"problem: {line}", err=True)
        click.echo(
            f"error: {predictions}: refusing to package: {err.problems.count()} problem(s); nothing written",
            err=True,
        )
        sys.exit(2)
    click.echo(format_report(report), nl=False)
    if database is not None:
        click.echo(record_package(database, report))


@click.command("validate", short_help="List every problem of a submission against the manifest.")
@click.argument("submission", type=click.Path(path_type=Path))
@click.option(
    "--manifest",
    required=True,
    type=click.Path(path_type=Path),
    help="The test manifest (official .jsonl, or parquet).",
)
@click.option(
    "--allow-incomplete",
    is_flag=True,
    help="A missing frame or null hand is a warning, not a problem.",
)
@click.option(
    "--all",
    "show_all",
    is_flag=True,
    help="Print every problem on its own line (default: one line per kind).",
)
@click.option(
    "--json",
    "json_out",
    type=click.Path(path_type=Path),
    default=None,
    help="Write the full check report here.",
)
def validate_cmd(
    submission: Path, manifest: Path, allow_incomplete: bool, show_all: bool, json_out: Path | None
) -> None:
    """Check a submission .zip or predictions.jsonl against the manifest and list every
    problem at once. Exit 0 when it is valid, 1 when it is not (or cannot be read), 2 on bad
    input (the manifest)."""
    from show3d_kit.atomic import write_json
    from show3d_kit.submission.validate import validate_submission

    report = validate_submission(submission, manifest, require_complete=not allow_incomplete)
    if json_out is not None:
        write_json(json_out, report)
    for line in report["warnings"]:
        click.echo(f"warning: {line}", err=True)
    if show_all:
        for kind, examples in report["problems_all"].items():
            for ex in examples:
                click.echo(
                    f"problem: {kind}: {ex}"
                    if kind != "bad line" and kind != "unreadable"
                    else f"problem: {ex}",
                    err=True,
                )
    else:
        for line in report["problems"]:
            click.echo(f"problem: {line}", err=True)
    if not report["valid"]:
        click.echo(f"error: {submission}: INVALID, {report['problem_count']} problem(s)", err=True)
        sys.exit(CHECK_FAILED)
    click.echo(
        f"{submission}: valid ({report['rows']} rows for {report['frames']} manifest frames)"
    )


COMMANDS: list[click.Command] = [ensemble_cmd, package_cmd, validate_cmd]
