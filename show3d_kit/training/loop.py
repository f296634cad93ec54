"""The training loop (Experiments, "Protocol"): AdamW, two learning rates, paired flipping, epoch 8.

One run trains one variant on one train manifest and writes ``RUN_DIR``:
``checkpoint.pt`` every ``checkpoint_every_steps`` optimizer steps and at the end
(atomic, checkpoint.py), ``run.json`` and ``log.jsonl`` (run_record.py). The data
order (sampler.py) and the flips (``(seed, step)``) depend neither on the process
count nor on a resumption, so a resumed run ends with the weights of an
uninterrupted one (on the CPU). What may be resumed or reused: resume.py.
The step itself is :func:`_step`; it syncs with the device once per optimizer step.
"""

from __future__ import annotations

import contextlib
import math
import os
import random
import time
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from show3d_kit.atomic import write_text_atomic
from show3d_kit.config import to_dict
from show3d_kit.datasets.feature_dataset import dataset_for
from show3d_kit.datasets.field_dataset import load_manifest, make_loader
from show3d_kit.datasets.flip import flip_batch, flip_decisions
from show3d_kit.errors import KitError
from show3d_kit.models.registry import ModelFactory, default_model_config_path, registry_factory
from show3d_kit.ownership import claim_folder
from show3d_kit.provenance import file_sha256, git_commit
from show3d_kit.training import checkpoint as ckpt
from show3d_kit.training import tracking
from show3d_kit.training.config import TrainConfig, load_train_config
from show3d_kit.training.distributed import World, barrier, setup, teardown
from show3d_kit.training.init_weights import load_init
from show3d_kit.training.optim import lr_factor, make_optimizer
from show3d_kit.training.requests import TrainRequest
from show3d_kit.training.resume import Request, checkpoint_to_resume, reusable
from show3d_kit.training.run_record import (
    LOG_JSONL,
    RUN_JSON,
    read_run,
    remove_run,
    run_complete,
    truncate_log,
    write_run,
)
from show3d_kit.training.sampler import StepBatchSampler
from show3d_kit.training.staleness import run_provenance

__all__ = ["RUN_JSON", "LOG_JSONL", "read_run", "run_complete", "train", "default_workers"]


@dataclass
class Run:
    """A run in progress: the model and optimizer, the step range and the bookkeeping."""

    req: Request
    world: World
    model: torch.nn.Module
    net: torch.nn.Module
    optimizer: torch.optim.Optimizer
    scheduler: torch.optim.lr_scheduler.LRScheduler
    steps_per_epoch: int
    total_steps: int
    start_step: int
    end_step: int
    accumulation: int
    info: dict[str, Any] = field(default_factory=dict)
    #: The run's TensorBoard folder (None: no writer).
    tensorboard_dir: Path | None = None

    @property
    def config(self) -> TrainConfig:
        return self.req.config


def train(request: TrainRequest, *, factory: ModelFactory | None = None) -> Path:
    """Train ``request.variant`` on its train manifest; returns ``RUN_DIR/checkpoint.pt`` (the last
    epoch's weights).

    A complete run made for the same request is returned as it is; a run made for
    another request (staleness.py) is refused, or redone from scratch with ``force``."""
    r = request
    if r.tensorboard_dir is not None:
        tracking.require_tensorboard()
    config = load_train_config(r.config_path, dict(r.overrides) or None)
    if r.workers is not None:
        config = replace(config, workers=int(r.workers))
    factory = factory or registry_factory()
    factory.check_variant(r.variant)
    model_config_path = (
        Path(r.model_config_path) if r.model_config_path else default_model_config_path(r.variant)
    )
    model_config = factory.resolve(model_config_path, dict(r.model_overrides or {}))
    train_manifest = Path(r.train_manifest)
    manifest_sha = file_sha256(train_manifest) if train_manifest.is_file() else None
    df = load_manifest(train_manifest)
    weights = Path(r.init_checkpoint) if r.init_checkpoint is not None else None
    base_sha = file_sha256(weights) if weights is not None and weights.is_file() else None
    provenance = run_provenance(
        variant=r.variant,
        config=config,
        model_config=model_config,
        train_manifest_sha256=manifest_sha,
        store=r.store,
        base_checkpoint_sha256=base_sha,
        scale=r.scale,
    )
    inputs = {
        "train_manifest": str(train_manifest),
        "train_manifest_sha256": manifest_sha,
        "store": str(r.store),
        "base_checkpoint": None if weights is None else str(weights),
        "base_checkpoint_sha256": base_sha,
    }
    req = Request(
        r.variant, config, model_config, df, train_manifest, Path(r.store), Path(r.out), provenance,
        inputs, Path(r.config_path), model_config_path, weights, r.resume, r.force,
    )  # fmt: skip
    if reusable(req):
        return req.checkpoint_path
    world = setup(config.device)
    try:
        tb = Path(r.tensorboard_dir) if r.tensorboard_dir is not None else None
        return _train(req, factory, world, tb)
    finally:
        teardown(world)


