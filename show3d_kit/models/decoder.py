"""The joint-query Transformer decoder: one query per joint, 42 in all
(paper, "Network Overview": "a Transformer decoder assigns one query to each of
the 42 joints").

A query is the sum of a learned joint embedding (21) and a learned hand
embedding (left, right). Each layer is self-attention among the 42 queries, then
cross-attention to the memory (current-frame tokens of both views, plus the
hand-aware temporal summaries, see :mod:`show3d_kit.models.temporal`), then an MLP
(pre-norm). A memory mask, when given, keeps each hand's queries off the other
hand's temporal summaries.
"""

from __future__ import annotations

import torch
from torch import nn

from show3d_kit.constants import NUM_JOINTS


class JointQueryDecoder(nn.Module):
    def __init__(self, dim: int, heads: int, layers: int, dropout: float = 0.0):
        super().__init__()
        self.joint_embed = nn.Parameter(torch.randn(NUM_JOINTS, dim) * 0.02)
        self.hand_embed = nn.Parameter(torch.randn(2, dim) * 0.02)
        layer = nn.TransformerDecoderLayer(
            dim, heads, dim_feedforward=4 * dim, dropout=dropout, batch_first=True, norm_first=True
        )
        self.layers = nn.TransformerDecoder(layer, layers, norm=nn.LayerNorm(dim))

    def queries(self) -> torch.Tensor:
        """``(42, dim)``: left hand's 21 joints, then the right hand's."""
        return (self.hand_embed[:, None] + self.joint_embed[None]).reshape(2 * NUM_JOINTS, -1)

    def forward(
        self, memory: torch.Tensor, memory_mask: torch.Tensor | None = None
    ) -> torch.Tensor:
        """``memory (B, L, dim)`` to the joint representations ``(B, 2, 21, dim)``.

        ``memory_mask`` ``(42, L)`` bool, True where a query may NOT attend."""
        B = memory.shape[0]
        tgt = self.queries()[None].expand(B, -1, -1)
        out = self.layers(tgt, memory, memory_mask=memory_mask)
        return out.reshape(B, 2, NUM_JOINTS, -1)
