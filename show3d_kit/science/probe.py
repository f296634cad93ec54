"""The selection's evidence probe (issue 23, hypothesis 7: ``show3d-kit diagnose --probe``).

Can what the surface selection sees at a candidate tell near-surface candidates from the
rest at all, on samples it was not trained on? From a ``full_jssr`` checkpoint:

1. the trunk runs once, frozen, over a *fit* manifest and a *held-out* manifest (other
   clips); the selector's inputs (joint representations, the support built around
   ``f̂par``, the current-frame maps, the cameras) are cached, and π (``eq:soft-target``,
   σ = the checkpoint's ``surface_sigma_mm``) is built on them;
2. probes, each a *fresh* selection of the kit's own shape (``eq:pair-feature``,
   ``eq:surface-score``: φ, q, r, re-initialised with ``seed``) trained with Adam on
   ``KL(π || P)`` alone over the fit samples, every candidate feature frozen:

   - ``features``: the candidate features as the selector reads them;
   - ``geometry only``: the maps set to zero, so a candidate is only its ``g_k`` (image
     position, disparity, relative depth) and a joint only its query;

3. each scored on the held-out samples (and on the fit samples: the gap is overfitting)
   next to the checkpoint's own selection: ``KL(π || P)``, ``H(P) / H(uniform)``, the ADE
   of ``f̂surf`` against ``f̂par``, ``P = π`` and the oracle.

Reading: if the ``features`` probe brings held-out ``H(P)`` well below uniform and
``f̂surf`` well below ``f̂par`` where the checkpoint's selection does not, the evidence is
there and the training does not use it ("not trained enough"); if it does no better than
``geometry only`` (or than uniform) on held-out samples, the features cannot tell the
candidates apart ("cannot see it").
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import torch

from show3d_kit.models.losses import kl_to_selection, soft_target
from show3d_kit.science.selector import SelectorInputs, cache_selector_inputs, measure_selection

#: The probes of step 2: name -> whether the maps are zeroed (geometry only).
PROBES: dict[str, bool] = {"features": False, "geometry only": True}


def _with_pi(selector: torch.nn.Module, cached: list[SelectorInputs], sigma_mm: float) -> None:
    for c in cached:
        support = c.args[1]
        with torch.no_grad():
            valid = selector(*c.args).valid
        c.pi = soft_target(support.candidates_cam0_m, c.joints_mm, c.field_gt_mm, valid, sigma_mm)


def _zero_maps(cached: list[SelectorInputs]) -> list[SelectorInputs]:
    out = []
    for c in cached:
        args = list(c.args)
        args[2] = torch.zeros_like(args[2])  # current_maps
        out.append(
            SelectorInputs(tuple(args), c.joints_mm, c.field_par_mm, c.field_gt_mm, c.mask, c.pi)
        )
    return out


def _reset(module: torch.nn.Module, seed: int) -> None:
    torch.manual_seed(seed)
    for m in module.modules():
        if hasattr(m, "reset_parameters") and m is not module:
            m.reset_parameters()  # type: ignore[operator]


def _fit(
    selector: torch.nn.Module, cached: list[SelectorInputs], steps: int, lr: float, seed: int
) -> list[float]:
    """Adam on KL(π || P) over ``cached`` in a seeded order; the per-step losses."""
    params = list(selector.parameters())
    for p in params:
        p.requires_grad_(True)
    optim = torch.optim.Adam(params, lr=lr)
    order = torch.Generator().manual_seed(seed)
    trace: list[float] = []
    perm: list[int] = []
    for _ in range(steps):
        if not perm:
            perm = torch.randperm(len(cached), generator=order).tolist()
        c = cached[perm.pop()]
        res = selector(*c.args)
        assert c.pi is not None
        per_hand = kl_to_selection(c.pi, res.logits, res.valid).mean(-1)
        loss = (per_hand * c.mask).sum() / c.mask.sum().clamp(min=1)
        optim.zero_grad(set_to_none=True)
        loss.backward()
        optim.step()
        trace.append(float(loss.detach()))
    for p in params:
        p.requires_grad_(False)
    return trace


def run_probes(
    model: torch.nn.Module,
    loaders: dict[str, Any],
    *,
    steps: int,
    lr: float,
    seed: int = 0,
    sigma_mm: float | None = None,
) -> dict[str, Any]:
    """Steps 1 to 3 of the module docstring on a built ``full_jssr`` model and the loaders
    ``{"fit": ..., "heldout": ...}``; ``{selection: {side: numbers}}``. Nothing of the model
    moves. ``sigma_mm``: π's width (None: the model's ``surface_sigma_mm``)."""
    own = model.surface  # type: ignore[union-attr]
    if own is None:
        raise ValueError("the probe needs a full_jssr model")
    model.eval()
    for p in model.parameters():
        p.requires_grad_(False)
    sigma = float(model.config.surface_sigma_mm if sigma_mm is None else sigma_mm)  # type: ignore[union-attr]
    sides: dict[str, list[SelectorInputs]] = {}
    for side in ("fit", "heldout"):
        sides[side] = cache_selector_inputs(model, loaders[side])
        _with_pi(own, sides[side], sigma)
    rows: dict[str, Any] = {
        "checkpoint's selection": {k: measure_selection(own, v) for k, v in sides.items()}
    }
    for name, geometry_only in PROBES.items():
        data = {k: _zero_maps(v) if geometry_only else v for k, v in sides.items()}
        probe = copy.deepcopy(own)
        _reset(probe, seed)
        trace = _fit(probe, data["fit"], steps, lr, seed)
        rows[f"probe: {name}"] = {k: measure_selection(probe, v) for k, v in data.items()}
        rows[f"probe: {name}"]["kl_last50_steps"] = sum(trace[-50:]) / max(1, len(trace[-50:]))
    return rows


def selection_probe(
    checkpoint: Path,
    fit_manifest: Path,
    heldout_manifest: Path,
    store: Path,
    *,
    steps: int = 600,
    lr: float = 3e-3,
    batch_size: int = 16,
    seed: int = 0,
    sigma_mm: float | None = None,
) -> dict[str, Any]:
    """:func:`run_probes` of a ``full_jssr`` checkpoint on two manifests; the result dict
    (``sigma_mm``: π's width, None: the checkpoint's ``surface_sigma_mm``)."""
    from show3d_kit.datasets.feature_dataset import dataset_for
    from show3d_kit.datasets.field_dataset import load_manifest, make_loader
    from show3d_kit.errors import KitError
    from show3d_kit.inference.predict import predictor
    from show3d_kit.models.registry import registry_factory
    from show3d_kit.training import checkpoint as ckpt

    if steps < 0 or batch_size < 1 or not lr > 0 or (sigma_mm is not None and not sigma_mm > 0):
        raise KitError("probe: need steps >= 0, batch size >= 1, lr > 0 and sigma > 0")
    payload = ckpt.load_checkpoint(checkpoint)
    if payload["variant"] != "full_jssr":
        raise KitError("the probe needs a full_jssr checkpoint", path=checkpoint)
    model = predictor(payload, checkpoint, registry_factory(), torch.device("cpu"))
    loaders, samples = {}, {}
    for side, manifest in (("fit", fit_manifest), ("heldout", heldout_manifest)):
        ds = dataset_for(model, load_manifest(manifest), store, targets_only=True)
        if len(ds) == 0:
            raise KitError("probe: the manifest has no target sample", path=manifest)
        samples[side] = len(ds)
        loaders[side] = make_loader(ds, batch_size=batch_size, workers=0, seed=0, pin_memory=False)
    return {
        "checkpoint": str(checkpoint),
        "fit": str(fit_manifest),
        "heldout": str(heldout_manifest),
        "samples": samples,
        "sigma_mm": float(model.config.surface_sigma_mm if sigma_mm is None else sigma_mm),  # type: ignore[union-attr]
        "steps": int(steps),
        "lr": float(lr),
        "rows": run_probes(model, loaders, steps=steps, lr=lr, seed=seed, sigma_mm=sigma_mm),
        "gradient_shares": gradient_shares(model, loaders["fit"]),
    }


def format_probe(result: dict[str, Any]) -> str:
    """The probe as a markdown table: one line per selection and side."""
    lines = [
        f"Selection probe of {result['checkpoint']}: fit on {result['samples']['fit']} samples "
        f"of {result['fit']}, scored on {result['samples']['heldout']} held-out samples of "
        f"{result['heldout']}; σ = {result['sigma_mm']:g} mm; probes: a fresh selection, "
        f"{result['steps']} Adam steps at lr {result['lr']:g} on KL(π‖P) alone, the trunk "
        "frozen. ADE in mm.",
        "",
        "| selection | side | KL(π‖P) | H(P) / H(uniform) | f̂par | f̂surf | P = π | oracle |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, sides in result["rows"].items():
        for side in ("fit", "heldout"):
            r = sides[side]
            a = r["ade_mm"]
            lines.append(
                f"| {name} | {side} | {r['kl_pi_p']:.3f} | {r['entropy_p_over_uniform']:.3f} "
                f"| {a['par']:.1f} | {a['surf']:.1f} | {a['target_surf']:.1f} | {a['oracle_surf']:.1f} |"
            )
    g = result.get("gradient_shares")
    if g:
        lines += [
            "",
            "Gradient at the selection's parameters (φ, q, r) per term of the training loss, "
            "summed over the fit samples (norm; cosine with the KL term's):",
            "",
            "| term | norm | cos with KL |",
            "|---|---|---|",
        ]
        lines += [
            f"| {k} | {g['norm'][k]:.3g} | {g['cos_with_kl'][k]:+.3f} |" for k in GRADIENT_TERMS
        ]
        lines.append(
            f"| all four | | {g['cos_total_with_kl']:+.3f} (KL's norm / total's: "
            f"{g['kl_share_of_total_norm']:.3f}) |"
        )
    return "\n".join(lines) + "\n"


#: The terms of the training loss whose gradients reach the selection's parameters (φ, q, r):
#: name -> the loss part and its weight as ``gradient_shares`` reads them from the model.
GRADIENT_TERMS: tuple[str, ...] = ("kl", "ade_surf", "gate", "main")


def gradient_shares(model: torch.nn.Module, batches: Any) -> dict[str, Any]:
    """Per term of the weighted training loss (:data:`GRADIENT_TERMS`: the weighted KL, the
    weighted ADE(f̂surf), the weighted gate loss and the main loss / its scale, as the model's
    own config weighs them), the norm of its gradient at the selection's parameters and its
    cosine with the KL's, summed over ``batches`` (the model in training mode, nothing
    updated). With Adam a term's weight matters only against the other terms on the same
    parameters: these numbers say which term steers P."""
    from show3d_kit.constants import (
        SURF_LOSS_ADE_SCALE_MM,
        SURF_LOSS_ADE_WEIGHT,
        SURF_LOSS_GATE_WEIGHT,
    )

    surface = model.surface  # type: ignore[union-attr]
    if surface is None:
        raise ValueError("gradient shares need a full_jssr model")
    cfg = model.config  # type: ignore[union-attr]
    params = list(surface.parameters())
    for p in model.parameters():
        p.requires_grad_(False)
    for p in params:
        p.requires_grad_(True)
    model.train()
    sums: dict[str, torch.Tensor] = {}
    for batch in batches:
        _, parts = model.loss(batch, model(batch))
        w = cfg.surface_loss_weight
        losses = {
            "kl": w * cfg.surface_kl_weight * parts["surf_kl"],
            "ade_surf": w * SURF_LOSS_ADE_WEIGHT * parts["surf_ade_mm"] / SURF_LOSS_ADE_SCALE_MM,
            "gate": w * SURF_LOSS_GATE_WEIGHT * parts["surf_gate"],
            "main": parts["main"],
        }
        for name in GRADIENT_TERMS:
            grads = torch.autograd.grad(losses[name], params, retain_graph=True, allow_unused=True)
            flat = torch.cat(
                [
                    torch.zeros_like(p).flatten() if g is None else g.flatten()
                    for g, p in zip(grads, params)
                ]
            )
            sums[name] = sums[name] + flat if name in sums else flat
    for p in params:
        p.requires_grad_(False)
    model.eval()
    total = sum(sums.values())
    kl = sums["kl"]

    def cos(a: torch.Tensor, b: torch.Tensor) -> float:
        return float(a @ b / (a.norm() * b.norm()).clamp(min=1e-30))

    return {
        "norm": {k: float(v.norm()) for k, v in sums.items()},
        "cos_with_kl": {k: cos(v, kl) for k, v in sums.items()},
        "cos_total_with_kl": cos(total, kl),
        "kl_share_of_total_norm": float(kl.norm() / total.norm().clamp(min=1e-30)),
    }
