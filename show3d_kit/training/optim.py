"""The optimiser and learning-rate schedule of training (Experiments, "Protocol"): AdamW with the
backbone and the head at their own rates, linear warm-up, then cosine decay or flat."""

from __future__ import annotations

import math

import torch

from show3d_kit.errors import KitError
from show3d_kit.training.config import TrainConfig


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
    """AdamW with the backbone at ``lr_backbone``, the surface selection (φ, q, r of a
    full_jssr model) at ``lr_head x selector_lr_multiplier`` and everything else at ``lr_head``."""
    backbone = [p for p in model.backbone_parameters() if p.requires_grad]
    seen = {id(p) for p in backbone}
    surface = getattr(model, "surface", None)
    selector = [] if surface is None else [p for p in surface.parameters() if p.requires_grad]
    selector = [p for p in selector if id(p) not in seen]
    seen |= {id(p) for p in selector}
    head = [p for p in model.head_parameters() if p.requires_grad and id(p) not in seen]
    seen |= {id(p) for p in head}
    head += [p for p in model.parameters() if p.requires_grad and id(p) not in seen]
    groups = [
        {"params": backbone, "lr": config.lr_backbone, "name": "backbone"},
        {"params": head, "lr": config.lr_head, "name": "head"},
        {
            "params": selector,
            "lr": config.lr_head * config.selector_lr_multiplier,
            "name": "selector",
        },
    ]
    groups = [g for g in groups if g["params"]]
    if not groups:
        raise KitError("the model has no trainable parameters")
    for g in groups:
        g["initial_lr"] = g["lr"]
    return torch.optim.AdamW(groups, weight_decay=config.weight_decay)
