"""The ``show3d-kit`` click group.

Each area's commands live in ``show3d_kit/cli/<area>.py`` as a ``COMMANDS`` list;
this module gathers them. A :class:`~show3d_kit.errors.KitError` becomes one line
on stderr and exit status 2, never a traceback.

Every command module is imported for ``show3d-kit --help``, so at its top it imports
only click and light kit modules (constants, errors, defaults); heavy libraries
(torch, pandas, pyarrow, cv2, matplotlib, scipy, timm, numpy) are imported inside the
command functions that use them. ``tests/test_house.py`` checks it,
``benchmarks/bench_startup.py`` times it.
"""

from __future__ import annotations

import importlib
import sys

import click

import show3d_kit
from show3d_kit.errors import KitError

AREAS = ("data", "synth", "cleaning", "evaluation", "models", "training", "submission", "report")


class KitGroup(click.Group):
    def invoke(self, ctx: click.Context):  # type: ignore[override]
        try:
            return super().invoke(ctx)
        except KitError as err:
            click.echo(f"error: {err}", err=True)
            sys.exit(err.exit_code)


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
