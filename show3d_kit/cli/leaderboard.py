"""CLI commands of the leaderboard area: ``leaderboard add``, ``show``, ``server``, and the
``--db`` option that ``evaluate --record`` and ``package`` share (docs/leaderboard.md)."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import click

F = TypeVar("F", bound=Callable[..., Any])

#: The database when no --db is given: a SQLite file in the current folder (where the
#: Make targets write their results); SHOW3D_KIT_DB names another file or a PostgreSQL URL.
DEFAULT_DB = "leaderboard.sqlite"
DB_ENV = "SHOW3D_KIT_DB"


def db_option(*, default_if_exists: bool = False) -> Callable[[F], F]:
    """``--db``: a SQLite file or a ``postgresql://`` URL (env ``SHOW3D_KIT_DB``)."""
    if default_if_exists:
        text = (
            f"Leaderboard database to record the zip in: a SQLite file or a postgresql:// URL "
            f"(env {DB_ENV}) [default: ./{DEFAULT_DB} when it exists, else none]."
        )
    else:
        text = (
            f"Leaderboard database: a SQLite file or a postgresql:// URL (env {DB_ENV}) "
            f"[default: ./{DEFAULT_DB}]."
        )
    return click.option("--db", "db", default=None, metavar="FILE|URL", help=text)


def resolve_db(value: str | None, *, only_if_exists: bool = False) -> str | None:
    """The --db in force: the option, else the environment, else the default file (with
    ``only_if_exists``, None when that file does not exist)."""
    chosen = value or os.environ.get(DB_ENV) or None
    if chosen:
        return chosen
    if only_if_exists and not Path(DEFAULT_DB).is_file():
        return None
    return DEFAULT_DB


def record_scored(db_target: str, entry: Any) -> str:
    """Record a built entry; the line to print."""
    from show3d_kit.leaderboard.record import record_entry
    from show3d_kit.leaderboard.schema import open_leaderboard

    db = open_leaderboard(db_target, create=True)
    try:
        done = record_entry(db, entry)
    finally:
        db.close()
    if done.new:
        return f"recorded {done.name!r} (entry {done.entry_id}) in {db.name}"
    return (
        f"already recorded: the same predictions on the same labels are entry {done.entry_id} "
        f"{done.name!r} in {db.name} (one entry; nothing added)"
    )


@click.group("leaderboard", short_help="Keep every score; rank them with paired intervals.")
def leaderboard_group() -> None:
    """The local leaderboard: every scored prediction file kept in a database (SQLite, or
    PostgreSQL), ranked by mean ADE with paired intervals, local against server."""


@leaderboard_group.command("add", short_help="Score PRED on the labels and record it.")
@click.argument("pred", type=click.Path(path_type=Path))
@click.option(
    "--labels",
    required=True,
    type=click.Path(path_type=Path),
    help="Reference labels: a labelled parquet manifest or a labels.jsonl.",
)
@click.option("--name", required=True, help="The entry's name on the leaderboard.")
@db_option()
def add_cmd(pred: Path, labels: Path, name: str, db: str | None) -> None:
    """Score PRED (.npz, predictions.jsonl or .zip) on the labels and record it (as
    `evaluate PRED --labels L --record NAME`, without the table). The same predictions on
    the same labels are one entry."""
    from show3d_kit.leaderboard.record import score_entry

    result, entry = score_entry(name, pred, labels)
    line = record_scored(resolve_db(db) or DEFAULT_DB, entry)
    ade = result["mean_ade_mm"]
    click.echo(f"{pred}: mean ADE {'-' if ade is None else f'{ade:.3f}'} mm")
    click.echo(line)


