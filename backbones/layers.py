"""Building blocks in channels-last layout: per-point MLP layers and EdgeConv.

Every "MLP" layer of the reference networks is Linear -> ReLU -> BatchNorm (PyG's convention, which
ContactOpt and the S2Contact comparisons use); tensors stay (..., C) so each Linear is one GEMM over
all points and neighbours.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import torch
import torch.nn.functional as F
from torch import nn

from .ops import KNNMethod, dropout, gather_points, is_concrete
from .ops.edge_mlp import edge_mlp_max, gather_relu, signed_max
from .ops.linear import linear_relu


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
        flat = x.reshape(-1, x.shape[-1])
        if self.act:
            out = linear_relu(flat, self.linear.weight, self.linear.bias)
        else:
            out = self.linear(flat)
        if self.bn is not None:
            out = self.bn(out)
        return out.view(*x.shape[:-1], out.shape[-1])


class Dropout(nn.Dropout):
    """`nn.Dropout` with the compiled hash mask on CPU (`backbones.ops.dropout`): the same
    distribution and state, another random stream."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return dropout(x, self.p, self.training)


Affine = tuple[torch.Tensor, torch.Tensor]  # per-channel (scale, shift)


def bn_affine(bn: nn.BatchNorm1d) -> Affine:
    """An eval-mode BatchNorm as ``x * scale + shift`` (C,) from its running statistics."""
    scale = bn.weight * (bn.running_var + bn.eps).rsqrt()
    return scale, bn.bias - scale * bn.running_mean


def folded_blocks(blocks: Sequence[LinearBlock], x: torch.Tensor, pending: Affine | None = None) -> tuple[torch.Tensor, Affine | None]:
    """Eval-mode `blocks` on `x` (..., C) with every BatchNorm folded into the next Linear.

    ``Linear(BN(a)) = a (W·diag(s))ᵀ + (b + W t)``: one pass fewer over each activation. `pending`
    is an affine still owed by `x` (a BatchNorm before the first block). Returns the last
    activation and the affine it still owes (its block's BatchNorm, or `pending` if there are no
    blocks), which the caller applies after whatever commutes with it (a max over points).
    """
    flat = x.reshape(-1, x.shape[-1])
    for block in blocks:
        weight, bias = block.linear.weight, block.linear.bias
        if pending is not None:
            bias = torch.addmv(bias, weight, pending[1])
            weight = weight * pending[0]
        flat = linear_relu(flat, weight, bias) if block.act else F.linear(flat, weight, bias)
        pending = bn_affine(block.bn) if block.bn is not None else None
    return flat.view(*x.shape[:-1], flat.shape[-1]), pending


def max_affine(a: torch.Tensor, affine: Affine | None, dim: int) -> torch.Tensor:
    """``max over dim of (a * scale + shift)`` without forming it: per channel the max of `a` where
    the scale is >= 0 and its min where it is negative (`signed_max`, one pass), then the affine on
    the reduced tensor."""
    if affine is None:
        return a.amax(dim)
    scale, shift = affine
    return signed_max(a, scale >= 0, dim) * scale + shift


class MLP(nn.Sequential):
    """Stack of `LinearBlock` with widths ``channels[0] -> channels[1] -> ...``.

    In eval mode without autograd (inference, cost tables) it runs `folded_blocks`: the same
    function to float rounding, one pass fewer per block. With autograd the blocks run as built.
    """

    def __init__(self, channels: Sequence[int]):
        super().__init__(*(LinearBlock(a, b) for a, b in zip(channels[:-1], channels[1:])))

    def folds(self) -> bool:
        """Whether this call may fold: eval mode and no autograd."""
        return not self.training and not torch.is_grad_enabled()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.folds():
            return super().forward(x)
        a, affine = folded_blocks(list(self), x)
        return a if affine is None else torch.addcmul(affine[1], a, affine[0])

    def max_pool(self, x: torch.Tensor, dim: int, split_ties: bool = False) -> torch.Tensor:
        """``max over dim of self(x)``; folded, the last BatchNorm goes after the max (`max_affine`).

        With autograd, `split_ties` picks the gradient at tied maxima: `amax` shares it among the
        ties, `max` gives it to one (the DGCNN reference's form).
        """
        if self.folds():
            return max_affine(*folded_blocks(list(self), x), dim)
        h = super().forward(x)
        return h.amax(dim) if split_ties else h.max(dim).values


Impl = Literal["default", "reference"]
IMPLS: tuple[str, ...] = ("default", "reference")


def impl_knn(impl: Impl, knn: KNNMethod) -> KNNMethod:
    """The K-NN path of an EdgeConv network in form `impl` whose config asks for `knn`.

    The default form takes `knn`; the reference form builds its graphs as the public code does,
    from the dense (B, N, N) distance matrix (``"dense"``), so `knn` must be ``"auto"`` or
    ``"dense"``. Raises ValueError naming the field otherwise.
    """
    if impl not in IMPLS:
        raise ValueError(f"impl must be one of {IMPLS}, got {impl!r}")
    if impl == "default":
        return knn
    if knn not in ("auto", "dense"):
        raise ValueError(
            f"impl='reference' builds its K-NN graphs from dense distance matrices: knn must be 'auto' or 'dense', got {knn!r}"
        )
    return "dense"


