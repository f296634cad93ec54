"""CLI commands of the cleaning area."""

from __future__ import annotations

import click

COMMANDS: list[click.Command] = []