def _build_model(
    req: Request, factory: ModelFactory, world: World, resuming: bool
) -> torch.nn.Module:
    _seed_everything(req.config.seed)
    _deterministic(world.device)
    model = factory.build(req.variant, req.model_config)
    if getattr(model, "variant", req.variant) != req.variant:
        raise KitError(f"the model factory built variant {model.variant!r} for {req.variant!r}")
    if req.weights is not None and not resuming:
        load_init(model, ckpt.load_checkpoint(req.weights), req.variant, req.weights)
    return model.to(world.device)


def _wrap(model: torch.nn.Module, world: World, config: TrainConfig) -> torch.nn.Module:
    if not world.distributed:
        return model
    return torch.nn.parallel.DistributedDataParallel(
        model,
        device_ids=[world.device.index] if world.device.type == "cuda" else None,
        find_unused_parameters=config.ddp_find_unused_parameters,
    )


def _train(req: Request, factory: ModelFactory, world: World, tensorboard_dir: Path | None) -> Path:
    payload, redo = checkpoint_to_resume(req)
    barrier(world)
    if redo and world.is_main:
        remove_run(req.out)
    barrier(world)
    model = _build_model(req, factory, world, resuming=payload is not None)
    dataset = dataset_for(model, req.df, req.store)  # images, or cached features (frozen encoder)
    config, n = req.config, len(dataset)
    steps_per_epoch = n // config.global_batch
    if steps_per_epoch < 1:
        raise KitError(
            f"only {n} target rows, fewer than one global batch of {config.global_batch}",
            path=req.train_manifest,
        )
    total_steps = steps_per_epoch * config.epochs
    end_step = min(total_steps, config.max_steps) if config.max_steps else total_steps
    optimizer = make_optimizer(model, config)
    scheduler = torch.optim.lr_scheduler.LambdaLR(
        optimizer, lambda s: lr_factor(s, total_steps, config)
    )
    start_step = 0
    if payload is not None:
        ckpt.load_model_state(model, payload["model"], req.checkpoint_path)
        optimizer.load_state_dict(payload["optimizer"])
        scheduler.load_state_dict(payload["scheduler"])
        start_step = int(payload["step"])
        ckpt.set_rng_state(payload["rng"])
    run = Run(
        req, world, model, _wrap(model, world, config), optimizer, scheduler, steps_per_epoch,
        total_steps, start_step, end_step, config.accumulation(world.size),
        tensorboard_dir=tensorboard_dir,
    )  # fmt: skip
    _start_record(run, n, resumed=payload is not None)
    sampler = StepBatchSampler(
        n, config=config, rank=world.rank, world_size=world.size,
        start_step=start_step, end_step=end_step,
    )  # fmt: skip
    loader = make_loader(
        dataset,
        batch_sampler=sampler,
        workers=config.workers,
        seed=config.seed * 1000 + start_step,
        pin_memory=world.device.type == "cuda",
    )
    started = time.perf_counter()
    _loop(run, iter(loader))
    if start_step == end_step and payload is None:
        _save(run, end_step)
    _finish(run, time.perf_counter() - started)
    return req.checkpoint_path


