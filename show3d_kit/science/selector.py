"""The selector-only check of the JSSR surface selection (``show3d-kit diagnose --selector-only``).

Does the selection learn its target when nothing else moves? From a ``full_jssr``
checkpoint, on ``samples`` target samples of a manifest (training samples: an
overfitting check, measured on the samples it trains on):

1. the trunk runs once, frozen; the inputs of the surface selector (joint
   representations, the support built around ``f̂par``, the current-frame maps, the
   cameras) and the predicted joints are cached;
2. only the selection's own parameters train (``phi``, the query ``q`` and the quality
   ``r`` of ``eq:pair-feature`` / ``eq:surface-score``), with Adam, on ``KL(π || P)``
   alone (``eq:soft-target``; σ = ``sigma_mm``, the checkpoint's ``surface_sigma_mm``
   by default);
3. before and after: ``KL(π || P)`` (nats, mean over target joints), ``H(P) / H(uniform)``
   (uniform over the valid candidates), and the ADE (mm) of ``f̂par``, ``f̂surf``, the field
   ``P = π`` would give (``target_surf``) and the oracle (the best candidate).

If the KL does not fall well below its start, either no gradient reaches the logits or
the score cannot represent π; ``f̂surf`` then tells how far the learnt P gets towards
``P = π``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from show3d_kit.constants import MM_PER_M
from show3d_kit.models.losses import kl_to_selection, soft_target


@dataclass
class SelectorInputs:
    args: tuple[Any, ...]  # the selector's positional inputs
    joints_mm: torch.Tensor  # (B, 2, 21, 3) predicted joints
    field_par_mm: torch.Tensor  # (B, 2, 21, 3)
    field_gt_mm: torch.Tensor  # (B, 2, 21, 3)
    mask: torch.Tensor  # (B, 2) target hands with a valid candidate (set after the first pass)
    pi: torch.Tensor | None = None


def cache_selector_inputs(model: torch.nn.Module, loader: Any) -> list[SelectorInputs]:
    """Run the frozen trunk once per batch and keep what the selector reads."""
    captured: list[tuple[Any, ...]] = []
    hook = model.surface.register_forward_pre_hook(  # type: ignore[union-attr]
        lambda _module, args: captured.append(args)
    )
    cached = []
    try:
        with torch.no_grad():
            for batch in loader:
                out = model(batch)
                cached.append(
                    SelectorInputs(
                        captured.pop(),
                        out["joints_cam0_mm"].float(),
                        out["field_par_cam0_mm"].float(),
                        batch["field_cam0_mm"].float(),
                        batch["has_target"].bool() & out["support_valid"].any(-1),
                    )
                )
    finally:
        hook.remove()
    return cached


def measure_selection(selector: torch.nn.Module, cached: list[SelectorInputs]) -> dict[str, float]:
    """The check's numbers (module docstring) over every target joint of ``cached``."""
    sums = {k: 0.0 for k in ("kl", "entropy_ratio", "par", "surf", "target_surf", "oracle_surf")}
    joints_seen = 0
    with torch.no_grad():
        for c in cached:
            res = selector(*c.args)
            support = c.args[1]
            cands, valid = support.candidates_cam0_m, res.valid
            assert c.pi is not None
            m = c.mask
            kl = kl_to_selection(c.pi, res.logits, valid)  # (B, 2, 21)
            n_valid = valid.sum(-1).clamp(min=2).to(kl.dtype)[..., None]  # (B, 2, 1)
            ratio = res.entropy / torch.log(n_valid)
            fields = {
                "par": c.field_par_mm,
                "surf": MM_PER_M * res.endpoint_cam0_m - c.joints_mm,
                "target_surf": MM_PER_M * (c.pi @ torch.where(valid[..., None], cands, 0.0))
                - c.joints_mm,
            }
            e_gt = (c.joints_mm + c.field_gt_mm) / MM_PER_M
            d = torch.cdist(e_gt.flatten(0, 1), cands.flatten(0, 1)).unflatten(0, e_gt.shape[:2])
            d = torch.where(valid[:, :, None, :], d, torch.full_like(d, math.inf))
            sums["oracle_surf"] += float((MM_PER_M * d.min(-1).values)[m].sum())
            sums["kl"] += float(kl[m].sum())
            sums["entropy_ratio"] += float(ratio[m].sum())
            for key, f in fields.items():
                sums[key] += float(torch.linalg.norm(f - c.field_gt_mm, dim=-1)[m].sum())
            joints_seen += int(m.sum()) * c.joints_mm.shape[2]
    n = max(joints_seen, 1)
    return {
        "kl_pi_p": sums["kl"] / n,
        "entropy_p_over_uniform": sums["entropy_ratio"] / n,
        "ade_mm": {k: sums[k] / n for k in ("par", "surf", "target_surf", "oracle_surf")},
    }


