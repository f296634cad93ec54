"""CLI commands of the report area."""

from __future__ import annotations

from pathlib import Path

import click

from show3d_kit.cli.shared.params import NON_NEGATIVE_INT
from show3d_kit.errors import KitError
from show3d_kit.report.defaults import DEFAULT_FRAMES, DEFAULT_SEED


@click.command("report", short_help="Write the HTML report: tables, error plots, overlays.")
@click.option(
    "--results",
    "results_dir",
    required=True,
    type=click.Path(path_type=Path),
    help="RESULTS_DIR of `train-all`: ablation.csv, ablation.md and the variants' prediction .npz files.",
)
@click.option(
    "--eval",
    "eval_manifest",
    required=True,
    type=click.Path(path_type=Path),
    help="The evaluation manifest (split/eval.parquet): labels, landmarks, calibration.",
)
@click.option(
    "--store", required=True, type=click.Path(path_type=Path), help="The frame store (`extract`)."
)
@click.option(
    "--out",
    "out_dir",
    required=True,
    type=click.Path(path_type=Path),
    help="REPORT_DIR to write (replaced whole, atomically).",
)
@click.option(
    "--pred",
    "preds",
    multiple=True,
    metavar="NAME=PATH",
    help="Add a prediction file, or replace the discovered one named NAME (repeatable).",
)
@click.option(
    "--frames",
    default=DEFAULT_FRAMES,
    show_default=True,
    type=NON_NEGATIVE_INT,
    help="Evaluation frames (both hands labelled) to draw overlays of, per variant.",
)
@click.option(
    "--seed",
    default=DEFAULT_SEED,
    show_default=True,
    type=int,
    help="Seed of the overlay frame choice.",
)
@click.option(
    "--leaderboard",
    "leaderboard",
    default=None,
    metavar="FILE|URL",
    help="A leaderboard database: its entries on --eval go to leaderboard.html, linked from the page.",
)
def report_cmd(
    results_dir: Path,
    eval_manifest: Path,
    store: Path,
    out_dir: Path,
    preds: tuple[str, ...],
    frames: int,
    seed: int,
    leaderboard: str | None,
) -> None:
    """Write an HTML report of the ablation: tables, error plots and overlays.

    Reads RESULTS_DIR/ablation.csv (and .md), every show3d-kit prediction .npz
    below RESULTS_DIR (named by its metadata's variant) plus --pred ones, the
    evaluation manifest and the frame store. Writes REPORT_DIR/index.html with
    the table recomputed on EVAL, the per-joint error CDF, ADE per joint and per
    object (PNG + JSON of the numbers), and overlay PNGs of true (green) against
    predicted (magenta) fields in both views.
    """
    # The report's libraries (pandas, matplotlib, cv2) load here, not for every command.
    from show3d_kit.report.inputs import parse_pred_option
    from show3d_kit.report.report import make_report

    explicit: dict[str, Path] = {}
    for text in preds:
        name, path = parse_pred_option(text)
        if name in explicit:
            raise KitError(f"--pred names {name!r} twice ({explicit[name]} and {path})")
        explicit[name] = path
    board_page = None if leaderboard is None else _board_page(leaderboard, eval_manifest, out_dir)
    index = make_report(
        results_dir,
        eval_manifest,
        store,
        out_dir,
        explicit,
        frames=frames,
        seed=seed,
        leaderboard_html=board_page,
    )
    click.echo(str(index))


def _board_page(target: str, labels: Path, out_dir: Path) -> str:
    """The leaderboard page (``leaderboard show --html``) of the database on ``labels``."""
    from show3d_kit.leaderboard.board import show
    from show3d_kit.leaderboard.page import board_html
    from show3d_kit.leaderboard.schema import open_leaderboard

    db = open_leaderboard(target, create=False)
    try:
        return board_html(show(db, labels), out_dir)
    finally:
        db.close()


COMMANDS: list[click.Command] = [report_cmd]
