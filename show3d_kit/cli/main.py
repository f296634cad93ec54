"""The ``show3d-kit`` click group.

Each area's commands live in ``show3d_kit/cli/<area>.py`` as a ``COMMANDS`` list;
this module gathers them and configures logging once (``-v`` / ``-q``). A
:class:`~show3d_kit.errors.KitError` becomes one line on stderr and exit status 2,
never a traceback (all exit statuses: :mod:`show3d_kit.exit_codes`).

Every command module is imported for ``show3d-kit --help``, so at its top it imports
only click and light kit modules (constants, errors, defaults); heavy libraries
(torch, pandas, pyarrow, cv2, matplotlib, scipy, timm, numpy) are imported inside the
command functions that use them. ``tests/test_house.py`` checks it,
``benchmarks/bench_startup.py`` times it.
"""

from __future__ import annotations

import importlib
import logging
import sys

import click

import show3d_kit
from show3d_kit.errors import DiskError, KitError
from show3d_kit.paths import guard_paths

AREAS = (
    "data",
    "synth",
    "cleaning",
    "evaluation",
    "science",
    "models",
    "training",
    "finetune",
    "plan",
    "submission",
    "report",
)


class _StderrHandler(logging.StreamHandler):
    """Writes to whatever ``sys.stderr`` is when a line is logged (click's test runner swaps it)."""

    @property  # type: ignore[override]
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, _value) -> None:
        pass


class _Formatter(logging.Formatter):
    """INFO as the plain message; warnings and errors prefixed with their level; DEBUG with its logger."""

    def format(self, record: logging.LogRecord) -> str:
        message = super().format(record)
        if record.levelno >= logging.WARNING:
            return f"{record.levelname.lower()}: {message}"
        if record.levelno < logging.INFO:
            return f"debug {record.name}: {message}"
        return message


def configure_logging(verbosity: int) -> None:
    """The kit's log (logger ``show3d_kit``) to stderr: INFO by default, ``-v`` DEBUG,
    ``-q`` WARNING, ``-qq`` ERROR. Done once per command; a second call replaces the first."""
    logger = logging.getLogger("show3d_kit")
    for handler in [h for h in logger.handlers if isinstance(h, _StderrHandler)]:
        logger.removeHandler(handler)
    handler = _StderrHandler()
    handler.setFormatter(_Formatter("%(message)s"))
    logger.addHandler(handler)
    level = logging.INFO + 10 * max(-1, min(2, -verbosity))
    logger.setLevel(level)


def os_error_exit(err: OSError) -> None:
    """The error boundary for the disk: an OS error on any input or output (permission, a
    read-only or full disk, ...) is one line naming the path and the cause, exit 2 (the
    writers have removed their temporaries on the way out: nothing half-written)."""
    line = DiskError(err)
    click.echo(f"error: {line}", err=True)
    sys.exit(line.exit_code)


class KitGroup(click.Group):
    def invoke(self, ctx: click.Context):  # type: ignore[override]
        try:
            return super().invoke(ctx)
        except KitError as err:
            click.echo(f"error: {err}", err=True)
            sys.exit(err.exit_code)
        except OSError as err:
            os_error_exit(err)


def _print_version(ctx: click.Context, _param: click.Parameter, value: bool) -> None:
    # The version is read (importlib.metadata) only when asked for.
    if value and not ctx.resilient_parsing:
        click.echo(f"show3d-kit, version {show3d_kit.__version__}")
        ctx.exit()


@click.group(cls=KitGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.option(
    "--version",
    is_flag=True,
    expose_value=False,
    is_eager=True,
    callback=_print_version,
    help="Show the version and exit.",
)
@click.option("-v", "--verbose", count=True, help="More log lines (-v: debug).")
@click.option(
    "-q", "--quiet", count=True, help="Fewer log lines (-q: warnings and no progress, -qq: errors)."
)
def cli(verbose: int, quiet: int) -> None:
    """show3d-kit: ingest, clean, split, train, predict, ensemble, package and evaluate
    for the SHOW3D Interaction Field Challenge."""
    configure_logging(verbose - quiet)


for _area in AREAS:
    for _cmd in importlib.import_module(f"show3d_kit.cli.{_area}").COMMANDS:
        cli.add_command(guard_paths(_cmd))  # inputs and outputs never alias


def main() -> None:
    cli()


if __name__ == "__main__":
    main()