def train_selector_only(
    model: torch.nn.Module,
    loader: Any,
    *,
    steps: int,
    lr: float,
    sigma_mm: float,
    seed: int = 0,
) -> dict[str, Any]:
    """Steps 1 to 3 of the module docstring on a built ``full_jssr`` model; the result dict.

    The model's surface selector is trained in place (its other parameters stay as they are)."""
    selector = model.surface  # type: ignore[union-attr]
    if selector is None:
        raise ValueError("the selector-only check needs a full_jssr model")
    model.eval()
    for p in model.parameters():
        p.requires_grad_(False)
    cached = cache_selector_inputs(model, loader)
    for c in cached:
        support = c.args[1]
        with torch.no_grad():
            valid = selector(*c.args).valid
        c.pi = soft_target(support.candidates_cam0_m, c.joints_mm, c.field_gt_mm, valid, sigma_mm)
    before = measure_selection(selector, cached)
    params = list(selector.parameters())
    for p in params:
        p.requires_grad_(True)
    torch.manual_seed(seed)
    optim = torch.optim.Adam(params, lr=lr)
    trace = []
    gradient_reached = False
    for step in range(steps):
        c = cached[step % len(cached)]
        res = selector(*c.args)
        assert c.pi is not None
        per_hand = kl_to_selection(c.pi, res.logits, res.valid).mean(-1)  # (B, 2)
        loss = (per_hand * c.mask).sum() / c.mask.sum().clamp(min=1)
        optim.zero_grad(set_to_none=True)
        if loss.requires_grad:
            loss.backward()
            gradient_reached = gradient_reached or any(
                p.grad is not None and bool(p.grad.abs().sum() > 0) for p in params
            )
            optim.step()
        trace.append(float(loss.detach()))
    for p in params:
        p.requires_grad_(False)
    after = measure_selection(selector, cached)
    return {
        "sigma_mm": float(sigma_mm),
        "steps": int(steps),
        "lr": float(lr),
        "samples": sum(int(c.joints_mm.shape[0]) for c in cached),
        "target_hands": sum(int(c.mask.sum()) for c in cached),
        "gradient_reached_selection": gradient_reached,
        "before": before,
        "after": after,
        "kl_trace": trace,
    }


def selector_only_check(
    checkpoint: Path,
    manifest: Path,
    store: Path,
    *,
    samples: int = 64,
    steps: int = 400,
    lr: float = 3e-3,
    sigma_mm: float | None = None,
    batch_size: int = 16,
    seed: int = 0,
) -> dict[str, Any]:
    """:func:`train_selector_only` of a ``full_jssr`` checkpoint on the first ``samples`` target
    samples of ``manifest``; ``sigma_mm`` None: the checkpoint's ``surface_sigma_mm``."""
    from torch.utils.data import Subset

    from show3d_kit.datasets.feature_dataset import dataset_for
    from show3d_kit.datasets.field_dataset import load_manifest, make_loader
    from show3d_kit.errors import KitError
    from show3d_kit.inference.predict import predictor
    from show3d_kit.models.registry import registry_factory
    from show3d_kit.training import checkpoint as ckpt

    if samples < 1 or steps < 0 or batch_size < 1 or not lr > 0:
        raise KitError("selector-only: need samples >= 1, steps >= 0, batch size >= 1, lr > 0")
    if sigma_mm is not None and not sigma_mm > 0:
        raise KitError(f"selector-only: sigma must be positive, got {sigma_mm}")
    payload = ckpt.load_checkpoint(checkpoint)
    if payload["variant"] != "full_jssr":
        raise KitError("the selector-only check needs a full_jssr checkpoint", path=checkpoint)
    model = predictor(payload, checkpoint, registry_factory(), torch.device("cpu"))
    ds = dataset_for(model, load_manifest(manifest), store, targets_only=True)
    if len(ds) == 0:
        raise KitError("selector-only: the manifest has no target sample", path=manifest)
    subset = Subset(ds, range(min(samples, len(ds))))
    loader = make_loader(subset, batch_size=batch_size, workers=0, seed=0, pin_memory=False)  # type: ignore[arg-type]
    sigma = float(model.config.surface_sigma_mm if sigma_mm is None else sigma_mm)  # type: ignore[union-attr]
    result = train_selector_only(model, loader, steps=steps, lr=lr, sigma_mm=sigma, seed=seed)
    return {"checkpoint": str(checkpoint), "manifest": str(manifest), **result}


def format_selector_only(result: dict[str, Any]) -> str:
    """The check as a small markdown table (the issue-18 layout)."""
    head = "| run | KL(π‖P) | H(P) / H(uniform) | f̂par | f̂surf | P = π | oracle |"
    lines = [
        f"Selector-only check of {result['checkpoint']}: {result['samples']} samples "
        f"({result['target_hands']} target hands) of {result['manifest']}, measured on them; "
        f"σ = {result['sigma_mm']:g} mm, {result['steps']} Adam steps at lr {result['lr']:g} "
        "on KL(π‖P) alone (trunk frozen; φ, q, r train). ADE in mm.",
        "",
        head,
        "|---|---|---|---|---|---|---|",
    ]
    for name, key in (("checkpoint's selection", "before"), ("selector only", "after")):
        r = result[key]
        a = r["ade_mm"]
        lines.append(
            f"| {name} | {r['kl_pi_p']:.3f} | {r['entropy_p_over_uniform']:.3f} | {a['par']:.1f} "
            f"| {a['surf']:.1f} | {a['target_surf']:.1f} | {a['oracle_surf']:.1f} |"
        )
    if not result["gradient_reached_selection"]:
        lines += ["", "No gradient reached the selection's parameters."]
    return "\n".join(lines) + "\n"
