"""The training loop (Experiments, "Protocol"): AdamW, two learning rates, paired flipping, epoch 8.

One run trains one variant on one train manifest and writes ``RUN_DIR``:

- ``checkpoint.pt``: every ``checkpoint_every_steps`` optimizer steps and at the end
  (atomic; see checkpoint.py); ``--resume`` continues from it at the same step;
- ``run.json``: variant, resolved train and model configs, git commit, sha256 of
  the input manifest, status (``running`` / ``complete``), steps and timings;
- ``log.jsonl``: one line per optimizer step (losses, learning rates).

Data order: the targets are permuted once per epoch by a generator seeded with
``(seed, epoch)``; optimizer step ``s`` of epoch ``e`` takes the global batch
``perm[s*G:(s+1)*G]`` (the last partial batch of an epoch is dropped), each
process its contiguous slice, in micro-batches. Flip decisions are seeded by
``(seed, step)``. Nothing depends on the process count or on a resumption, so
a resumed run ends with the weights of an uninterrupted one (on the CPU).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import random
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Sampler

from show3d_kit.atomic import write_text_atomic
from show3d_kit.config import to_dict
from show3d_kit.errors import KitError
from show3d_kit.provenance import file_sha256, git_commit
from show3d_kit.training import checkpoint as ckpt
from show3d_kit.training.config import RESUME_FREE_KEYS, TrainConfig, load_train_config
from show3d_kit.training.dataset import load_manifest, make_loader
from show3d_kit.training.distributed import World, barrier, setup, teardown
from show3d_kit.training.factory import ModelFactory, default_model_config_path, registry_factory
from show3d_kit.training.feature_dataset import dataset_for
from show3d_kit.training.flip import flip_batch, flip_decisions

RUN_JSON = "run.json"
LOG_JSONL = "log.jsonl"


def epoch_permutation(n: int, seed: int, epoch: int) -> np.ndarray:
    """The order of the ``n`` targets in ``epoch`` (seeded by ``(seed, epoch)``)."""
    return np.random.default_rng([int(seed), int(epoch), 0x5EED]).permutation(n)


class StepBatchSampler(Sampler[list[int]]):
    """Micro-batches of this process for optimizer steps ``start_step .. end_step - 1``."""

    def __init__(
        self,
        n: int,
        *,
        config: TrainConfig,
        rank: int,
        world_size: int,
        start_step: int,
        end_step: int,
    ) -> None:
        self.n = n
        self.global_batch = config.global_batch
        self.micro_batch = config.micro_batch
        self.accumulation = config.accumulation(world_size)
        self.rank = rank
        self.world_size = world_size
        self.seed = config.seed
        self.start_step = start_step
        self.end_step = end_step
        self.steps_per_epoch = n // config.global_batch

    def __len__(self) -> int:
        return max(0, self.end_step - self.start_step) * self.accumulation

    def share(self, step: int) -> np.ndarray:
        """This process's indices of the global batch of ``step``."""
        epoch, j = divmod(step, self.steps_per_epoch)
        perm = epoch_permutation(self.n, self.seed, epoch)
        batch = perm[j * self.global_batch : (j + 1) * self.global_batch]
        per_rank = self.global_batch // self.world_size
        return batch[self.rank * per_rank : (self.rank + 1) * per_rank]

    def __iter__(self) -> Iterator[list[int]]:
        for step in range(self.start_step, self.end_step):
            share = self.share(step)
            for m in range(self.accumulation):
                yield share[m * self.micro_batch : (m + 1) * self.micro_batch].tolist()


def lr_factor(step: int, total_steps: int, config: TrainConfig) -> float:
    """Multiplier of the peak learning rates after ``step`` optimizer steps (linear warm-up, then cosine or flat)."""
    if config.warmup_steps and step < config.warmup_steps:
        return (step + 1) / config.warmup_steps
    if config.schedule == "constant":
        return 1.0
    span = max(1, total_steps - config.warmup_steps)
    progress = min(1.0, (step - config.warmup_steps) / span)
    floor = config.min_lr_fraction
    return floor + (1.0 - floor) * 0.5 * (1.0 + math.cos(math.pi * progress))


