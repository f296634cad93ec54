"""The training configuration: one frozen dataclass, loaded from ``pipelines/train/*.toml``.

Defaults are the paper's protocol (Experiments, "Protocol"): AdamW, backbone/head
learning rates 1e-5/1e-4, global batch 16, eight epochs, paired flipping, the
last epoch reported without model selection. ``micro_batch`` is what one process
holds at once; the difference to ``global_batch`` is made up by gradient
accumulation (``global_batch = micro_batch * accumulation * world_size``).
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from show3d_kit.config import from_dict, in_range, load_config, to_dict
from show3d_kit.constants import PAPER_EPOCHS, PAPER_GLOBAL_BATCH, PAPER_LR_BACKBONE, PAPER_LR_HEAD
from show3d_kit.errors import KitError

SCHEDULES = ("cosine", "constant")
DEVICES = ("auto", "cpu", "cuda")

#: Keys that may change between a run and its resumption (they do not change the result).
RESUME_FREE_KEYS = frozenset({"workers", "checkpoint_every_steps", "progress", "max_steps"})


@dataclass(frozen=True)
class TrainConfig:
    """Everything that decides a training run besides the model config and the data."""

    epochs: int = field(default=PAPER_EPOCHS, metadata=in_range(ge=1))
    global_batch: int = field(default=PAPER_GLOBAL_BATCH, metadata=in_range(ge=1))
    micro_batch: int = field(default=PAPER_GLOBAL_BATCH, metadata=in_range(ge=1))
    lr_backbone: float = field(default=PAPER_LR_BACKBONE, metadata=in_range(ge=0.0))
    lr_head: float = field(default=PAPER_LR_HEAD, metadata=in_range(ge=0.0))
    weight_decay: float = field(default=0.05, metadata=in_range(ge=0.0))
    #: "cosine": linear warm-up over ``warmup_steps`` then cosine decay to
    #: ``min_lr_fraction`` of the peak at the last step; "constant": warm-up then flat.
    schedule: str = "cosine"
    warmup_steps: int = field(default=0, metadata=in_range(ge=0))
    min_lr_fraction: float = field(default=0.0, metadata=in_range(ge=0.0, le=1.0))
    #: The surface selection's learning rate (φ, q, r of full_jssr) as a multiple of
    #: ``lr_head`` (issue 23); 1: the paper's single head rate.
    selector_lr_multiplier: float = field(default=1.0, metadata=in_range(gt=0.0))
    #: Clip the gradient norm to this (0: no clipping).
    grad_clip_norm: float = field(default=1.0, metadata=in_range(ge=0.0))
    #: Probability of the paired horizontal flip of a training sample (flip.py).
    flip_probability: float = field(default=0.5, metadata=in_range(ge=0.0, le=1.0))
    seed: int = 0
    #: Write RUN_DIR/checkpoint.pt every so many optimizer steps (and at the end).
    checkpoint_every_steps: int = field(default=200, metadata=in_range(ge=1))
    #: DataLoader worker processes (0: load in the training process).
    workers: int = field(default=2, metadata=in_range(ge=0))
    device: str = "auto"
    #: bf16 autocast where a GPU is used (never on the CPU).
    bf16: bool = True
    #: Whether DDP looks for parameters a variant leaves unused in a step.
    ddp_find_unused_parameters: bool = (
        False  # every parameter gets a gradient (tests/test_models_variants.py)
    )
    #: Stop after this many optimizer steps (0: no limit); for tests and dry runs.
    max_steps: int = field(default=0, metadata=in_range(ge=0))
    progress: bool = True

    def __post_init__(self) -> None:
        if self.schedule not in SCHEDULES:
            raise ValueError(f"schedule {self.schedule!r} is not one of {', '.join(SCHEDULES)}")
        if self.device not in DEVICES:
            raise ValueError(f"device {self.device!r} is not one of {', '.join(DEVICES)}")
        for name in ("epochs", "global_batch", "micro_batch", "checkpoint_every_steps"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1, got {getattr(self, name)}")
        if self.workers < 0 or self.max_steps < 0 or self.warmup_steps < 0:
            raise ValueError("workers, max_steps and warmup_steps must not be negative")
        if not 0.0 <= self.flip_probability <= 1.0:
            raise ValueError(f"flip_probability must lie in [0, 1], got {self.flip_probability}")

    def accumulation(self, world_size: int = 1) -> int:
        """Micro-batches per optimizer step and process; the global batch must split evenly."""
        per_step = self.micro_batch * world_size
        if self.global_batch % per_step:
            raise KitError(
                f"global_batch {self.global_batch} is not a multiple of micro_batch {self.micro_batch}"
                f" x {world_size} process(es)"
            )
        return self.global_batch // per_step


def parse_overrides(items: tuple[str, ...] | list[str]) -> tuple[dict[str, Any], dict[str, Any]]:
    """``--set key=value`` pairs as ``(train overrides, model overrides)``.

    Values are TOML literals (``1e-4``, ``true``, ``[64, 80]``, ``"cosine"``); a bare
    word is taken as a string. Keys starting ``model.`` go to the model config.
    """
    train: dict[str, Any] = {}
    model: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise KitError(f"--set expects key=value, got {item!r}")
        try:
            value = tomllib.loads(f"v = {raw.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw.strip()
        if key.startswith("model."):
            model[key[len("model.") :]] = value
        else:
            train[key] = value
    return train, model


def load_train_config(path: str | Path, overrides: dict[str, Any] | None = None) -> TrainConfig:
    """Load ``pipelines/train/*.toml`` (unknown keys rejected) with ``--set`` overrides."""
    return load_config(TrainConfig, path, overrides)


def train_config_from_dict(data: dict[str, Any]) -> TrainConfig:
    """Rebuild a config stored in a checkpoint."""
    return from_dict(TrainConfig, data)


__all__ = [
    "TrainConfig",
    "load_train_config",
    "parse_overrides",
    "train_config_from_dict",
    "to_dict",
    "RESUME_FREE_KEYS",
]
