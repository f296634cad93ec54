"""Hand-aware temporal aggregation of the six neighbouring stereo pairs
(paper, "Network Overview": "hand-aware temporal aggregation summarizes
neighboring observations"; Table 1 row "+ Temporal7").

Design (the paper leaves it open): each hand owns ``M`` learned summary queries
(plus a hand embedding). They cross-attend over the neighbouring frames' tokens
of both views (each token carries its 2D position, view and time embedding) in
a small Transformer decoder, giving ``2 M`` summary tokens. These join the
current frame's tokens in the joint decoder's memory; a memory mask lets a
hand's joint queries see only their own hand's summaries. The current frame
keeps its dense tokens (the geometric stage needs them); the neighbours are
compressed, so the window costs the encoder passes and little else.
"""

from __future__ import annotations

import torch
from torch import nn

from show3d_kit.constants import NUM_JOINTS


class HandTemporalAggregator(nn.Module):
    def __init__(
        self, dim: int, queries_per_hand: int, heads: int, layers: int, dropout: float = 0.0
    ):
        super().__init__()
        self.queries_per_hand = queries_per_hand
        self.summary_queries = nn.Parameter(torch.randn(2, queries_per_hand, dim) * 0.02)
        self.hand_embed = nn.Parameter(torch.randn(2, 1, dim) * 0.02)
        layer = nn.TransformerDecoderLayer(
            dim, heads, dim_feedforward=4 * dim, dropout=dropout, batch_first=True, norm_first=True
        )
        self.layers = nn.TransformerDecoder(layer, layers, norm=nn.LayerNorm(dim))

    def forward(self, neighbour_tokens: torch.Tensor) -> torch.Tensor:
        """``(B, L, dim)`` neighbour tokens to ``(B, 2 M, dim)`` summaries (left hand's first)."""
        B = neighbour_tokens.shape[0]
        q = (self.summary_queries + self.hand_embed).reshape(1, -1, self.summary_queries.shape[-1])
        out = self.layers(q.expand(B, -1, -1), neighbour_tokens)
        return out + self.hand_embed.expand(-1, self.queries_per_hand, -1).reshape(
            1, -1, out.shape[-1]
        )

    def memory_mask(self, current_tokens: int, device: torch.device) -> torch.Tensor:
        """``(42, current_tokens + 2 M)`` bool: True where a joint query may not attend.

        Every query sees all current-frame tokens and its own hand's summaries only."""
        M = self.queries_per_hand
        mask = torch.zeros(2 * NUM_JOINTS, current_tokens + 2 * M, dtype=torch.bool, device=device)
        mask[:NUM_JOINTS, current_tokens + M :] = True
        mask[NUM_JOINTS:, current_tokens : current_tokens + M] = True
        return mask
