"""Building blocks in channels-last layout: per-point MLP layers and EdgeConv.

Every "MLP" layer of the reference networks is Linear -> ReLU -> BatchNorm (PyG's convention, which
ContactOpt and the S2Contact comparisons use); tensors stay (..., C) so each Linear is one GEMM over
all points and neighbours.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from .ops import gather_points


class LinearBlock(nn.Module):
    """Linear -> ReLU -> BatchNorm over the last dimension of a (..., C_in) tensor."""

    def __init__(self, in_channels: int, out_channels: int, act: bool = True, norm: bool = True):
        super().__init__()
        self.linear = nn.Linear(in_channels, out_channels)
        self.act = act
        self.bn = nn.BatchNorm1d(out_channels) if norm else None

    def post(self, x: torch.Tensor) -> torch.Tensor:
        """The ReLU and BatchNorm applied after the linear map, for callers that form it themselves.

        The ReLU runs in place, so `x` must be a fresh tensor, not a view: autograd answers an
        in-place op on a view by cloning the whole base in backward (measured: a sixth of a
        GCN-Contact training step at batch 16).
        """
        if self.act:
            x = F.relu(x, inplace=True)
        if self.bn is not None:
            x = self.bn(x.reshape(-1, x.shape[-1])).view(x.shape)
        return x

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        flat = self.linear(x.reshape(-1, x.shape[-1]))  # a 2-D GEMM output: a base, not a view
        return self.post(flat).view(*x.shape[:-1], flat.shape[-1])


class MLP(nn.Sequential):
    """Stack of `LinearBlock` with widths ``channels[0] -> channels[1] -> ...``."""

    def __init__(self, channels: Sequence[int]):
        super().__init__(*(LinearBlock(a, b) for a, b in zip(channels[:-1], channels[1:])))


class EdgeConv(nn.Module):
    """EdgeConv (Wang et al. 2019): ``max_j MLP([x_i, x_j − x_i])`` over a given K-NN graph.

    The first Linear is applied per point before the gather, using
    ``W [x_i, x_j − x_i] = (W_a − W_b) x_i + W_b x_j``: the same function and parameters as the
    reference, K times fewer multiply-adds in that layer, and no (B, N, K, 2C) edge tensor.
    Input `x` (B, N, C) and `idx` (B, N, K) -> (B, N, channels[-1]).
    """

    def __init__(self, in_channels: int, channels: Sequence[int]):
        super().__init__()
        self.in_channels = in_channels
        self.first = LinearBlock(2 * in_channels, channels[0])
        self.rest = MLP(channels)

    def forward(self, x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
        w_centre, w_diff = self.first.linear.weight.split(self.in_channels, dim=1)
        weight = torch.cat([w_centre - w_diff, w_diff], dim=0)
        bias = torch.cat([self.first.linear.bias, torch.zeros_like(self.first.linear.bias)])
        centre, nbr = F.linear(x, weight, bias).chunk(2, dim=-1)  # (B, N, C1) each
        h = self.first.post(gather_points(nbr.contiguous(), idx) + centre.unsqueeze(2))
        return self.rest(h).max(dim=2).values
