"""The leaderboard's schema: its version, its migrations, and the refusal of a newer one.

``schema_version`` holds one row, the version of the tables. :data:`MIGRATIONS` lists, for
each version, the statements that bring the version before it there (version 1 from an
empty database); :func:`ensure_schema` applies the missing ones in one transaction, so two
processes opening a new database at once create it once. A database of a version newer
than this kit knows is refused in one line (an older kit must not write into it).

Tables (version 1):

- ``labels``: one row per labels file *content* (sha256), the path it was last seen at and
  its size; a file changed in place is another row, so its entries never mix.
- ``entries``: one row per (predictions sha256, labels sha256): name, time, paths, the
  provenance the prediction file carries (JSON text), the predicted-targets sha256 (two
  entries with the same one are paired on the same targets) and the headline metrics.
- ``metrics``: every official metric of an entry (name, value; null where not finite).
- ``group_sums``: per entry, grouping (``clip``, ``recording``), hand and group, the error
  sum (mm) and the joint count: what the paired bootstrap reads.
- ``submissions``: a zip's sha256 and the predictions sha256 it was packaged from.
- ``server_scores``: the challenge server's numbers for a zip.
"""

from __future__ import annotations

from pathlib import Path

from show3d_kit.errors import KitError
from show3d_kit.leaderboard.db import Database, connect, is_postgres_url

_V1: tuple[str, ...] = (
    """CREATE TABLE labels (
        labels_sha256 TEXT PRIMARY KEY,
        path TEXT NOT NULL,
        num_labels BIGINT NOT NULL,
        first_seen_utc TEXT NOT NULL
    )""",
    """CREATE TABLE entries (
        entry_id TEXT PRIMARY KEY,
        name TEXT NOT NULL,
        recorded_utc TEXT NOT NULL,
        predictions_sha256 TEXT NOT NULL,
        labels_sha256 TEXT NOT NULL REFERENCES labels (labels_sha256),
        predictions_path TEXT NOT NULL,
        labels_path TEXT NOT NULL,
        provenance TEXT NOT NULL,
        targets_sha256 TEXT NOT NULL,
        left_ade_mm DOUBLE PRECISION,
        right_ade_mm DOUBLE PRECISION,
        mean_ade_mm DOUBLE PRECISION,
        acc10_percent DOUBLE PRECISION,
        mean_recall DOUBLE PRECISION,
        UNIQUE (predictions_sha256, labels_sha256)
    )""",
    """CREATE TABLE metrics (
        entry_id TEXT NOT NULL REFERENCES entries (entry_id),
        metric TEXT NOT NULL,
        value DOUBLE PRECISION,
        PRIMARY KEY (entry_id, metric)
    )""",
    """CREATE TABLE group_sums (
        entry_id TEXT NOT NULL REFERENCES entries (entry_id),
        grouping TEXT NOT NULL,
        hand TEXT NOT NULL,
        group_index BIGINT NOT NULL,
        group_name TEXT NOT NULL,
        error_sum_mm DOUBLE PRECISION NOT NULL,
        num_joints DOUBLE PRECISION NOT NULL,
        PRIMARY KEY (entry_id, grouping, hand, group_index)
    )""",
    """CREATE TABLE submissions (
        zip_sha256 TEXT PRIMARY KEY,
        predictions_sha256 TEXT NOT NULL,
        zip_path TEXT NOT NULL,
        packaged_utc TEXT NOT NULL
    )""",
    """CREATE TABLE server_scores (
        zip_sha256 TEXT PRIMARY KEY REFERENCES submissions (zip_sha256),
        mean_ade_mm DOUBLE PRECISION NOT NULL,
        acc10_percent DOUBLE PRECISION,
        recorded_utc TEXT NOT NULL
    )""",
    "CREATE INDEX entries_by_labels ON entries (labels_sha256)",
    "CREATE INDEX submissions_by_predictions ON submissions (predictions_sha256)",
)

#: ``MIGRATIONS[v - 1]``: the statements from version ``v - 1`` to ``v``.
MIGRATIONS: tuple[tuple[str, ...], ...] = (_V1,)
SCHEMA_VERSION = len(MIGRATIONS)


def _has_version_table(db: Database) -> bool:
    if db.engine == "sqlite":
        rows = db.execute(
            "SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = 'schema_version'"
        )
    else:
        rows = db.execute("SELECT 1 FROM pg_tables WHERE tablename = 'schema_version'")
    return bool(rows)


def _version(db: Database) -> int:
    if not _has_version_table(db):
        return 0
    rows = db.execute("SELECT version FROM schema_version")
    if len(rows) != 1:
        raise KitError(
            f"schema_version holds {len(rows)} rows, expected one: not a leaderboard database",
            path=db.name,
        )
    return int(rows[0][0])


def _refuse_newer(db: Database, version: int) -> None:
    if version > SCHEMA_VERSION:
        raise KitError(
            f"leaderboard schema version {version} is newer than this kit's {SCHEMA_VERSION}: "
            "upgrade show3d-kit to read or write it",
            path=db.name,
        )


def ensure_schema(db: Database) -> int:
    """Bring ``db`` to :data:`SCHEMA_VERSION` (creating it when new); the version it had."""
    current = _version(db)
    _refuse_newer(db, current)
    if current == SCHEMA_VERSION:
        return current  # up to date: no write lock taken
    with db.transaction():
        before = _version(db)
        _refuse_newer(db, before)
        if before == 0:
            db.execute("CREATE TABLE schema_version (version BIGINT NOT NULL)")
            db.execute("INSERT INTO schema_version (version) VALUES (0)")
        for version in range(before + 1, SCHEMA_VERSION + 1):
            for statement in MIGRATIONS[version - 1]:
                db.execute(statement)
            db.execute("UPDATE schema_version SET version = ?", (version,))
    return before


def open_leaderboard(target: str | Path, *, create: bool) -> Database:
    """The leaderboard at ``target`` (a SQLite file or a PostgreSQL URL), its schema current.
    ``create=False``: a SQLite file that does not exist is refused, not created."""
    if not create and not is_postgres_url(target) and not Path(target).is_file():
        raise KitError(
            "no leaderboard database here (record an entry first: `evaluate ... --record NAME` "
            "or `leaderboard add`; or name one with --db)",
            path=target,
        )
    db = connect(target)
    try:
        ensure_schema(db)
    except BaseException:
        db.close()
        raise
    return db
