"""Where and how the jobs of a fan-out run: the ``--launcher`` options as one value."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from show3d_kit.errors import KitError

#: ``local``: jobs as processes of this machine (one GPU set each); ``slurm``: one SLURM job
#: per run. No launcher (None): the runs one after the other in this process, as always.
LAUNCHERS = ("local", "slurm")
#: The folder (under the command's output folder) of the jobs' pickles and logs.
LAUNCH_DIR = "launch"


@dataclass(frozen=True)
class LaunchOptions:
    """The launcher and what each job asks of it."""

    launcher: str
    #: Where submitit keeps each job's files: ``<folder>/<job id>/`` (the log named on failure).
    folder: Path
    #: GPUs of one job (several: the job runs torchrun over them); 0 on a CPU-only machine.
    gpus_per_job: int = 1
    #: The SLURM time limit of one job, minutes (local jobs are stopped after it too).
    time_limit_min: int = 240
    cpus_per_job: int = 8
    partition: str | None = None
    account: str | None = None
    #: Local launcher: jobs at once (0: one per GPU set of this node; every job on a CPU).
    max_parallel: int = 0

    def __post_init__(self) -> None:
        if self.launcher not in LAUNCHERS:
            raise KitError(
                f"unknown launcher {self.launcher!r}; expected one of {', '.join(LAUNCHERS)}"
            )
        for name in ("gpus_per_job", "max_parallel"):
            if getattr(self, name) < 0:
                raise KitError(f"{name} must be >= 0, not {getattr(self, name)}")
        for name in ("time_limit_min", "cpus_per_job"):
            if getattr(self, name) < 1:
                raise KitError(f"{name} must be >= 1, not {getattr(self, name)}")
