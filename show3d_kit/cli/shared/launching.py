"""The ``--launcher`` options of the commands that fan out (train-all, finetune --all-objects,
science): one decorator that gathers them into a ``launch`` argument, and the builder of
the launcher's settings (show3d_kit/launch/options.py)."""

from __future__ import annotations

import functools
from collections.abc import Callable
from pathlib import Path
from typing import Any

import click

from show3d_kit.cli.shared.params import NON_NEGATIVE_INT, POSITIVE_INT
from show3d_kit.launch.options import LAUNCH_DIR, LAUNCHERS, LaunchOptions

_KEYS = (
    "launcher",
    "partition",
    "account",
    "gpus_per_job",
    "time_limit_min",
    "cpus_per_job",
    "max_parallel",
)


def launcher_options(func: Callable[..., Any]) -> Callable[..., Any]:
    """Add the launcher options; the command receives them as one dict ``launch``."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        kwargs["launch"] = {key: kwargs.pop(key) for key in _KEYS}
        return func(*args, **kwargs)

    options = [
        click.option(
            "--launcher",
            type=click.Choice(LAUNCHERS),
            default=None,
            help="Run each row/seed (or expert) as a job: slurm (one SLURM job each) or local "
            "(processes of this machine, one GPU set each). Default: one after the other here.",
        ),
        click.option("--partition", default=None, help="SLURM partition of the jobs."),
        click.option("--account", default=None, help="SLURM account of the jobs."),
        click.option(
            "--gpus-per-job",
            type=NON_NEGATIVE_INT,
            default=1,
            show_default=True,
            help="GPUs of each job; several: the job runs torchrun over them.",
        ),
        click.option(
            "--time-limit-min",
            type=POSITIVE_INT,
            default=240,
            show_default=True,
            help="Time limit of each job, minutes.",
        ),
        click.option(
            "--cpus-per-job",
            type=POSITIVE_INT,
            default=8,
            show_default=True,
            help="CPUs of each job.",
        ),
        click.option(
            "--max-parallel",
            type=NON_NEGATIVE_INT,
            default=0,
            show_default=True,
            help="--launcher local: jobs at once (0: one per GPU set; every job on a CPU).",
        ),
    ]
    for option in reversed(options):
        wrapper = option(wrapper)
    return wrapper


def launch_options(launch: dict[str, Any], out: Path) -> LaunchOptions | None:
    """The launcher's settings (jobs' files in ``OUT/launch/``), or None without ``--launcher``."""
    if launch["launcher"] is None:
        return None
    return LaunchOptions(folder=Path(out) / LAUNCH_DIR, **launch)