@leaderboard_group.command("show", short_help="Rank the entries on the labels by mean ADE.")
@click.option(
    "--labels",
    required=True,
    type=click.Path(path_type=Path),
    help="The labels whose entries to rank (its sha256 now: a changed file is other labels).",
)
@db_option()
@click.option(
    "--by",
    type=click.Choice(["clip", "recording"]),
    default=None,
    help="Groups of the bootstrap [default: clips when the labels carry them, else recordings].",
)
@click.option(
    "--n-boot", default=None, type=int, help="Bootstrap resamples [default: compare's 2000]."
)
@click.option("--seed", default=0, show_default=True, type=int, help="Seed of the bootstrap.")
@click.option(
    "--json",
    "json_out",
    type=click.Path(path_type=Path),
    default=None,
    help="Write the leaderboard as JSON here (atomically).",
)
@click.option(
    "--html",
    "html_out",
    type=click.Path(path_type=Path),
    default=None,
    help="Write the leaderboard page (HTML) here (atomically).",
)
def show_cmd(
    labels: Path,
    db: str | None,
    by: str | None,
    n_boot: int | None,
    seed: int,
    json_out: Path | None,
    html_out: Path | None,
) -> None:
    """Rank the entries recorded on the labels by mean ADE: ΔADE against the best with its
    BCa 95 % interval and sign-flip p (from the stored group sums: what `compare` gives),
    Acc@10, recall, and the server's numbers beside the local ones."""
    from show3d_kit.atomic import write_json, write_text_atomic
    from show3d_kit.leaderboard.board import show
    from show3d_kit.leaderboard.page import board_html, format_board
    from show3d_kit.leaderboard.schema import open_leaderboard
    from show3d_kit.paths import check_distinct

    outs = [(f, p) for f, p in (("--json", json_out), ("--html", html_out)) if p is not None]
    check_distinct([("--labels", labels)], outs)
    database = open_leaderboard(resolve_db(db) or DEFAULT_DB, create=False)
    try:
        board = show(database, labels, by=by, n_boot=n_boot, seed=seed)
    finally:
        database.close()
    click.echo(format_board(board), nl=False)
    if json_out is not None:
        write_json(json_out, board, default=str)
        click.echo(f"wrote {json_out}")
    if html_out is not None:
        write_text_atomic(html_out, board_html(board, html_out.parent))
        click.echo(f"wrote {html_out}")


@leaderboard_group.command("server", short_help="Store the challenge server's numbers for ZIP.")
@click.argument("zip_path", metavar="ZIP", type=click.Path(path_type=Path))
@click.option(
    "--mean-ade", "mean_ade", required=True, type=float, help="The server's mean ADE for ZIP, mm."
)
@click.option("--acc10", "acc10", default=None, type=float, help="The server's Acc@10 for ZIP, %.")
@db_option()
def server_cmd(zip_path: Path, mean_ade: float, acc10: float | None, db: str | None) -> None:
    """Store the challenge server's numbers for ZIP (a submission `package` wrote), against
    the entries of the predictions it was packaged from; a later call replaces them."""
    from show3d_kit.leaderboard.schema import open_leaderboard
    from show3d_kit.leaderboard.server import record_server_score

    database = open_leaderboard(resolve_db(db) or DEFAULT_DB, create=False)
    try:
        sha, names = record_server_score(database, zip_path, mean_ade, acc10)
    finally:
        database.close()
    click.echo(
        f"recorded server mean ADE {mean_ade:.3f} mm for {zip_path} (sha256 {sha[:12]}), "
        f"the predictions of {', '.join(repr(n) for n in names)}"
    )


def open_for_package(db: str | None) -> Any:
    """Before ``package`` writes: the database to record the zip in (None: no --db given and
    none at the default path), opened first so that a bad one stops the command early."""
    from show3d_kit.leaderboard.schema import open_leaderboard

    target = resolve_db(db, only_if_exists=True)
    return None if target is None else open_leaderboard(target, create=False)


def record_package(database: Any, report: dict[str, Any]) -> str:
    """After ``package``: record the zip's sha256 against its predictions; the line to print."""
    from show3d_kit.leaderboard.server import link_submission

    try:
        n = link_submission(
            database, report["sha256"], report["predictions"]["sha256"], report["zip"]
        )
    finally:
        database.close()
    if n == 0:
        return (
            f"leaderboard {database.name}: zip recorded, but its predictions have no entry yet "
            "(record them: `evaluate PRED --labels L --record NAME`)"
        )
    return f"leaderboard {database.name}: zip recorded against {n} entr{'y' if n == 1 else 'ies'}"


COMMANDS: list[click.Command] = [leaderboard_group]
