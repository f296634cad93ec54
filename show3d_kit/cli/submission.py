"""CLI commands of the submission area."""

from __future__ import annotations

import click

COMMANDS: list[click.Command] = []
