"""One job of a fan-out: a module-level function and its request, picklable as a whole.

A job with several GPUs runs ``torchrun`` over them on its node (the function runs on
every rank, as ``train`` does under torchrun); with one GPU or none it runs in the job's
own process. On a SLURM preemption or time-out submitit asks the job for its
``checkpoint``: the same job is queued again, and its run resumes from ``checkpoint.pt``
(train's ``resume``), as it does when a killed job is submitted again.
"""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class Job:
    """``target(*args)`` under the name ``name`` (the job's name in logs and messages)."""

    name: str
    target: Callable[..., Any]
    args: tuple[Any, ...]
    gpus: int = 0

    def __call__(self) -> Any:
        if self.gpus > 1 and "LOCAL_RANK" not in os.environ:
            return _torchrun(self)
        return self.target(*self.args)

    def checkpoint(self, *args: Any, **kwargs: Any) -> Any:
        """submitit's requeue hook: the same job again (its run resumes at its checkpoint)."""
        import submitit

        return submitit.helpers.DelayedSubmission(self)


def _torchrun(job: Job) -> None:
    """Run ``job`` on ``job.gpus`` processes of this node (``torchrun --standalone``)."""
    with tempfile.TemporaryDirectory(prefix="show3d-kit-job-") as tmp:
        path = Path(tmp) / "job.pkl"
        path.write_bytes(pickle.dumps(job))
        cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone"]
        cmd += ["--nproc_per_node", str(job.gpus), "-m", "show3d_kit.launch.worker", str(path)]
        code = subprocess.run(cmd, check=False).returncode
    if code != 0:
        raise RuntimeError(f"{job.name}: torchrun over {job.gpus} GPUs exited with status {code}")
