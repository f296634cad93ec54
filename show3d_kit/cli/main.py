"""The ``show3d-kit`` click group.

Each area's commands live in ``show3d_kit/cli/<area>.py`` as a ``COMMANDS`` list;
this module gathers them, lists them by stage in ``--help``, and configures logging
(``-v`` / ``-q``, before or after the command's name). A
:class:`~show3d_kit.errors.KitError` becomes one line on stderr and exit status 2,
never a traceback; so does a module of an optional extra that is not installed (the
line names the extra), and a third-party module that is installed but fails to load (the
line names it and its error: the environment's problem). Any other exception is a bug: one line saying so and where its
traceback went, and its own exit status (all of them: :mod:`show3d_kit.exit_codes`).

One rule for every command's arguments: the one file a command acts on (cleans, splits,
scores, checks, packages, averages) is positional; a file in a named role is an option
(``--manifest``, ``--labels``, ``--train``, ``--store``, ``--config``, ``--checkpoint``);
the main output is ``--out``; an option name has one meaning everywhere
(``--backbone-weights`` a backbone file, ``--init-checkpoint`` a checkpoint to start
from, ``--input-weights`` ensemble's numbers).

Every command module is imported for ``show3d-kit --help``, so at its top it imports
only click and light kit modules (constants, errors, defaults); heavy libraries
(torch, pandas, pyarrow, cv2, matplotlib, scipy, timm, numpy) are imported inside the
command functions that use them. ``tests/test_house.py`` checks it,
``benchmarks/bench_startup.py`` times it.
"""

from __future__ import annotations

import importlib
import logging
import os
import sys
import tempfile
import traceback
from collections.abc import Callable
from typing import Any, NoReturn, TypeVar

import click

import show3d_kit
from show3d_kit.errors import DiskError, KitError
from show3d_kit.exit_codes import BAD_INPUT, BUG
from show3d_kit.extras import broken_module_line, missing_extra_line
from show3d_kit.paths import guard_paths

F = TypeVar("F", bound=Callable[..., Any])

AREAS = (
    "data",
    "synth",
    "cleaning",
    "evaluation",
    "leaderboard",
    "science",
    "models",
    "training",
    "finetune",
    "plan",
    "fullscale",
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


#: The stages of ``show3d-kit --help``, in the order of the loop; every command is in one.
STAGES: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("Data", ("synth", "ingest", "extract", "subsample", "synth-prior")),
    ("Clean and split", ("clean", "clean-score", "split", "split-check")),
    (
        "Train",
        (
            "models",
            "weights",
            "plan",
            "train",
            "predict",
            "train-all",
            "finetune",
            "features",
            "science",
            "diagnose",
            "rehearse",
        ),
    ),
    (
        "Score and submit",
        (
            "labels",
            "baseline",
            "evaluate",
            "compare",
            "leaderboard",
            "ensemble",
            "package",
            "validate",
        ),
    ),
    ("Report", ("report",)),
)

#: ``ctx.meta`` key of the verbosity (``-v`` counts +1, ``-q`` -1, before or after the command).
_VERBOSITY = "show3d_kit.verbosity"


def _count_verbosity(sign: int) -> Callable[[click.Context, click.Parameter, int], None]:
    def callback(ctx: click.Context, _param: click.Parameter, value: int) -> None:
        if value:
            meta = ctx.find_root().meta
            meta[_VERBOSITY] = meta.get(_VERBOSITY, 0) + sign * value
            configure_logging(meta[_VERBOSITY])

    return callback


def verbosity_options(fn: F) -> F:
    """``-v`` / ``-q`` (counted; -v debug, -q warnings and no progress, -qq errors), taken by
    the group and by every command, so that ``show3d-kit evaluate -q ...`` works too."""
    fn = click.option(
        "-q",
        "--quiet",
        count=True,
        expose_value=False,
        callback=_count_verbosity(-1),
        help="Fewer log lines (-q: warnings and no progress, -qq: errors).",
    )(fn)
    return click.option(
        "-v",
        "--verbose",
        count=True,
        expose_value=False,
        callback=_count_verbosity(+1),
        help="More log lines (-v: debug, and a bug's traceback on stderr).",
    )(fn)


