"""Diagnostics of the JSSR stage (``full_jssr``) on the eval split: where the mechanism helps or fails.

Over the hands with a target, for each checkpoint (seed) and their mean:

- the gate ``γ`` (``eq:gate``): mean and a 20-bin histogram on [-1, 1];
- the entropy of the surface selection ``P`` (``eq:surface-endpoint``; nats, and divided
  by ``log`` of the number of valid candidates) and of the ray distribution;
- the fraction of valid support candidates (945 per hand) and of valid ray depths (32 per joint);
- the ADE (mm, camera 0) of ``f̂dir``, ``f̂coarse``, ``f̂ray``, ``f̂par``, ``f̂surf`` and
  ``f̂final`` per joint, and of the *oracle* surface field (the best of the 945 candidates;
  ``f̂par`` where none is valid):
  if the oracle is no better than ``f̂par``, the support cannot hold the answer; if it is and
  ``f̂surf`` is not, the selection fails; if ``f̂surf`` is better and ``f̂final`` is not, the gate does;
- the selection's own training target ``π`` (``eq:soft-target``, σ = the checkpoint's
  ``surface_sigma_mm``, the paper's 35 mm by default, around the true
  endpoint from the predicted joints): its entropy, and the ADE of the field it would select
  (``target_surf``: ``P = π``). If ``π`` itself is broad and ``target_surf`` is far from the
  oracle, a perfectly learnt ``P`` could not reach the oracle either.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from show3d_kit.atomic import write_json, write_text_atomic
from show3d_kit.constants import JOINT_NAMES, MM_PER_M, SOFT_TARGET_SIGMA_MM
from show3d_kit.models.losses import soft_target

#: Field outputs of the full model and their names in the report.
FIELDS: dict[str, str] = {
    "dir": "field_dir_cam0_mm",
    "coarse": "field_coarse_cam0_mm",
    "ray": "field_ray_cam0_mm",
    "par": "field_par_cam0_mm",
    "surf": "field_surf_cam0_mm",
    "final": "field_cam0_mm",
}
GAMMA_BINS = np.linspace(-1.0, 1.0, 21)


def _entropy(prob: torch.Tensor) -> torch.Tensor:
    return -(prob * torch.log(prob.clamp(min=1e-30))).sum(-1)


class _Sums:
    """Running sums over the target hands of one checkpoint."""

    def __init__(self, sigma_mm: float = SOFT_TARGET_SIGMA_MM) -> None:
        self.sigma_mm = sigma_mm
        self.err = {k: np.zeros(len(JOINT_NAMES)) for k in [*FIELDS, "target_surf", "oracle_surf"]}
        self.hands = 0
        self.gamma_hist = np.zeros(len(GAMMA_BINS) - 1)
        self.gamma_sum = 0.0
        self.scalars: dict[str, float] = {}

    def add(self, key: str, value: torch.Tensor) -> None:
        self.scalars[key] = self.scalars.get(key, 0.0) + float(value.sum())

    def update(self, batch: dict[str, torch.Tensor], out: dict[str, torch.Tensor]) -> None:
        m = batch["has_target"].bool()
        n = int(m.sum())
        if n == 0:
            return
        f_gt = batch["field_cam0_mm"].float()
        for key, name in FIELDS.items():
            e = torch.linalg.norm(out[name].float() - f_gt, dim=-1)[m]  # (n, 21)
            self.err[key] += e.sum(0).double().numpy()
        # oracle: the candidate closest to the true endpoint, as a field from the predicted joints
        joints = out["joints_cam0_mm"].float()
        e_gt = (joints + f_gt) / MM_PER_M  # (B, 2, 21, 3)
        cands = out["support_cam0_m"].float()  # (B, 2, 945, 3)
        d = torch.cdist(e_gt.flatten(0, 1), cands.flatten(0, 1)).unflatten(0, e_gt.shape[:2])
        d = torch.where(out["support_valid"][:, :, None, :], d, torch.full_like(d, float("inf")))
        oracle = MM_PER_M * d.min(-1).values  # (B, 2, 21); no valid candidate: f̂final = f̂par there
        par = torch.linalg.norm(out["field_par_cam0_mm"].float() - f_gt, dim=-1)
        oracle = torch.where(torch.isfinite(oracle), oracle, par)
        self.err["oracle_surf"] += oracle[m].sum(0).double().numpy()
        # the selection's target π and the field P = π would give (f̂par where no candidate is valid)
        pi = soft_target(cands, joints, f_gt, out["support_valid"], self.sigma_mm)  # (B,2,21,945)
        f_target = MM_PER_M * (pi @ cands) - joints
        any_valid = out["support_valid"].any(-1)[:, :, None, None]
        f_target = torch.where(any_valid, f_target, out["field_par_cam0_mm"].float())
        e_target = torch.linalg.norm(f_target - f_gt, dim=-1)[m]
        self.err["target_surf"] += e_target.sum(0).double().numpy()
        gamma = out["gamma"].float()[m]  # (n, 21)
        self.gamma_sum += float(gamma.sum())
        self.gamma_hist += np.histogram(gamma.numpy().ravel(), bins=GAMMA_BINS)[0]
        valid = out["support_valid"][m].float()  # (n, 945)
        n_valid = valid.sum(-1, keepdim=True)  # (n, 1)
        h_surf = _entropy(out["surface_prob"].float()[m])  # (n, 21)
        h_target = _entropy(pi[m])
        for key, h in (("surface", h_surf), ("target", h_target)):
            self.add(f"{key}_entropy_nats", h)
            self.add(
                f"{key}_entropy_normalised",
                torch.where(n_valid > 1, h / torch.log(n_valid.clamp(min=2)), torch.zeros_like(h)),
            )
        self.add("support_valid_fraction", valid.mean(-1))
        self.add("ray_valid_fraction", out["ray_valid"][m].float().mean(-1))
        self.add("ray_entropy_nats", _entropy(out["ray_prob"].float()[m]))
        self.add("parent_weight_direct", out["parent_weight"].float()[m])
        self.hands += n

    def result(self) -> dict[str, Any]:
        nj = self.hands * len(JOINT_NAMES)
        per_joint = {k: (v / max(self.hands, 1)).tolist() for k, v in self.err.items()}
        joint_scalars = (
            "surface_entropy_nats",
            "surface_entropy_normalised",
            "target_entropy_nats",
            "target_entropy_normalised",
            "ray_entropy_nats",
            "ray_valid_fraction",
            "parent_weight_direct",
        )
        return {
            "hands": self.hands,
            "gamma_mean": self.gamma_sum / max(nj, 1),
            "gamma_histogram": {
                "edges": GAMMA_BINS.tolist(),
                "counts": self.gamma_hist.astype(int).tolist(),
            },
            **{
                k: v / max(nj if k in joint_scalars else self.hands, 1)
                for k, v in self.scalars.items()
            },
            "ade_mm": {k: float(np.mean(v)) for k, v in per_joint.items()},
            "ade_mm_per_joint": per_joint,
        }


@torch.no_grad()
def diagnose_checkpoint(
    checkpoint: Path, eval_manifest: Path, store: Path, batch_size: int = 16
) -> dict[str, Any]:
    """The diagnostics (module docstring) of one full_jssr checkpoint on ``eval_manifest``."""
    from show3d_kit.datasets.feature_dataset import dataset_for
    from show3d_kit.datasets.field_dataset import load_manifest, make_loader
    from show3d_kit.errors import KitError
    from show3d_kit.inference.predict import predictor
    from show3d_kit.models.registry import registry_factory
    from show3d_kit.training import checkpoint as ckpt

    payload = ckpt.load_checkpoint(checkpoint)
    model = predictor(payload, checkpoint, registry_factory(), torch.device("cpu"))
    if payload["variant"] != "full_jssr":
        raise KitError("diagnostics need a full_jssr checkpoint", path=checkpoint)
    ds = dataset_for(model, load_manifest(eval_manifest), store, targets_only=True)
    sums = _Sums(float(model.config.surface_sigma_mm))  # type: ignore[union-attr]
    for batch in make_loader(ds, batch_size=batch_size, workers=0, seed=0, pin_memory=False):
        sums.update(batch, model(batch))
    return {"checkpoint": str(checkpoint), "sigma_mm": sums.sigma_mm, **sums.result()}


def mean_of(results: list[dict[str, Any]]) -> dict[str, Any]:
    keys = [k for k, v in results[0].items() if isinstance(v, float)]
    out: dict[str, Any] = {k: float(np.mean([r[k] for r in results])) for k in keys}
    out["ade_mm"] = {
        k: float(np.mean([r["ade_mm"][k] for r in results])) for k in results[0]["ade_mm"]
    }
    out["ade_mm_per_joint"] = {
        k: np.mean([r["ade_mm_per_joint"][k] for r in results], axis=0).tolist()
        for k in results[0]["ade_mm_per_joint"]
    }
    out["gamma_histogram"] = {
        "edges": results[0]["gamma_histogram"]["edges"],
        "counts": np.sum([r["gamma_histogram"]["counts"] for r in results], axis=0)
        .astype(int)
        .tolist(),
    }
    return out


def format_markdown(doc: dict[str, Any], title: str) -> str:
    m = doc["mean"]
    ade = m["ade_mm"]
    lines = [
        f"# JSSR-stage diagnostics: {title}, eval split, mean over {len(doc['seeds'])} seeds",
        "",
        f"- gate γ: mean {m['gamma_mean']:+.3f} (the gated final field: f̂final = f̂par + γ (f̂surf − f̂par))",
        f"- entropy of P over the support: {m['surface_entropy_nats']:.2f} nats "
        f"({100 * m['surface_entropy_normalised']:.1f} % of log #valid; 100 % = uniform); "
        f"of its target π (the soft target): {m['target_entropy_nats']:.2f} nats "
        f"({100 * m['target_entropy_normalised']:.1f} %)",
        f"- valid support candidates: {100 * m['support_valid_fraction']:.1f} % of 945; valid ray depths: "
        f"{100 * m['ray_valid_fraction']:.1f} % of 32; ray entropy {m['ray_entropy_nats']:.2f} nats",
        f"- parent weight of f̂dir (f̂par = w f̂dir + (1 − w) f̂ray): {m['parent_weight_direct']:.3f}",
        "",
        "| field | " + " | ".join(ade) + " |",
        "|---|" + "---|" * len(ade),
        "| ADE mm (all joints) | " + " | ".join(f"{v:.2f}" for v in ade.values()) + " |",
    ]
    per = m["ade_mm_per_joint"]
    for j, name in enumerate(JOINT_NAMES):
        lines.append(f"| {name} | " + " | ".join(f"{per[k][j]:.2f}" for k in ade) + " |")
    counts = m["gamma_histogram"]["counts"]
    edges = m["gamma_histogram"]["edges"]
    lines += ["", "γ histogram (all seeds, target joints):", "", "| bin | count |", "|---|---|"]
    lines += [f"| [{edges[i]:+.1f}, {edges[i + 1]:+.1f}) | {c} |" for i, c in enumerate(counts)]
    return "\n".join(lines) + "\n"


def write_diagnostics(
    checkpoints: list[Path], eval_manifest: Path, store: Path, out: Path, *, title: str
) -> Path:
    """``out/diagnostics.json`` and ``.md`` for the checkpoints of one full_jssr row."""
    results = [diagnose_checkpoint(c, eval_manifest, store) for c in checkpoints]
    doc = {"seeds": results, "mean": mean_of(results), "eval": str(eval_manifest)}
    write_json(out / "diagnostics.json", doc)
    write_text_atomic(out / "diagnostics.md", format_markdown(doc, title))
    return out / "diagnostics.md"
