"""Prediction heads on the decoded joint representation (paper, "Network
Overview": "Prediction heads estimate the camera-0 joint p̂_j and direct field
f̂dir_j").

Outputs are in millimetres, camera 0. Design: the heads regress in units of
:data:`OUTPUT_SCALE_MM` (100 mm) so that unit-variance activations give
hand-sized values; the joint head starts at depth ``depth_prior_m`` in front of
camera 0 (its last bias), the direct field at zero.
"""

from __future__ import annotations

import torch
from torch import nn

#: Millimetres per unit of a head's raw output.
OUTPUT_SCALE_MM: float = 100.0


def mlp(in_dim: int, hidden: int, out_dim: int, layers: int = 2) -> nn.Sequential:
    """``layers`` linear layers with GELU between (``layers >= 1``)."""
    mods: list[nn.Module] = []
    d = in_dim
    for _ in range(layers - 1):
        mods += [nn.Linear(d, hidden), nn.GELU()]
        d = hidden
    mods.append(nn.Linear(d, out_dim))
    return nn.Sequential(*mods)


class JointFieldHeads(nn.Module):
    """``(B, 2, 21, dim)`` to joints and direct field ``(B, 2, 21, 3)`` (mm, camera 0)."""

    def __init__(self, dim: int, hidden: int, depth_prior_m: float, predict_joints: bool = True):
        super().__init__()
        self.field = mlp(dim, hidden, 3)
        self.joints = mlp(dim, hidden, 3) if predict_joints else None
        if self.joints is not None:
            last = self.joints[-1]
            assert isinstance(last, nn.Linear)
            with torch.no_grad():
                last.bias.copy_(torch.tensor([0.0, 0.0, depth_prior_m * 1000.0 / OUTPUT_SCALE_MM]))

    def forward(self, rep: torch.Tensor) -> dict[str, torch.Tensor]:
        out = {"field_dir_cam0_mm": self.field(rep) * OUTPUT_SCALE_MM}
        if self.joints is not None:
            out["joints_cam0_mm"] = self.joints(rep) * OUTPUT_SCALE_MM
        return out