def _report_bug(ctx: click.Context, err: Exception) -> NoReturn:
    """One line saying it is a bug and where its traceback went (stderr with -v, else a file)."""
    text = "".join(traceback.format_exception(err))
    where = "printed above"
    if ctx.meta.get(_VERBOSITY, 0) > 0:
        click.echo(text, err=True, nl=False)
    else:
        try:
            fd, name = tempfile.mkstemp(prefix="show3d-kit-bug-", suffix=".txt")
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                fh.write(f"show3d-kit {show3d_kit.__version__}: {' '.join(sys.argv)}\n{text}")
            where = f"in {name} (-v prints it instead)"
        except OSError:
            click.echo(text, err=True, nl=False)
    summary = f"{type(err).__name__}: {err}".splitlines()[0]
    click.echo(
        f"bug: show3d-kit stopped on an internal error, not on its input ({summary}); "
        f"traceback {where}; exit status {BUG}",
        err=True,
    )
    sys.exit(BUG)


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
        except ModuleNotFoundError as err:
            top = (err.name or "").split(".")[0]
            if not top or top == "show3d_kit":
                _report_bug(ctx, err)
            line = missing_extra_line(err, ctx.invoked_subcommand) or (
                f"{top} is not installed, though show3d-kit needs it (a broken install: "
                "reinstall the kit with its dependencies, pip install --force-reinstall . "
                "in its checkout)"
            )
            click.echo(f"error: {line}", err=True)
            sys.exit(BAD_INPUT)
        except ImportError as err:
            line = broken_module_line(err, ctx.invoked_subcommand)
            if line is None:  # the kit's own import failed: a bug
                _report_bug(ctx, err)
            click.echo(f"error: {line}", err=True)
            sys.exit(BAD_INPUT)
        except (click.exceptions.ClickException, click.exceptions.Exit, click.exceptions.Abort):
            raise
        except BrokenPipeError:
            # the reader went away (`show3d-kit ... | head`): not a bug; say nothing more
            sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - stays open until exit
            sys.exit(128 + 13)  # as a shell reports a process ended by SIGPIPE
        except OSError as err:
            os_error_exit(err)
        except Exception as err:  # noqa: BLE001 - every other exception is a bug
            _report_bug(ctx, err)

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        """The commands under their stage (STAGES); any command not in one under "Other"."""
        placed = {name for _stage, names in STAGES for name in names}
        groups = [(stage, [n for n in names if n in self.commands]) for stage, names in STAGES]
        groups.append(("Other", sorted(set(self.commands) - placed)))
        width = formatter.width - 6 - max(len(n) for n in self.commands)
        for stage, names in groups:
            rows = [(n, self.commands[n].get_short_help_str(width)) for n in names]
            if rows:
                with formatter.section(f"{stage} commands"):
                    formatter.write_dl(rows)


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
@verbosity_options
def cli() -> None:
    """show3d-kit: ingest, clean, split, train, predict, ensemble, package and evaluate
    for the SHOW3D Interaction Field Challenge.

    \b
    Shell completion: add to ~/.bashrc (zsh: zsh_source in ~/.zshrc)
      eval "$(_SHOW3D_KIT_COMPLETE=bash_source show3d-kit)"
    """
    configure_logging(click.get_current_context().meta.get(_VERBOSITY, 0))


for _area in AREAS:
    for _cmd in importlib.import_module(f"show3d_kit.cli.{_area}").COMMANDS:
        # inputs and outputs never alias; -v / -q after the command name too
        cli.add_command(guard_paths(verbosity_options(_cmd)))


def main() -> None:
    cli()


if __name__ == "__main__":
    main()
