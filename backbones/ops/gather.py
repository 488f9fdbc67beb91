"""Neighbour gather: per-point features at (B, M, K) indices."""

from __future__ import annotations

import torch


def gather_points(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """Gather rows of `x` (B, N, C) at `idx` (B, M, ...) -> (B, M, ..., C).

    One `index_select` on the flattened batch: its backward is a single `index_add`, cheaper on
    CPU than `torch.gather` on an expanded index.
    """
    B, N, C = x.shape
    offset = torch.arange(B, device=idx.device).mul_(N).view(B, *([1] * (idx.dim() - 1)))
    flat = (idx + offset).reshape(-1)
    return x.reshape(B * N, C).index_select(0, flat).view(*idx.shape, C)