def _start_record(run: Run, n: int, resumed: bool) -> None:
    """``run.json`` (status running) and the log, truncated to the resumed step."""
    req, world = run.req, run.world
    run.info = {
        "variant": req.variant,
        "status": "running",
        "git_commit": git_commit(),
        "train_config": to_dict(req.config),
        "train_config_path": str(req.config_path),
        "model_config": req.model_config,
        "model_config_path": str(req.model_config_path),
        "inputs": req.inputs,
        "provenance": req.provenance,
        "world_size": world.size,
        "device": str(world.device),
        "targets": n,
        "steps_per_epoch": run.steps_per_epoch,
        "total_steps": run.total_steps,
        "accumulation": run.accumulation,
        "schedule": req.config.schedule,
        "peak_memory_kind": tracking.peak_memory_kind(world.device),
    }
    if world.is_main:
        claim_folder(req.out, "train", accept=("finetune",))  # never a folder the kit did not make
        previous = read_run(req.out) or {}
        run.info["train_seconds"] = float(previous.get("train_seconds", 0.0)) if resumed else 0.0
        write_run(req.out, run.info)
        if resumed:
            truncate_log(req.out / LOG_JSONL, run.start_step)
        else:
            write_text_atomic(req.out / LOG_JSONL, "")
    barrier(world)


def _save(run: Run, step: int) -> None:
    req = run.req
    if run.world.is_main:
        payload = ckpt.make_payload(
            variant=req.variant,
            step=step,
            epoch=step // run.steps_per_epoch,
            total_steps=run.total_steps,
            sampler={
                "seed": req.config.seed,
                "steps_per_epoch": run.steps_per_epoch,
                "next_step": step,
            },
            model=run.model.state_dict(),
            optimizer=run.optimizer.state_dict(),
            scheduler=run.scheduler.state_dict(),
            rng=ckpt.rng_state(),
            train_config=to_dict(req.config),
            model_config=req.model_config,
            git_commit=run.info["git_commit"],
            inputs=req.inputs,
            provenance=req.provenance,
        )
        ckpt.save_checkpoint(req.checkpoint_path, payload)
    barrier(run.world)


def _step(run: Run, batches: Iterator[dict[str, Any]], step: int) -> dict[str, torch.Tensor]:
    """One optimizer step: micro-batches with paired flips, gradients accumulated, clipped, applied.

    Returns the step's mean loss parts and the gradient norm, still on the device."""
    config, world, device = run.config, run.world, run.world.device
    per_rank = config.global_batch // world.size
    flips = flip_decisions(config.seed, step, config.global_batch, config.flip_probability)
    flips = flips[world.rank * per_rank : (world.rank + 1) * per_rank]
    use_bf16 = config.bf16 and device.type == "cuda"
    run.optimizer.zero_grad(set_to_none=True)
    run.model.training_step = step
    totals: dict[str, torch.Tensor] = {}
    for m in range(run.accumulation):
        batch = _to_device(next(batches), device)
        batch = flip_batch(batch, flips[m * config.micro_batch : (m + 1) * config.micro_batch])
        last = m == run.accumulation - 1
        with contextlib.nullcontext() if last or not world.distributed else run.net.no_sync():
            with torch.autocast(device_type="cuda", dtype=torch.bfloat16, enabled=use_bf16):
                outputs = run.net(batch)
                loss, parts = run.model.loss(batch, outputs)
            (loss.float() / run.accumulation).backward()
        for key, value in {"loss": loss, **parts}.items():
            value = torch.as_tensor(value, device=device).detach().float() / run.accumulation
            totals[key] = totals[key] + value if key in totals else value
    for p in getattr(run.model, "frozen_at", lambda _step: [])(step):  # the selector warm-up:
        p.grad = None  # no gradient, so AdamW neither moves nor decays it, and the clip ignores it
    # The gradient norm of every step (clipped to grad_clip_norm when set; measured only when 0).
    max_norm = config.grad_clip_norm if config.grad_clip_norm > 0 else math.inf
    totals["grad_norm"] = torch.nn.utils.clip_grad_norm_(run.model.parameters(), max_norm).detach()
    return totals


