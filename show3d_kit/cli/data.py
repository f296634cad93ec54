"""CLI commands of the data area."""

from __future__ import annotations

import click

COMMANDS: list[click.Command] = []
