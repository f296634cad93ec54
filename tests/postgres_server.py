"""A real PostgreSQL server for the leaderboard's tests, started by the test session itself.

It runs Debian's (or any) PostgreSQL binaries found on PATH or under
``/usr/lib/postgresql/*/bin`` (``.ci/run`` installs the ``postgresql`` package where they are
missing), in a fresh data folder under the temporary folder, on a free loopback port, with
trust authentication for the one user ``kit``. PostgreSQL refuses to run as root, so under
root the server runs as the ``postgres`` user (which the Debian package creates).
:func:`start` returns ``(server, None)``, or ``(None, reason)``: the one line a skipped
test states.
"""

from __future__ import annotations

import glob
import os
import pwd
import shutil
import socket
import subprocess
import tempfile
import uuid
from dataclasses import dataclass
from pathlib import Path

USER = "kit"


def _binaries() -> Path | None:
    found = shutil.which("initdb")
    if found and shutil.which("pg_ctl"):
        return Path(found).resolve().parent
    versions = sorted(
        glob.glob("/usr/lib/postgresql/*/bin/initdb"), key=lambda p: Path(p).parts[-3]
    )
    return Path(versions[-1]).parent if versions else None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Server:
    root: Path
    bin_dir: Path
    port: int
    run_as: list[str]

    def _ctl(self, *args: str) -> subprocess.CompletedProcess:
        cmd = [*self.run_as, str(self.bin_dir / "pg_ctl"), "-D", str(self.root / "data"), *args]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=120)

    def new_database(self) -> str:
        """A new empty database; its URL."""
        import psycopg

        name = f"t_{uuid.uuid4().hex[:12]}"
        with psycopg.connect(self.url("postgres"), autocommit=True) as conn:
            conn.execute(f"CREATE DATABASE {name}")
        return self.url(name)

    def url(self, database: str) -> str:
        return f"postgresql://{USER}@127.0.0.1:{self.port}/{database}"

    def stop(self) -> None:
        self._ctl("stop", "-m", "immediate", "-w")
        shutil.rmtree(self.root, ignore_errors=True)


def start() -> tuple[Server | None, str | None]:
    """Start a server (module docstring): ``(server, None)`` or ``(None, why not)``."""
    try:
        import psycopg  # noqa: F401
    except ModuleNotFoundError:
        return None, "psycopg is not installed (pip install 'show3d-kit[postgres]')"
    bin_dir = _binaries()
    if bin_dir is None:
        return None, "no PostgreSQL server binaries (initdb, pg_ctl) on this machine"
    run_as: list[str] = []
    root = Path(tempfile.mkdtemp(prefix="show3d-kit-pg-"))
    if os.geteuid() == 0:
        try:
            pg = pwd.getpwnam("postgres")
        except KeyError:
            shutil.rmtree(root)
            return None, "running as root and no 'postgres' user to run the server as"
        os.chown(root, pg.pw_uid, pg.pw_gid)
        run_as = ["runuser", "-u", "postgres", "--"]
    server = Server(root, bin_dir, _free_port(), run_as)
    init = subprocess.run(
        [*run_as, str(bin_dir / "initdb"), "-D", str(root / "data"), "-U", USER]
        + ["--auth=trust", "-E", "UTF8", "--no-sync"],
        capture_output=True,
        text=True,
        timeout=180,
    )
    if init.returncode != 0:
        shutil.rmtree(root, ignore_errors=True)
        return None, f"initdb failed: {(init.stderr or init.stdout).strip().splitlines()[-1:]}"
    options = f"-p {server.port} -k {root} -c listen_addresses=127.0.0.1 -c fsync=off"
    started = server._ctl("-l", str(root / "server.log"), "-o", options, "-w", "-t", "60", "start")
    if started.returncode != 0:
        log = (root / "server.log").read_text(errors="replace").strip().splitlines()[-1:]
        server.stop()
        return None, f"the PostgreSQL server did not start: {log}"
    return server, None
