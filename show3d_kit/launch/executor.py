"""Submit jobs through submitit and wait for all of them; a failed job is one line naming its log.

``slurm``: every job is submitted at once (the scheduler decides when each runs), each
with its partition, account, time limit, CPUs and GPUs. ``local``: the jobs run as
processes of this machine, at most ``max_parallel`` at a time, each on its own GPU set
(``CUDA_VISIBLE_DEVICES``) when the machine has GPUs.
"""

from __future__ import annotations

import re
import sys
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from show3d_kit.errors import KitError
from show3d_kit.extras import install_hint
from show3d_kit.launch.jobs import Job
from show3d_kit.launch.options import LaunchOptions

#: Seconds between two looks at the running jobs.
POLL_S = 1.0


@dataclass
class _Running:
    job: Job
    handle: Any
    gpu_set: tuple[int, ...] | None


def _submitit() -> Any:
    try:
        import submitit
    except ImportError:
        raise KitError(
            f"--launcher needs submitit: {install_hint('cluster')} (or run without --launcher)"
        ) from None
    return submitit


def executor_for(options: LaunchOptions, job: Job) -> Any:
    """submitit's executor of one job: its files in ``<folder>/<job id>/``, its resources."""
    submitit = _submitit()
    try:
        executor = submitit.AutoExecutor(folder=options.folder / "%j", cluster=options.launcher)
    except RuntimeError as err:  # no srun here: not a SLURM node
        raise KitError(f"--launcher {options.launcher}: {err}") from None
    executor.update_parameters(
        name="show3d-" + re.sub(r"[^A-Za-z0-9_.-]+", "_", job.name),
        timeout_min=options.time_limit_min,
        cpus_per_task=options.cpus_per_job,
        gpus_per_node=job.gpus,
        tasks_per_node=1,
        nodes=1,
        slurm_partition=options.partition,
        slurm_account=options.account,
    )
    return executor


def require_launcher(options: LaunchOptions) -> None:
    """Refuse, before anything is written, a launcher this machine cannot use (no submitit,
    or ``slurm`` where there is no ``srun``); the trial executor's folder is a temporary one."""
    with tempfile.TemporaryDirectory(prefix="show3d-kit-launch-") as tmp:
        executor_for(replace(options, folder=Path(tmp)), Job("check", print, ()))


def _local_gpu_sets(options: LaunchOptions) -> list[tuple[int, ...]]:
    """The GPU sets of this node, ``gpus_per_job`` GPUs each (none on a CPU-only node)."""
    if options.gpus_per_job == 0:
        return []
    import torch

    count = torch.cuda.device_count()
    if count == 0:
        return []
    if options.gpus_per_job > count:
        raise KitError(f"--gpus-per-job {options.gpus_per_job}: this node has {count} GPUs")
    g = options.gpus_per_job
    return [tuple(range(i * g, (i + 1) * g)) for i in range(count // g)]


def job_gpus(options: LaunchOptions) -> int:
    """The GPUs each job runs on (0 for local jobs on a machine without any)."""
    if options.launcher == "local" and not _local_gpu_sets(options):
        return 0
    return options.gpus_per_job


def _failure(run: _Running) -> str:
    """``NAME failed: REASON (log: PATH)`` for a job that did not finish."""
    submitit = _submitit()
    log = run.handle.paths.stderr
    try:
        run.handle.result()
    except submitit.core.utils.FailedJobError as err:
        lines = [x for x in str(err).splitlines() if x.strip() and not x.startswith("----")]
        trace_end = [i for i, x in enumerate(lines) if x.startswith("You can check full logs")]
        reason = lines[trace_end[0] - 1] if trace_end and trace_end[0] > 0 else "raised an error"
        reason = reason.removeprefix(f"{KitError.__module__}.{KitError.__name__}: ")  # bad input
    except Exception as err:  # killed, timed out, never started: submitit's UncompletedJobError
        reason = f"stopped before it finished ({run.handle.state}; {type(err).__name__})"
    else:
        return ""
    return f"{run.job.name} failed: {reason.strip()} (log: {log})"


def run_jobs(jobs: list[Job], options: LaunchOptions) -> list[Any]:
    """Run every job; their results in order. Raises one line naming each failed job's log."""
    options.folder.mkdir(parents=True, exist_ok=True)
    gpu_sets = _local_gpu_sets(options) if options.launcher == "local" else []
    parallel = options.max_parallel or (len(gpu_sets) if gpu_sets else len(jobs))
    if options.launcher == "slurm":
        parallel = len(jobs)
    pending = list(enumerate(jobs))
    running: dict[int, _Running] = {}
    finished: dict[int, _Running] = {}
    free = list(gpu_sets)
    try:
        _schedule(options, pending, running, finished, free, parallel)
    except BaseException:  # stopped by hand or a refused submission: the jobs stop too
        for run in running.values():  # (their runs resume from their checkpoints next time)
            run.handle.cancel(check=False)
        if running:
            print(f"cancelled {len(running)} running jobs", file=sys.stderr, flush=True)
        raise
    failures = [line for line in (_failure(finished[i]) for i in sorted(finished)) if line]
    if failures:
        head = f"{len(failures)} of {len(jobs)} jobs failed: " if len(jobs) > 1 else ""
        raise KitError(head + "; ".join(failures))
    return [finished[i].handle.result() for i in sorted(finished)]


def _schedule(
    options: LaunchOptions,
    pending: list[tuple[int, Job]],
    running: dict[int, _Running],
    finished: dict[int, _Running],
    free: list[tuple[int, ...]],
    parallel: int,
) -> None:
    """Submit while there is room (``parallel`` jobs, a free GPU set), until every job ended."""
    gpu_sets = bool(free)
    while pending or running:
        while pending and len(running) < parallel and (free or not gpu_sets):
            index, job = pending.pop(0)
            gpu_set = free.pop(0) if gpu_sets else None
            executor = executor_for(options, job)
            if gpu_set is not None:
                executor.update_parameters(local_visible_gpus=gpu_set)
            try:
                handle = executor.submit(job)
            except Exception as err:  # sbatch missing or refusing: one line
                raise KitError(f"{job.name}: could not submit ({err})".splitlines()[0]) from None
            print(
                f"{job.name}: submitted as job {handle.job_id} (log: {handle.paths.stderr})",
                file=sys.stderr,
                flush=True,
            )
            running[index] = _Running(job, handle, gpu_set)
        time.sleep(POLL_S)
        for index, run in list(running.items()):
            if run.handle.done():
                finished[index] = running.pop(index)
                if run.gpu_set is not None:
                    free.append(run.gpu_set)