def _synced(run: Run, totals: dict[str, torch.Tensor], step: int) -> dict[str, float]:
    """The step's numbers on the host, with one device sync (and one all-reduce under DDP)."""
    keys = sorted(totals)
    values = torch.stack([totals[k].reshape(()) for k in keys])
    if run.world.distributed:
        torch.distributed.all_reduce(values)
        values = values / run.world.size
    out = dict(zip(keys, values.tolist()))
    if not all(math.isfinite(v) for v in out.values()):
        raise KitError(f"loss is not finite at step {step}: {out}", path=run.req.out)
    return out


def _loop(run: Run, batches: Iterator[dict[str, Any]]) -> None:
    config, world = run.config, run.world
    progress = None
    if world.is_main and config.progress:
        from show3d_kit.progress import progress_bar

        progress = progress_bar(
            total=run.end_step, initial=run.start_step, desc=f"train {run.req.variant}",
            unit="step", dynamic_ncols=True,
        )  # fmt: skip
    run.net.train()
    log_file = open(run.req.out / LOG_JSONL, "a", encoding="utf-8") if world.is_main else None
    board = None
    if world.is_main and run.tensorboard_dir is not None:
        board = tracking.TensorBoardWriter(run.tensorboard_dir)
    clock = tracking.StepClock(batches)
    try:
        for step in range(run.start_step, run.end_step):
            numbers = _synced(run, _step(run, clock, step), step)
            lrs = {
                f"lr_{g.get('name', i)}": g["lr"] for i, g in enumerate(run.optimizer.param_groups)
            }
            run.optimizer.step()
            run.scheduler.step()
            done = step + 1
            timing = clock.lap(config.global_batch)
            if log_file is not None:
                epoch = step // run.steps_per_epoch + 1
                line = {"step": done, "epoch": epoch, **numbers, **lrs, **timing}
                line["peak_memory_bytes"] = tracking.peak_memory_bytes(world.device)
                log_file.write(tracking.log_json_line(line))
                log_file.flush()
                if board is not None:
                    board.log(line)
            if progress is not None:
                progress.update(1)
                progress.set_postfix(loss=f"{numbers['loss']:.3g}", refresh=False)
            if done % config.checkpoint_every_steps == 0 or done == run.end_step:
                _save(run, done)
            clock.lap(0)  # a checkpoint's write is not the next step's time
    finally:
        if log_file is not None:
            log_file.close()
        if board is not None:
            board.close()
        if progress is not None:
            progress.close()


def _finish(run: Run, elapsed_s: float) -> None:
    if run.world.is_main:
        path = run.req.checkpoint_path
        run.info["status"] = "complete" if run.end_step == run.total_steps else "stopped"
        run.info["steps_done"] = run.end_step
        run.info["train_seconds"] = run.info.get("train_seconds", 0.0) + elapsed_s
        run.info["checkpoint"] = str(path)
        run.info["checkpoint_sha256"] = file_sha256(path)
        write_run(run.req.out, run.info)
    barrier(run.world)


def _seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % (2**32))
    torch.manual_seed(seed)


def _deterministic(device: torch.device) -> None:
    if device.type == "cpu":
        torch.use_deterministic_algorithms(True, warn_only=True)
    else:
        torch.backends.cudnn.benchmark = True


def _to_device(batch: dict[str, Any], device: torch.device) -> dict[str, Any]:
    return {
        k: (v.to(device, non_blocking=True) if torch.is_tensor(v) else v) for k, v in batch.items()
    }


def default_workers() -> int:
    """A sensible worker count for this machine (half the cores, at most 8)."""
    return max(0, min(8, (os.cpu_count() or 2) // 2))
