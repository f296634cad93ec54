"""CLI commands of the models area."""

from __future__ import annotations

import click

COMMANDS: list[click.Command] = []
