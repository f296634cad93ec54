"""Write several files as one unit: all of them, or none (``package``'s zip and its report).

:func:`write_unit` writes each payload to a temporary file beside its target,
named ``.NAME.show3d-tmp.<pid>.<random>`` (the kit's one naming of temporaries,
:func:`show3d_kit.atomic.temp_name`: recognisable, with the writer's pid), then commits: a marker ``.FIRST.show3d-pending`` records the pid and
the sha256 of every payload, the temporaries are renamed onto their targets
(the last one, the report, seals the unit), and the marker goes. The marker and every
temporary reach the disk before the first rename, and each rename before the next
(:func:`show3d_kit.durable.replace_durably`): a power cut leaves what a SIGKILL leaves. SIGINT and
SIGTERM are held back during the commit, so an interrupt there lands after
it (all files new); before it, an interrupt, SIGTERM included, or any error
removes the temporaries and leaves the targets as they were. Temporaries are
created with mode 0666 less the umask (0644 under umask 022), like any file.
An OS error (permission, a read-only or full disk) removes the temporaries and is
raised as a :class:`~show3d_kit.errors.DiskError` naming the target.

A SIGKILL cannot be caught: what it leaves is cleaned by :func:`recover`,
which every ``package`` run calls first: temporaries of a dead pid are
removed (:func:`show3d_kit.atomic.remove_stale_temporaries`, as for every output); a marker of a dead pid means a commit was cut short, so the targets
are kept only if every one holds its new payload (sha256 as recorded),
otherwise all of them are removed (never a report beside another zip).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import signal
from collections.abc import Iterator
from pathlib import Path

from show3d_kit import strict_json
from show3d_kit.atomic import TMP_TAG, pid_alive, remove_stale_temporaries, temp_name
from show3d_kit.durable import replace_durably, write_new_file
from show3d_kit.errors import disk_error
from show3d_kit.ownership import mark_file

__all__ = ["TMP_TAG", "pending_path", "recover", "temp_path", "write_unit"]

PENDING_TAG = ".show3d-pending"
_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Terminated(BaseException):
    """SIGTERM, raised inside :func:`write_unit` so that its cleanup runs."""


def temp_path(target: Path) -> Path:
    return temp_name(target)


def pending_path(target: Path) -> Path:
    return target.parent / f".{target.name}{PENDING_TAG}"


def _sha256(path: Path) -> str | None:
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError:
        return None


def recover(targets: list[Path]) -> list[str]:
    """Remove what a killed :func:`write_unit` of ``targets`` left; returns one note per removal."""
    notes: list[str] = []
    for target in targets:
        notes += remove_stale_temporaries(target)
    marker = pending_path(targets[0])
    if not marker.is_file():
        return notes
    try:
        record = json.loads(marker.read_text(encoding="utf-8"))
        pid, sha = int(record["pid"]), dict(record["sha256"])
    except (OSError, ValueError, KeyError, TypeError):
        pid, sha = -1, {}
    if pid > 0 and pid_alive(pid):
        return notes
    complete = all(_sha256(t) == sha.get(t.name) for t in targets)
    if not complete:
        for target in targets:
            if target.exists():
                target.unlink()
                notes.append(f"removed {target} (its unit was cut short by an interrupted run)")
    marker.unlink(missing_ok=True)
    return notes


def _raise_terminated(signum: int, frame: object) -> None:
    raise Terminated()


@contextlib.contextmanager
def _sigterm_raises() -> Iterator[None]:
    previous = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _after_temps_written() -> None:
    """Called once the temporaries exist (a seam for the signal tests; does nothing)."""


def _during_commit(renamed: Path) -> None:
    """Called after each rename of the commit (a seam for the SIGKILL test; does nothing)."""


def _commit(files: dict[Path, bytes], tmps: dict[Path, Path]) -> None:
    targets = list(files)
    marker = pending_path(targets[0])
    record = {
        "pid": os.getpid(),
        "sha256": {t.name: hashlib.sha256(data).hexdigest() for t, data in files.items()},
    }
    old_mask = signal.pthread_sigmask(signal.SIG_BLOCK, _SIGNALS)
    try:
        write_new_file(marker, strict_json.dumps(record, indent=None).encode())
        try:
            for target in targets:
                replace_durably(tmps[target], target)
                _during_commit(target)
        except BaseException:
            for target in targets:  # a failed commit: neither, never a mix
                target.unlink(missing_ok=True)
            raise
        finally:
            marker.unlink(missing_ok=True)
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)


def write_unit(files: dict[Path, bytes]) -> None:
    """Write ``{target: payload}`` as one unit (module docstring); the last target seals it."""
    tmps: dict[Path, Path] = {}
    target = next(iter(files))
    try:
        with _sigterm_raises():
            for target, data in files.items():
                target.parent.mkdir(parents=True, exist_ok=True)
                tmps[target] = temp_path(target)
                write_new_file(tmps[target], data)
                mark_file(tmps[target], "package")  # the kit's own: a later --force may replace it
            target = next(iter(files))
            _after_temps_written()
            _commit(files, tmps)
    except BaseException as err:
        for tmp in tmps.values():
            with contextlib.suppress(OSError):
                tmp.unlink(missing_ok=True)
        if isinstance(err, Terminated):
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            os.kill(os.getpid(), signal.SIGTERM)
        if isinstance(err, OSError):  # one line naming the target, not a traceback
            raise disk_error(err, target, *tmps.values(), pending_path(target)) from None
        raise