def make_optimizer(model: torch.nn.Module, config: TrainConfig) -> torch.optim.AdamW:
    """AdamW with the backbone at ``lr_backbone`` and everything else at ``lr_head``."""
    backbone = [p for p in model.backbone_parameters() if p.requires_grad]
    seen = {id(p) for p in backbone}
    head = [p for p in model.head_parameters() if p.requires_grad and id(p) not in seen]
    seen |= {id(p) for p in head}
    head += [p for p in model.parameters() if p.requires_grad and id(p) not in seen]
    groups = [
        {"params": backbone, "lr": config.lr_backbone, "name": "backbone"},
        {"params": head, "lr": config.lr_head, "name": "head"},
    ]
    groups = [g for g in groups if g["params"]]
    if not groups:
        raise KitError("the model has no trainable parameters")
    for g in groups:
        g["initial_lr"] = g["lr"]
    return torch.optim.AdamW(groups, weight_decay=config.weight_decay)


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


def _config_differences(
    old: dict[str, Any], new: dict[str, Any], free: frozenset[str] = frozenset()
) -> list[str]:
    keys = sorted(set(old) | set(new))
    return [k for k in keys if k not in free and _plain(old.get(k)) != _plain(new.get(k))]


def _plain(value: Any) -> Any:
    return json.loads(json.dumps(value, default=str))


def _truncate_log(path: Path, last_step: int) -> None:
    if not path.is_file():
        return
    keep = []
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            if json.loads(line)["step"] <= last_step:
                keep.append(line)
        except (ValueError, KeyError):
            break
    write_text_atomic(path, "".join(f"{line}\n" for line in keep))


def read_run(run_dir: str | Path) -> dict[str, Any] | None:
    """``RUN_DIR/run.json`` or None."""
    path = Path(run_dir) / RUN_JSON
    if not path.is_file():
        return None
    return json.loads(path.read_text(encoding="utf-8"))


def run_complete(run_dir: str | Path) -> bool:
    """Whether the run in ``run_dir`` finished all its steps (its checkpoint is the final one)."""
    info = read_run(run_dir)
    return bool(
        info
        and info.get("status") == "complete"
        and (Path(run_dir) / ckpt.CHECKPOINT_NAME).is_file()
    )


def train(
    variant: str,
    config_path: str | Path,
    train_manifest: str | Path,
    store: str | Path,
    out: str | Path,
    *,
    model_config_path: str | Path | None = None,
    resume: bool = False,
    weights: str | Path | None = None,
    workers: int | None = None,
    overrides: dict[str, Any] | None = None,
    model_overrides: dict[str, Any] | None = None,
    factory: ModelFactory | None = None,
) -> Path:
    """Train ``variant`` on ``train_manifest``; returns ``RUN_DIR/checkpoint.pt`` (the last epoch's weights)."""
    out = Path(out)
    config = load_train_config(config_path, overrides)
    if workers is not None:
        config = replace(config, workers=int(workers))
    factory = factory or registry_factory()
    factory.check_variant(variant)
    model_config_path = (
        Path(model_config_path) if model_config_path else default_model_config_path(variant)
    )
    model_config = factory.resolve(model_config_path, dict(model_overrides or {}))
    train_manifest = Path(train_manifest)
    manifest_sha = file_sha256(train_manifest) if train_manifest.is_file() else None
    df = load_manifest(train_manifest)

    world = setup(config.device)
    try:
        return _train(
            variant,
            config,
            model_config,
            df,
            train_manifest,
            manifest_sha,
            Path(store),
            out,
            resume=resume,
            weights=weights,
            factory=factory,
            world=world,
            config_path=Path(config_path),
            model_config_path=model_config_path,
        )
    finally:
        teardown(world)


