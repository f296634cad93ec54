"""Feature maps to decoder memory: projection, 2D position, view and time embeddings.

Paper, "Network Overview": the shared encoder's patch features of both views (and,
for the temporal variants, of the six neighbouring stereo pairs) are the memory
the joint queries attend to. Positions are fixed sine-cosine codes of each patch
centre in normalised image coordinates ([0, 1] across the image), so any input
size works; views and time steps get learned embeddings.
"""

from __future__ import annotations

import math

import torch
from torch import nn


def patch_centres_px(
    h: int, w: int, image_size_px: tuple[int, int], device: torch.device
) -> torch.Tensor:
    """Pixel coordinates ``(h * w, 2)`` (u, v) of the feature-cell centres, row-major.

    A feature map of ``h x w`` cells covering a ``W x H`` image (pixel centres at
    integers) has cell ``(i, j)`` centred at ``((j + 0.5) W / w - 0.5, (i + 0.5) H / h - 0.5)``.
    """
    width_px, height_px = image_size_px
    u = (torch.arange(w, device=device, dtype=torch.float32) + 0.5) * (width_px / w) - 0.5
    v = (torch.arange(h, device=device, dtype=torch.float32) + 0.5) * (height_px / h) - 0.5
    vv, uu = torch.meshgrid(v, u, indexing="ij")
    return torch.stack([uu.reshape(-1), vv.reshape(-1)], dim=-1)


def sine_position_code(h: int, w: int, dim: int, device: torch.device) -> torch.Tensor:
    """``(h * w, dim)`` sine-cosine code of the cell centres in [0, 1]^2 (dim % 4 == 0)."""
    quarter = dim // 4
    freqs = torch.exp(
        torch.arange(quarter, device=device, dtype=torch.float32)
        * (-math.log(1000.0) / max(quarter, 1))
    )
    ys = (torch.arange(h, device=device, dtype=torch.float32) + 0.5) / h
    xs = (torch.arange(w, device=device, dtype=torch.float32) + 0.5) / w
    yy, xx = torch.meshgrid(ys, xs, indexing="ij")
    ax = xx.reshape(-1, 1) * freqs * 2 * math.pi
    ay = yy.reshape(-1, 1) * freqs * 2 * math.pi
    code = torch.cat([ax.sin(), ax.cos(), ay.sin(), ay.cos()], dim=-1)
    if code.shape[-1] < dim:
        code = torch.cat([code, code.new_zeros(code.shape[0], dim - code.shape[-1])], dim=-1)
    return code


class TokenLayout(nn.Module):
    """Projects encoder maps to ``dim`` channels and lays them out as tokens."""

    def __init__(self, in_channels: int, dim: int, window: int):
        super().__init__()
        self.proj = nn.Conv2d(in_channels, dim, kernel_size=1)
        self.norm = nn.LayerNorm(dim)
        self.view_embed = nn.Parameter(torch.randn(2, dim) * 0.02)
        self.time_embed = nn.Parameter(torch.randn(window, dim) * 0.02)
        self.dim = dim

    def project(self, fmap: torch.Tensor) -> torch.Tensor:
        """``(N, C, h, w)`` encoder map to ``(N, dim, h, w)`` (the map the geometric stage samples)."""
        x = self.proj(fmap)
        return self.norm(x.permute(0, 2, 3, 1)).permute(0, 3, 1, 2)

    def tokens(self, maps: torch.Tensor, time_index: torch.Tensor) -> torch.Tensor:
        """``maps (B, T', V, dim, h, w)`` at window positions ``time_index (T',)`` to ``(B, T' V h w, dim)``."""
        B, Tn, V, D, h, w = maps.shape
        pos = sine_position_code(h, w, D, maps.device)  # (hw, D)
        x = maps.flatten(4).permute(0, 1, 2, 4, 3)  # (B, T', V, hw, D)
        x = (
            x
            + pos
            + self.view_embed[None, None, :V, None]
            + self.time_embed[time_index][None, :, None, None]
        )
        return x.reshape(B, Tn * V * h * w, D)
