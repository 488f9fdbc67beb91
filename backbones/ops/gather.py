"""Neighbour gather: per-point features at (B, M, K) indices."""

from __future__ import annotations

import torch


def gather_points(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """Gather rows of `x` (B, N, C) at `idx` (B, M, ...) -> (B, M, ..., C).

    One `index_select` on the flattened batch: its backward is a single `index_add`, cheaper on
    CPU than `torch.gather` on an expanded index.
    """
    B, N, C = x.shape
    return x.reshape(B * N, C).index_select(0, flat_index(idx, N).reshape(-1)).view(*idx.shape, C)


def flat_index(idx: torch.Tensor, points: int) -> torch.Tensor:
    """Indices `idx` (B, ...) into each sample's `points` rows -> indices into the (B·points) rows
    of the flattened batch, same shape."""
    B = idx.shape[0]
    return idx + torch.arange(B, device=idx.device).mul_(points).view(B, *([1] * (idx.dim() - 1)))
