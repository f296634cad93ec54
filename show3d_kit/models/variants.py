"""The one list of variant names (the five rows of Table 1) and the checks against it.

``VARIANTS`` is ``constants.ABLATION_VARIANTS`` (the paper's order): every command,
config and table checks a name against it with :func:`require_variant` (a KitError
naming the five) or :func:`variant_choice` (the ``click.Choice`` of the CLI: help text,
completion and the error list come from it). It imports nothing of the models, so that
:mod:`show3d_kit.models.model_config` and :mod:`show3d_kit.models.registry` both use it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from show3d_kit.constants import ABLATION_VARIANTS
from show3d_kit.errors import KitError

if TYPE_CHECKING:
    import click

VARIANTS: tuple[str, ...] = ABLATION_VARIANTS


def unknown_variant(variant: str) -> str:
    """The one message for a name that is not a variant."""
    return f"unknown variant {variant!r}; expected one of {', '.join(VARIANTS)}"


def require_variant(variant: str) -> None:
    if variant not in VARIANTS:
        raise KitError(unknown_variant(variant))


def variant_choice() -> click.Choice:
    """``click.Choice`` of :data:`VARIANTS`: the help text and shell completion list the
    five; a name that is not one is the kit's one-line KitError naming them (exit 2)."""
    import click

    class VariantChoice(click.Choice):
        def convert(self, value, param, ctx):  # type: ignore[no-untyped-def]
            if value not in self.choices:
                raise KitError(unknown_variant(str(value)))
            return super().convert(value, param, ctx)

    return VariantChoice(VARIANTS)
