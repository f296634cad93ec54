"""One database layer over SQLite (the standard library's ``sqlite3``) and PostgreSQL
(``psycopg``, the ``postgres`` extra): the same SQL, the same transactions, for both.

Every statement of the leaderboard is written once, with ``?`` placeholders and types both
engines know (``TEXT``, ``BIGINT``, ``DOUBLE PRECISION``); this module is the only place
that knows which engine it talks to:

- SQLite: a file; WAL journal and a busy timeout, so that several processes may record at
  once (writers wait for each other, readers never block); every transaction begins with
  ``BEGIN IMMEDIATE`` (the write lock is taken first, so two writers never deadlock).
- PostgreSQL: a ``postgresql://`` URL; every transaction takes one advisory lock first,
  so that writers (and the creation of the schema) are serialised as on SQLite.

An error of the engine (a locked file past the timeout, a refused connection, a file that
is no database) becomes one :class:`~show3d_kit.errors.KitError` line naming the database.
"""

from __future__ import annotations

import contextlib
import re
import sqlite3
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from show3d_kit.errors import KitError

#: How long a writer waits for another one's transaction (SQLite's busy timeout), ms.
BUSY_TIMEOUT_MS = 60_000
#: The advisory lock key of the leaderboard's transactions on PostgreSQL ("s3dk").
PG_LOCK_KEY = 0x7333646B
POSTGRES_SCHEMES = ("postgresql://", "postgres://", "postgresql+psycopg://")


def is_postgres_url(target: str | Path) -> bool:
    return str(target).startswith(POSTGRES_SCHEMES)


def _redacted(url: str) -> str:
    """The URL without its password (it goes into error lines)."""
    return re.sub(r"(://[^:/@]+):[^@]*@", r"\1:***@", url)


class Database:
    """A connection to the leaderboard's database (:func:`connect`)."""

    def __init__(self, conn: Any, engine: str, name: str, errors: tuple[type, ...]):
        self._conn = conn
        self.engine = engine  # "sqlite" or "postgresql"
        self.name = name  # for messages: the file, or the URL without its password
        self._errors = errors
        self._integrity = (
            sqlite3.IntegrityError if engine == "sqlite" else _psycopg().errors.IntegrityError
        )

    def _sql(self, sql: str) -> str:
        return sql if self.engine == "sqlite" else sql.replace("?", "%s")

    def execute(self, sql: str, params: Sequence[Any] = ()) -> list[tuple]:
        """Run one statement; its rows (empty for a statement that returns none)."""
        try:
            cur = self._conn.execute(self._sql(sql), tuple(params))
            return list(cur.fetchall()) if cur.description is not None else []
        except self._integrity:
            raise
        except self._errors as err:
            raise self.error(err) from None

    def executemany(self, sql: str, rows: Sequence[Sequence[Any]]) -> None:
        try:
            cur = self._conn.cursor()
            cur.executemany(self._sql(sql), [tuple(r) for r in rows])
        except self._integrity:
            raise
        except self._errors as err:
            raise self.error(err) from None

    def error(self, err: Exception) -> KitError:
        text = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        return KitError(f"database error: {text}", path=self.name)

    def is_duplicate(self, err: Exception) -> bool:
        """Whether ``err`` is a unique constraint refusing a row that is already there."""
        return isinstance(err, self._integrity)

    @contextlib.contextmanager
    def transaction(self) -> Iterator[Database]:
        """One transaction: everything in it lands, or nothing does (a kill included)."""
        begin = "BEGIN IMMEDIATE" if self.engine == "sqlite" else "BEGIN"
        self.execute(begin)
        try:
            if self.engine == "postgresql":
                self.execute("SELECT pg_advisory_xact_lock(?)", (PG_LOCK_KEY,))
            yield self
        except BaseException:
            with contextlib.suppress(*self._errors):
                self._conn.execute("ROLLBACK")
            raise
        self.execute("COMMIT")

    def close(self) -> None:
        with contextlib.suppress(*self._errors):
            self._conn.close()


def _psycopg() -> Any:
    try:
        import psycopg
    except ModuleNotFoundError:
        from show3d_kit.extras import POSTGRES, install_hint

        raise KitError(
            f"a PostgreSQL --db needs the [{POSTGRES}] extra (psycopg): {install_hint(POSTGRES)}"
        ) from None
    return psycopg


def _journal_mode_wal(conn: sqlite3.Connection) -> str:
    """Switch a connection's database to WAL. The switch of a new file can answer "database
    is locked" at once, without waiting on the busy timeout, while another process switches
    it too (seen with four processes creating one database): retried until the timeout."""
    deadline = time.monotonic() + BUSY_TIMEOUT_MS / 1000
    while True:
        try:
            return str(conn.execute("PRAGMA journal_mode = WAL").fetchone()[0])
        except sqlite3.OperationalError as err:
            if "locked" not in str(err) and "busy" not in str(err):
                raise
            if time.monotonic() > deadline:
                raise
            time.sleep(0.01)


def _connect_sqlite(path: Path) -> Database:
    if path.is_dir():
        raise KitError("is a folder, expected a database file (.sqlite)", path=path)
    if not path.parent.is_dir():
        raise KitError("its folder does not exist", path=path)
    try:
        # isolation_level=None: the module's own BEGIN / COMMIT, nothing implicit
        conn = sqlite3.connect(path, timeout=BUSY_TIMEOUT_MS / 1000, isolation_level=None)
        conn.execute(f"PRAGMA busy_timeout = {BUSY_TIMEOUT_MS}")
        mode = _journal_mode_wal(conn)
        conn.execute("PRAGMA foreign_keys = ON")
    except sqlite3.DatabaseError as err:
        raise KitError(f"not a readable SQLite database ({err})", path=path) from None
    if str(mode).lower() != "wal":
        conn.close()
        raise KitError(f"SQLite refused WAL mode (journal mode {mode})", path=path)
    return Database(conn, "sqlite", str(path), (sqlite3.Error,))


def _connect_postgres(url: str) -> Database:
    psycopg = _psycopg()
    url = url.replace("postgresql+psycopg://", "postgresql://", 1)
    try:
        conn = psycopg.connect(url, autocommit=True, connect_timeout=30)
    except psycopg.Error as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise KitError(f"cannot connect to PostgreSQL: {first}", path=_redacted(url)) from None
    return Database(conn, "postgresql", _redacted(url), (psycopg.Error,))


def connect(target: str | Path) -> Database:
    """The database at ``target``: a ``postgresql://`` URL, else a SQLite file (created if new)."""
    if is_postgres_url(target):
        return _connect_postgres(str(target))
    return _connect_sqlite(Path(target))
