"""The ``show3d-kit`` click group.

Each area's commands live in ``show3d_kit/cli/<area>.py`` as a ``COMMANDS`` list;
this module gathers them. A :class:`~show3d_kit.errors.KitError` becomes one line
on stderr and exit status 2, never a traceback.
"""

from __future__ import annotations

import importlib
import sys

import click

from show3d_kit import __version__
from show3d_kit.errors import KitError

AREAS = (
    "data",
    "synth",
    "cleaning",
    "evaluation",
    "science",
    "models",
    "training",
    "submission",
    "report",
)


class KitGroup(click.Group):
    def invoke(self, ctx: click.Context):  # type: ignore[override]
        try:
            return super().invoke(ctx)
        except KitError as err:
            click.echo(f"error: {err}", err=True)
            sys.exit(err.exit_code)


@click.group(cls=KitGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="show3d-kit")
def cli() -> None:
    """show3d-kit: ingest, clean, split, train, predict, ensemble, package and evaluate
    for the SHOW3D Interaction Field Challenge."""


for _area in AREAS:
    for _cmd in importlib.import_module(f"show3d_kit.cli.{_area}").COMMANDS:
        cli.add_command(_cmd)


def main() -> None:
    cli()


if __name__ == "__main__":
    main()
