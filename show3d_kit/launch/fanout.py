"""``train-all``, ``finetune --all-objects`` and ``science`` with their runs as jobs.

Each fan-out makes one job per independent run (a row and seed of train-all or of
the science table, an object's expert), runs them through the launcher, and then
makes the command's own outputs in this process by calling the command itself:
every run is then complete and every prediction current, so each is reused as the
in-process command reuses it (provenance, ``force`` and resumption are its own), and
the table is written once all rows are done. A killed job leaves its run folder
with its last checkpoint; the next call submits it again and it resumes there. A run
that is complete (with its prediction, where the command predicts) gets no job: the
command's own pass reuses it, or refuses it when it was made for another request.
``force`` submits every run (each job then redoes what is stale).
"""

from __future__ import annotations

from pathlib import Path

from show3d_kit.errors import KitError
from show3d_kit.experiments import ablation, finetune
from show3d_kit.launch.executor import job_gpus, require_launcher, run_jobs
from show3d_kit.launch.jobs import Job
from show3d_kit.launch.options import LaunchOptions
from show3d_kit.ownership import claim_folder
from show3d_kit.science import run
from show3d_kit.science.run import ScienceRequest
from show3d_kit.training.checkpoint import CHECKPOINT_NAME
from show3d_kit.training.requests import FinetuneRequest, TrainAllRequest
from show3d_kit.training.run_record import run_complete


def train_all(request: TrainAllRequest, options: LaunchOptions) -> Path:
    """``train-all`` with one job per row and seed; returns ``OUT/ablation.md``."""
    ablation.train_config_path(request)  # a bad request is refused before anything is submitted
    require_launcher(options)
    claim_folder(request.out, "train-all")
    gpus = job_gpus(options)
    jobs = []
    for seed, sub in zip(request.seeds or (None,), request.seed_requests()):
        claim_folder(sub.out, "train-all")
        for variant in sub.variants:
            if not request.force and _row_done(sub, variant):
                continue
            name = f"train-all {variant}" + ("" if seed is None else f" seed {seed}")
            jobs.append(Job(name, ablation.train_row, (sub, variant), gpus))
    if jobs:
        run_jobs(jobs, options)
    return ablation.train_all(request)


def _row_done(request: TrainAllRequest, variant: str) -> bool:
    """The row's run is complete and its eval prediction is of exactly its checkpoint."""
    run_dir = Path(request.out) / "runs" / variant
    pred = Path(request.out) / "predictions" / f"{variant}.npz"
    return run_complete(run_dir) and ablation.prediction_current(
        pred, run_dir / CHECKPOINT_NAME, Path(request.eval_manifest)
    )


def finetune_all(
    request: FinetuneRequest, min_targets: int, options: LaunchOptions
) -> dict[str, Path]:
    """``finetune --all-objects`` with one job per expert; returns each expert's checkpoint."""
    require_launcher(options)
    if options.gpus_per_job > 1:
        raise KitError(
            f"--gpus-per-job {options.gpus_per_job}: an expert trains on one GPU (give 1)"
        )
    claim_folder(request.out, "finetune")
    gpus = job_gpus(options)
    jobs = [
        Job(f"finetune {alias}", finetune.finetune, (request.for_object(alias),), gpus)
        for alias in finetune.expert_aliases(request, min_targets)
        if request.force or not run_complete(request.for_object(alias).out)
    ]
    if jobs:
        run_jobs(jobs, options)
    return finetune.finetune_all(request, min_targets)


def science(request: ScienceRequest, options: LaunchOptions) -> Path:
    """``science`` with one job per row and seed; returns ``OUT/ablation.md``."""
    require_launcher(options)
    gpus = job_gpus(options)
    jobs = [
        Job(f"science {key} seed {seed}", run.train_row_seed, (request, key, seed), gpus)
        for key, seed in run.row_seeds(request.config_path)
        if not run_complete(Path(request.out) / "runs" / key / f"seed{seed}")
    ]
    if jobs:
        run_jobs(jobs, options)
    r = request
    return run.run_science(
        r.config_path, r.train_manifest, r.eval_manifest, r.store, r.out,
        features=r.features, workers=r.workers,
    )  # fmt: skip
