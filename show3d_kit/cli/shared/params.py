"""Click parameter types for numbers checked where they enter, and the options several
commands share: one place for every command.

Click refuses a value outside its range with one line naming the option and
exit status 2, before the command runs.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import click


class FiniteFloat(click.FloatRange):
    """A float in a range that is also finite (``nan`` and ``inf`` pass a plain FloatRange)."""

    name = "finite float"

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        rv = super().convert(value, param, ctx)
        if not math.isfinite(rv):
            self.fail(f"{value!r} is not a finite number.", param, ctx)
        return rv


class ZeroOrAtLeast(click.ParamType):
    """An integer that is 0 (meaning "off" or "native") or at least ``minimum``."""

    name = "integer"

    def __init__(self, minimum: int, zero_means: str):
        self.minimum = minimum
        self.zero_means = zero_means

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        rv = click.INT.convert(value, param, ctx)
        if rv != 0 and rv < self.minimum:
            self.fail(
                f"{rv} is neither 0 ({self.zero_means}) nor at least {self.minimum}.", param, ctx
            )
        return rv


class SizePx(click.ParamType):
    """``WxH`` (e.g. ``512x512``): a width and a height in px, each at least ``minimum``."""

    name = "WxH"

    def __init__(self, minimum: int):
        self.minimum = minimum

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        if isinstance(value, tuple):
            return value
        parts = str(value).lower().split("x")
        if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
            self.fail(
                f"{value!r} is not WxH (a width and a height in px, e.g. 512x512).", param, ctx
            )
        w, h = (int(p) for p in parts)
        if min(w, h) < self.minimum:
            self.fail(f"{value!r}: each side must be at least {self.minimum} px.", param, ctx)
        return w, h


#: 1, 2, 3, ... (batch sizes, window lengths, strides, processes).
POSITIVE_INT = click.IntRange(min=1)
#: 0, 1, 2, ... (DataLoader workers: 0 loads in the main process).
NON_NEGATIVE_INT = click.IntRange(min=0)
#: A finite number above 0 (rates such as --fps).
POSITIVE_FLOAT = FiniteFloat(min=0.0, min_open=True)
#: Smallest stored image side: one ViT patch (16 px); smaller stores hold no whole patch.
MIN_STORE_SIDE_PX = 16
#: --max-side of extract: 0 (native size) or at least one patch.
MAX_SIDE_PX = ZeroOrAtLeast(MIN_STORE_SIDE_PX, "native size")
#: --size of extract: the stored frames' exact width and height.
STORE_SIZE_PX = SizePx(MIN_STORE_SIDE_PX)


def loader_workers_option() -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """``--workers N`` of the training commands: DataLoader workers over the config's value."""
    return click.option(
        "--workers",
        type=NON_NEGATIVE_INT,
        default=None,
        help="DataLoader workers (overrides the config).",
    )


def config_set_option(help: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """``--set KEY=VALUE`` (repeatable; values in TOML), collected into the ``sets`` argument."""
    return click.option("--set", "sets", multiple=True, metavar="KEY=VALUE", help=help)


class ConfigPath(click.Path):
    """A config file's path: ``pipelines/<rest>`` that does not exist from the working folder
    is the kit's own default config (show3d_kit/resources.py), so that the configs the
    docs name work from any folder with an installed kit."""

    def __init__(self) -> None:
        super().__init__(path_type=Path)

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        from show3d_kit.resources import resolve_config_path

        return resolve_config_path(super().convert(value, param, ctx))


#: The type of every ``--config`` / ``--model-config`` option.
CONFIG_PATH = ConfigPath()