def _train(
    variant: str,
    config: TrainConfig,
    model_config: dict[str, Any],
    df: Any,
    train_manifest: Path,
    manifest_sha: str | None,
    store: Path,
    out: Path,
    *,
    resume: bool,
    weights: str | Path | None,
    factory: ModelFactory,
    world: World,
    config_path: Path,
    model_config_path: Path,
) -> Path:
    checkpoint_path = out / ckpt.CHECKPOINT_NAME
    payload: dict[str, Any] | None = None
    if checkpoint_path.is_file():
        if not resume:
            raise KitError(
                "already holds a checkpoint; pass --resume to continue it, or choose another --out",
                path=out,
            )
        payload = ckpt.load_checkpoint(checkpoint_path)
        ckpt.check_variant(payload, variant, checkpoint_path)
        if payload.get("inputs", {}).get("train_manifest_sha256") != manifest_sha:
            raise KitError(
                "checkpoint was trained on another train manifest (sha256 differs)",
                path=checkpoint_path,
            )
        diff = _config_differences(payload["train_config"], to_dict(config), RESUME_FREE_KEYS)
        diff += [f"model.{k}" for k in _config_differences(payload["model_config"], model_config)]
        if diff:
            raise KitError(
                f"config differs from the checkpoint's in {', '.join(diff)}", path=checkpoint_path
            )

    _seed_everything(config.seed)
    _deterministic(world.device)
    model = factory.build(variant, model_config)
    if getattr(model, "variant", variant) != variant:
        raise KitError(f"the model factory built variant {model.variant!r} for {variant!r}")
    if weights is not None and payload is None:
        init = ckpt.load_checkpoint(weights)
        ckpt.check_variant(init, variant, weights)
        ckpt.load_model_state(model, init["model"], weights)
    model.to(world.device)

    dataset = dataset_for(model, df, store)  # images, or cached features (encoder = "frozen")
    n = len(dataset)
    accumulation = config.accumulation(world.size)
    steps_per_epoch = n // config.global_batch
    if steps_per_epoch < 1:
        raise KitError(
            f"only {n} target rows, fewer than one global batch of {config.global_batch}",
            path=train_manifest,
        )
    total_steps = steps_per_epoch * config.epochs
    end_step = min(total_steps, config.max_steps) if config.max_steps else total_steps

    optimizer = make_optimizer(model, config)
    scheduler = torch.optim.lr_scheduler.LambdaLR(
        optimizer, lambda s: lr_factor(s, total_steps, config)
    )
    start_step = 0
    if payload is not None:
        ckpt.load_model_state(model, payload["model"], checkpoint_path)
        optimizer.load_state_dict(payload["optimizer"])
        scheduler.load_state_dict(payload["scheduler"])
        start_step = int(payload["step"])
        ckpt.set_rng_state(payload["rng"])

    net: torch.nn.Module = model
    if world.distributed:
        net = torch.nn.parallel.DistributedDataParallel(
            model,
            device_ids=[world.device.index] if world.device.type == "cuda" else None,
            find_unused_parameters=config.ddp_find_unused_parameters,
        )

    sampler = StepBatchSampler(
        n,
        config=config,
        rank=world.rank,
        world_size=world.size,
        start_step=start_step,
        end_step=end_step,
    )
    loader = make_loader(
        dataset,
        batch_sampler=sampler,
        workers=config.workers,
        seed=config.seed * 1000 + start_step,
        pin_memory=world.device.type == "cuda",
    )
    use_bf16 = config.bf16 and world.device.type == "cuda"

    inputs = {
        "train_manifest": str(train_manifest),
        "train_manifest_sha256": manifest_sha,
        "store": str(store),
    }
    run_info: dict[str, Any] = {
        "variant": variant,
        "status": "running",
        "git_commit": git_commit(),
        "train_config": to_dict(config),
        "train_config_path": str(config_path),
        "model_config": model_config,
        "model_config_path": str(model_config_path),
        "inputs": inputs,
        "world_size": world.size,
        "device": str(world.device),
        "targets": n,
        "steps_per_epoch": steps_per_epoch,
        "total_steps": total_steps,
        "accumulation": accumulation,
        "schedule": config.schedule,
    }
    log_path = out / LOG_JSONL
    if world.is_main:
        out.mkdir(parents=True, exist_ok=True)
        previous = read_run(out) or {}
        run_info["train_seconds"] = (
            float(previous.get("train_seconds", 0.0)) if payload is not None else 0.0
        )
        write_text_atomic(out / RUN_JSON, json.dumps(run_info, indent=2, default=str) + "\n")
        if payload is not None:
            _truncate_log(log_path, start_step)
        else:
            write_text_atomic(log_path, "")
    barrier(world)

    def save(step: int) -> None:
        if world.is_main:
            ckpt.save_checkpoint(
                checkpoint_path,
                ckpt.make_payload(
                    variant=variant,
                    step=step,
                    epoch=step // steps_per_epoch,
                    total_steps=total_steps,
                    sampler={
                        "seed": config.seed,
                        "steps_per_epoch": steps_per_epoch,
                        "next_step": step,
                    },
                    model=model.state_dict(),
                    optimizer=optimizer.state_dict(),
                    scheduler=scheduler.state_dict(),
                    rng=ckpt.rng_state(),
                    train_config=to_dict(config),
                    model_config=model_config,
                    git_commit=run_info["git_commit"],
                    inputs=inputs,
                ),
            )
        barrier(world)

    progress = None
    if world.is_main and config.progress:
        from tqdm import tqdm

        progress = tqdm(
            total=end_step,
            initial=start_step,
            desc=f"train {variant}",
            unit="step",
            dynamic_ncols=True,
        )
    started = time.perf_counter()
    net.train()
    batches = iter(loader)
    per_rank = config.global_batch // world.size
    log_file = open(log_path, "a", encoding="utf-8") if world.is_main else None
    try:
        for step in range(start_step, end_step):
            optimizer.zero_grad(set_to_none=True)
            flips = flip_decisions(config.seed, step, config.global_batch, config.flip_probability)
            flips = flips[world.rank * per_rank : (world.rank + 1) * per_rank]
            totals: dict[str, float] = {}
            for m in range(accumulation):
                batch = _to_device(next(batches), world.device)
                mask = flips[m * config.micro_batch : (m + 1) * config.micro_batch].to(world.device)
                batch = flip_batch(batch, mask)
                sync = contextlib.nullcontext()
                if world.distributed and m < accumulation - 1:
                    sync = net.no_sync()  # type: ignore[operator]
                with sync:
                    with torch.autocast(device_type="cuda", dtype=torch.bfloat16, enabled=use_bf16):
                        outputs = net(batch)
                        loss, parts = model.loss(batch, outputs)
                    (loss.float() / accumulation).backward()
                totals["loss"] = totals.get("loss", 0.0) + float(loss.detach()) / accumulation
                for key, value in parts.items():
                    totals[key] = (
                        totals.get(key, 0.0)
                        + float(torch.as_tensor(value).detach().float()) / accumulation
                    )
            if not all(math.isfinite(v) for v in totals.values()):
                raise KitError(f"loss is not finite at step {step}: {totals}", path=out)
            if config.grad_clip_norm > 0:
                grad_norm = float(
                    torch.nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip_norm)
                )
            else:
                grad_norm = float("nan")
            lrs = {f"lr_{g.get('name', i)}": g["lr"] for i, g in enumerate(optimizer.param_groups)}
            optimizer.step()
            scheduler.step()
            done = step + 1
            if world.distributed:
                keys = sorted(totals)
                t = torch.tensor(
                    [totals[k] for k in keys], dtype=torch.float64, device=world.device
                )
                torch.distributed.all_reduce(t)
                totals = {k: float(v) / world.size for k, v in zip(keys, t.tolist())}
            if log_file is not None:
                record = {
                    "step": done,
                    "epoch": step // steps_per_epoch + 1,
                    **totals,
                    "grad_norm": grad_norm,
                    **lrs,
                }
                log_file.write(json.dumps(record) + "\n")
                log_file.flush()
            if progress is not None:
                progress.update(1)
                progress.set_postfix(loss=f"{totals['loss']:.3g}", refresh=False)
            if done % config.checkpoint_every_steps == 0 or done == end_step:
                save(done)
    finally:
        if log_file is not None:
            log_file.close()
        if progress is not None:
            progress.close()
    if start_step == end_step and payload is None:
        save(end_step)
    elapsed = time.perf_counter() - started
    if world.is_main:
        run_info["status"] = "complete" if end_step == total_steps else "stopped"
        run_info["steps_done"] = end_step
        run_info["train_seconds"] = run_info.get("train_seconds", 0.0) + elapsed
        run_info["checkpoint"] = str(checkpoint_path)
        run_info["checkpoint_sha256"] = file_sha256(checkpoint_path)
        write_text_atomic(out / RUN_JSON, json.dumps(run_info, indent=2, default=str) + "\n")
    barrier(world)
    return checkpoint_path


def default_workers() -> int:
    """A sensible worker count for this machine (half the cores, at most 8)."""
    return max(0, min(8, (os.cpu_count() or 2) // 2))
