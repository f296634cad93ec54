"""The evidence gate and the gated field (``eq:final``, ``eq:gate``).

``γ_j = tanh(MLP([joint representation, pooled surface feature, selection
entropy, expected candidate score])) `` with the MLP's last layer (weights and
bias) zero-initialised, so ``γ = 0`` exactly at initialisation; ``γ = 0`` where
the hand has no valid candidate. ``f̂final = f̂par + γ (f̂surf - f̂par)``.
"""

from __future__ import annotations

import torch
from torch import nn

from show3d_kit.constants import PAIR_FEATURE_DIM
from show3d_kit.models.heads import mlp


class ResidualGate(nn.Module):
    def __init__(self, dim: int, hidden: int):
        super().__init__()
        self.net = mlp(dim + PAIR_FEATURE_DIM + 2, hidden, 1)
        last = self.net[-1]
        assert isinstance(last, nn.Linear)
        nn.init.zeros_(last.weight)
        nn.init.zeros_(last.bias)

    def forward(
        self,
        rep: torch.Tensor,
        pooled: torch.Tensor,
        entropy: torch.Tensor,
        expected_score: torch.Tensor,
        any_valid: torch.Tensor,
    ) -> torch.Tensor:
        """``γ (B, H, J)`` in (-1, 1); exactly 0 where ``any_valid`` is False."""
        x = torch.cat([rep, pooled, entropy[..., None], expected_score[..., None]], dim=-1)
        gamma = torch.tanh(self.net(x)[..., 0])
        return torch.where(any_valid, gamma, torch.zeros_like(gamma))


def gated_field(
    field_par_mm: torch.Tensor, field_surf_mm: torch.Tensor, gamma: torch.Tensor
) -> torch.Tensor:
    """``eq:gate``: ``f̂par + γ (f̂surf - f̂par)`` (mm)."""
    return field_par_mm + gamma[..., None] * (field_surf_mm - field_par_mm)
