"""Inverse-distance K-NN interpolation (PointNet++ feature propagation)."""

from __future__ import annotations

import torch

from .gather import gather_points
from .knn import KNNMethod, knn


def knn_interpolate(x: torch.Tensor, pos: torch.Tensor, pos_target: torch.Tensor, k: int = 3, method: KNNMethod = "auto") -> torch.Tensor:
    """Interpolate features `x` (B, M, C) at points `pos` (B, M, 3) onto `pos_target` (B, N, 3).

    Weights are 1 / squared distance to each of the `k` nearest source points (clamped at 1e-16),
    normalised to sum to one, as in PointNet++ and PyG's `knn_interpolate`. Returns (B, N, C).
    """
    k = min(k, pos.shape[1])
    dist2, idx = knn(pos_target, pos, k, method)
    if k == 1:
        return gather_points(x, idx[..., 0])
    w = dist2.clamp_min(1e-16).reciprocal()
    w = w / w.sum(-1, keepdim=True)
    return (gather_points(x, idx) * w.unsqueeze(-1)).sum(2)
