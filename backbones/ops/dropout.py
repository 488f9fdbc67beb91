"""Dropout whose mask is a counter-based hash of (seed, element index), in one compiled pass.

`F.dropout` on CPU draws its mask with `bernoulli_`, about 19 ns an element here: at the heads'
(B·N, 256) and (B·N, 128) activations that was 6 % of GCN-Contact's training step at batch 16,
N = 2826 (torch.profiler). Here the e-th element is kept when the top 24 bits of
``splitmix64(seed + e·φ)`` reach ``p·2²⁴``; one 64-bit seed is drawn from torch's default
generator per call, so `torch.manual_seed` fixes the masks, and the mask does not depend on how
rows are split over threads. The backward pass recomputes the same mask from the seed instead of
storing it. Off concrete CPU float tensors (CUDA, meta, traced) it is `F.dropout`.
"""

from __future__ import annotations

import numba
import numpy as np
import torch
import torch.nn.functional as F

from ._checks import is_concrete
from .threads import over_rows

_PHI = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_BITS = 24  # resolution of the keep test: p is rounded to a multiple of 2⁻²⁴


@numba.njit(nogil=True, cache=True)
def _masked_scale(x, seed, threshold, scale, out, lo, hi):
    """out = x·scale where element e's hash draw is >= threshold, else 0, for rows lo..hi − 1 of
    the (R, C) arrays (e = r·C + c)."""
    C = x.shape[1]
    for r in range(lo, hi):
        base = np.uint64(r * C)
        for c in range(C):
            z = seed + (base + np.uint64(c)) * _PHI
            z = (z ^ (z >> np.uint64(30))) * _MIX1
            z = (z ^ (z >> np.uint64(27))) * _MIX2
            z = z ^ (z >> np.uint64(31))
            out[r, c] = x[r, c] * scale if (z >> np.uint64(64 - _BITS)) >= threshold else 0.0


def _apply_mask(x: torch.Tensor, seed: int, p: float) -> torch.Tensor:
    rows = x.reshape(-1, x.shape[-1]) if x.dim() > 1 else x.reshape(1, -1)
    rows = rows.contiguous()
    out = torch.empty_like(rows)
    threshold = np.uint64(round(p * 2**_BITS))
    scale = rows.new_tensor(1.0 / (1.0 - p)).item()
    over_rows(_masked_scale, rows.shape[0], rows.detach().numpy(), np.uint64(seed), threshold, scale, out.numpy())
    return out.view(x.shape)


class _HashDropout(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x: torch.Tensor, p: float) -> torch.Tensor:  # type: ignore[override]
        seed = int(torch.randint(0, 2**63 - 1, (), dtype=torch.int64))
        ctx.seed, ctx.p = seed, p
        return _apply_mask(x, seed, p)

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> tuple[torch.Tensor, None]:  # type: ignore[override]
        return _apply_mask(grad, ctx.seed, ctx.p), None


def dropout(x: torch.Tensor, p: float, training: bool) -> torch.Tensor:
    """Inverted dropout of `x` (..., C) with drop probability `p` (as `F.dropout`), the identity
    outside training or at p = 0."""
    if not 0.0 <= p < 1.0:
        raise ValueError(f"dropout probability must be in [0, 1), got {p}")
    if not training or p == 0.0:
        return x
    if x.device.type != "cpu" or x.dtype not in (torch.float32, torch.float64) or not is_concrete(x):
        return F.dropout(x, p, True)
    return _HashDropout.apply(x, p)
