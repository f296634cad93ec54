"""CLI commands of the training area."""

from __future__ import annotations

import click

COMMANDS: list[click.Command] = []