class EdgeConv(nn.Module):
    """EdgeConv (Wang et al. 2019): ``max_j MLP([x_i, x_j − x_i])`` over a given K-NN graph.

    Input `x` (B, N, C) and `idx` (B, N, K) -> (B, N, channels[-1]). Two forms of one function
    and one set of parameters (`impl`), so the same weights load into either:

    - ``"default"`` (`factorised`): the first Linear is applied per point before the gather, using
      ``W [x_i, x_j − x_i] = (W_a − W_b) x_i + W_b x_j``: K times fewer multiply-adds in that
      layer and no (B, N, K, 2C) edge tensor. In eval mode without autograd the first BatchNorm
      folds into the next Linear and the last one goes after the max (`folded_blocks`), so no
      normalised edge tensor is formed.
    - ``"reference"`` (`concatenated`): as the public code (PyG's EdgeConv, the DGCNN reference)
      computes it, for cost comparisons.
    """

    def __init__(self, in_channels: int, channels: Sequence[int], impl: Impl = "default"):
        super().__init__()
        if impl not in IMPLS:
            raise ValueError(f"EdgeConv impl must be one of {IMPLS}, got {impl!r}")
        self.in_channels = in_channels
        self.impl = impl
        self.first = LinearBlock(2 * in_channels, channels[0])
        self.rest = MLP(channels)

    def forward(self, x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
        return self.concatenated(x, idx) if self.impl == "reference" else self.factorised(x, idx)

    def factorised(self, x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
        """The default form: first Linear per point, then gather (see the class docstring). In
        training on CPU a two-block MLP runs as compiled passes (`edge_mlp_max`): no edge tensor
        but its two GEMMs' operands."""
        w_centre, w_diff = self.first.linear.weight.split(self.in_channels, dim=1)
        centre = F.linear(x, w_centre - w_diff, self.first.linear.bias)  # (B, N, C1)
        src = F.linear(x, w_diff)
        if self.rest.folds():
            return folded_edge_max(self.first, self.rest, centre, src, idx)
        if self.compiled_training(x):
            return edge_mlp_max(centre, src, idx, self.first.bn, [(b.linear, b.bn) for b in self.rest])
        h = gather_points(src, idx) + centre.unsqueeze(2)  # (B, N, K, C1), a fresh base for the in-place ReLU
        return self.rest.max_pool(self.first.post(h), dim=2)

    def compiled_training(self, x: torch.Tensor) -> bool:
        """Whether `edge_mlp_max` computes this call (`compiled_edge_training`)."""
        return compiled_edge_training(x, self.first, self.rest)

    def concatenated(self, x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
        """The reference form: the (B, N, K, 2C) messages ``[x_i, x_j − x_i]`` through every block
        as built (Linear, then ReLU and BatchNorm: no factorisation, fusion or folding), max over K
        (`max`, the gradient to one of tied maxima, as the default form's)."""
        centre = x.unsqueeze(2).expand(*idx.shape, x.shape[-1])
        h = torch.cat([centre, gather_points(x, idx) - centre], dim=-1)  # (B, N, K, 2C)
        for block in (self.first, *self.rest):
            h = block.post(block.linear(h))
        return h.max(dim=2).values


def compiled_edge_training(x: torch.Tensor, first: LinearBlock, rest: MLP) -> bool:
    """Whether `edge_mlp_max` computes ``max(rest(first.post(h)))`` on gathered edges of `x`:
    concrete CPU data, autograd on (without it, training-mode BatchNorm still runs the chain), and
    two or more Linear -> ReLU -> BatchNorm blocks with batch statistics (every EdgeConv of DGCNN
    and GCN-Contact and PointNet++'s set abstractions, in training)."""
    blocks = (first, *rest)
    return (
        torch.is_grad_enabled()
        and x.device.type == "cpu"
        and is_concrete(x)
        and len(blocks) >= 2
        and all(b.act and b.bn is not None and b.bn.training and b.bn.affine and b.bn.track_running_stats for b in blocks)
    )


def folded_edge_max(first: LinearBlock, rest: MLP, a: torch.Tensor, c: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """Inference (eval, no autograd) of ``max_k rest(first.post(a_i + c_idx[i,k]))`` -> (B, M, C):
    `a` (B, M, C1) and `c` (B, N, C1) the factorised first Linear (`EdgeConv`, set abstraction),
    `idx` (B, M, K). `first`'s BatchNorm folds into `rest`'s first Linear and the last one goes after
    the max, so no normalised edge tensor is formed; the gather + add + ReLU and the max are one
    compiled pass each on CPU (`gather_relu`, `signed_max`)."""
    h = gather_relu(a, c, idx) if first.act else gather_points(c, idx) + a.unsqueeze(2)
    pending = bn_affine(first.bn) if first.bn is not None else None
    return max_affine(*folded_blocks(list(rest), h, pending), dim=2)
