"""CLI commands of the evaluation area: evaluate, labels, baseline."""

from __future__ import annotations

from pathlib import Path

import click

from show3d_kit.cli.leaderboard import DEFAULT_DB, db_option, record_scored, resolve_db
from show3d_kit.errors import KitError


def _parse_by(text: str) -> tuple[str, ...]:
    from show3d_kit.evaluation.breakdowns import BREAKDOWNS

    if text.strip().lower() in ("", "none"):
        return ()
    parts = tuple(p.strip() for p in text.split(",") if p.strip())
    for p in parts:
        if p not in BREAKDOWNS:
            raise KitError(
                f"--by: unknown breakdown {p!r}; expected some of {', '.join(BREAKDOWNS)} or none"
            )
    return parts


@click.command("evaluate", short_help="Score PRED against the labels with the official metrics.")
@click.argument("pred", type=click.Path(path_type=Path))
@click.option(
    "--labels",
    "labels",
    required=True,
    type=click.Path(path_type=Path),
    help="Reference labels: a labelled parquet manifest (raw, clean, train, eval) or a labels.jsonl.",
)
@click.option(
    "--manifest",
    type=click.Path(path_type=Path),
    default=None,
    help="With --strict: test manifest (.jsonl or parquet) of frames known without a target (labels.jsonl lists only frames with one).",
)
@click.option(
    "--strict",
    is_flag=True,
    help="Refuse a prediction whose sample_id has no label (default: ignore it, as the official evaluator does).",
)
@click.option(
    "--subjects",
    default=None,
    help="Comma-separated subjects: score only their labels (the official script's --subjects).",
)
@click.option(
    "--json",
    "json_out",
    type=click.Path(path_type=Path),
    default=None,
    help="Write the metrics JSON here (atomically).",
)
@click.option(
    "--by",
    "by",
    default="object,subject,joint",
    show_default=True,
    help="Breakdowns to compute and print: some of object,subject,joint, or none.",
)
@click.option(
    "--record",
    "record",
    default=None,
    metavar="NAME",
    help="Also record the score on the leaderboard (--db) as NAME (docs/leaderboard.md).",
)
@db_option()
def evaluate_cmd(
    pred: Path,
    labels: Path,
    manifest: Path | None,
    strict: bool,
    subjects: str | None,
    json_out: Path | None,
    by: str,
    record: str | None,
    db: str | None,
) -> None:
    """Score PRED (prediction .npz, predictions.jsonl or submission .zip) against the labels
    with the official metrics (ADE, acc@10/50/100mm, recall per field; the paper's columns;
    temporal ACC; breakdowns). Predictions without a label are ignored and counted, as the
    official evaluator does. Prints a table; --json writes the metrics; --record NAME keeps
    the score on the local leaderboard."""
    from show3d_kit.atomic import write_json
    from show3d_kit.evaluation.evaluate import evaluate, format_table

    chosen = tuple(s.strip() for s in subjects.split(",") if s.strip()) if subjects else None
    entry = None
    if record is not None:
        from show3d_kit.leaderboard.record import score_entry

        if chosen:
            raise KitError("--record scores on the whole labels file: leave out --subjects")
        result, entry = score_entry(
            record, pred, labels, by=_parse_by(by), manifest=manifest, strict=strict
        )
    else:
        result = evaluate(
            pred, labels, by=_parse_by(by), manifest=manifest, strict=strict, subjects=chosen
        )
    # recorded before anything is printed: a refused database is the one line on stderr
    recorded = None if entry is None else record_scored(resolve_db(db) or DEFAULT_DB, entry)
    if result["ignored_predictions"]:
        click.echo(
            f"note: ignored {result['ignored_predictions']} of {result['num_samples']} predictions "
            f"whose sample_id has no label to score in {labels} (frames without a target"
            f"{' or of other subjects' if chosen else ''}; as the official evaluator does; "
            "--strict refuses them)",
            err=True,
        )
    click.echo(format_table(result), nl=False)
    if json_out is not None:
        write_json(json_out, result, default=str)
        click.echo(f"wrote {json_out}")
    if recorded is not None:
        click.echo(recorded)


@click.command("labels", short_help="Write the official labels.jsonl of a labelled MANIFEST.")
@click.argument("manifest", type=click.Path(path_type=Path))
@click.option(
    "--out",
    required=True,
    type=click.Path(path_type=Path),
    help="labels.jsonl to write (atomically).",
)
def labels_cmd(manifest: Path, out: Path) -> None:
    """Read a labelled parquet MANIFEST; write the official reference labels (labels.jsonl):
    one line per frame with a target, null for a hand without one, numbers that round-trip."""
    from show3d_kit.evaluation.reference_labels import write_labels

    counts = write_labels(manifest, out)
    click.echo(
        f"wrote {out}: {counts['frames']} frames, {counts['left_targets']} left and {counts['right_targets']} right targets"
    )


@click.command("baseline", short_help="Write a reference predictor's predictions (a floor).")
@click.option(
    "--kind",
    type=click.Choice(["zeros", "train-mean"]),
    required=True,
    help="zeros, or the per-hand per-joint mean training field.",
)
@click.option(
    "--train",
    "train",
    type=click.Path(path_type=Path),
    default=None,
    help="Training manifest (parquet with labels); needed by train-mean.",
)
@click.option(
    "--manifest",
    required=True,
    type=click.Path(path_type=Path),
    help="Frames to predict: test manifest .jsonl or any parquet manifest.",
)
@click.option(
    "--out",
    required=True,
    type=click.Path(path_type=Path),
    help="Prediction .npz to write (atomically).",
)
def baseline_cmd(kind: str, train: Path | None, manifest: Path, out: Path) -> None:
    """Write a reference predictor's predictions (both hands, every frame of MANIFEST) to a .npz."""
    from show3d_kit.evaluation.baselines import write_baseline

    preds = write_baseline(kind, manifest, out, train)
    click.echo(f"wrote {out}: {kind} baseline for {len(preds)} frames")


COMMANDS: list[click.Command] = [evaluate_cmd, labels_cmd, baseline_cmd]
