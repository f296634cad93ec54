"""CLI commands of the evaluation area."""

from __future__ import annotations

import click

COMMANDS: list[click.Command] = []
