"""An edge MLP and its max over neighbours in training, in compiled passes.

``max_k BN_L(ReLU(Linear_L(... BN_1(ReLU(Linear_1(BN_0(ReLU(a_i + c_j))))) ...)))`` over the K
neighbours j of each point i, every BatchNorm in training mode (batch statistics; running
statistics updated as `nn.BatchNorm1d` updates them), where ``a_i + c_j`` is a factorised first
Linear: EdgeConv's ``(W_a − W_b) x_i + W_b x_j`` (`backbones.layers.EdgeConv`, two blocks) and
PointNet++'s set abstraction's ``W [x_j, pos_j] − W_pos pos_i`` (three blocks). Autograd on the
module chain makes about ten element-wise passes per block over the (B·M·K, C) edge tensors of a
training step (gather, ReLU, each BatchNorm's statistics, normalisation and backward, the max and
its backward), and those passes, not the multiply-adds, took most of those networks' steps. Here
each block is one compiled pass per direction (numba, the GIL released, rows spread over torch's
threads) beside its GEMMs, which stay oneDNN's:

- forward: gather + add + ReLU + BN_0's sums -> r; each BatchNorm folds into the next Linear with
  its batch statistics (``W·diag(s)``, ``b + W·t``), as inference folds it, in one oneDNN GEMM with
  the ReLU, then one pass for the next BatchNorm's sums; the last block's pass also takes the max
  over K. The last BatchNorm is an affine ``s·y + t`` per channel, so its max is ``s·max_k y + t``
  (``min_k`` where s < 0, i.e. where its weight is negative).
- backward: the last BatchNorm's gradient is dense over the edges but its upstream part sparse (one
  edge per point and channel), so ``dz = [y > 0]·(α + β·y + sparse)`` with per-channel α, β, in one
  pass with its sums; then per block the GEMMs, the BatchNorm's two sums and one pass for
  ``dz = [y > 0]·(s·dy + u·y + v)``, the first block's summed over K into a_i and scattered into
  c_j. The gradient at tied maxima goes to the first, as `torch.max`'s does (ties at 0 are masked
  by the ReLU).

Rows are split by sample (a sample's neighbours are its own points), so the scatter has no races;
every sum is per sample, so the result does not depend on the thread count.

At inference the BatchNorms fold with their running statistics (`backbones.layers.folded_edge_max`),
and two compiled passes here replace five torch passes over the edge tensor: `gather_relu`
(gather + add + ReLU) and `signed_max` (the max over K, the min on the channels whose folded scale
is negative: one pass where ``where(up, amax, amin)`` made two reductions and a select).
"""

from __future__ import annotations

from collections.abc import Sequence

import numba
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from ._checks import is_concrete
from .gather import flat_index, gather_points
from .linear import linear_relu
from .threads import over_rows


@numba.njit(nogil=True, cache=True)
def _gather_relu_sums(a, c, gi, per_sample, r, s, q, lo, hi):
    """r[p·K + k] = relu(a[p] + c[gi[p, k]]) for the points of samples lo..hi − 1; s, q (B, C):
    per-sample sums of r and r² (float64)."""
    K, C = gi.shape[1], a.shape[1]
    for p in range(lo * per_sample, hi * per_sample):
        b = p // per_sample
        for k in range(K):
            j = gi[p, k]
            e = p * K + k
            for ch in range(C):
                v = max(a[p, ch] + c[j, ch], 0.0)
                r[e, ch] = v
                s[b, ch] += v
                q[b, ch] += v * v


@numba.njit(nogil=True, cache=True)
def _sums_and_extreme(y, K, per_sample, down, s, q, chosen, chosen_k, lo, hi):
    """Per-sample sums of y and y² (B, C) and, per point and channel, the max of y over its K
    edges (the min where `down`) with the first edge reaching it."""
    C = y.shape[1]
    for p in range(lo * per_sample, hi * per_sample):
        b = p // per_sample
        for ch in range(C):
            chosen[p, ch] = y[p * K, ch]
            chosen_k[p, ch] = 0
        for k in range(K):
            e = p * K + k
            for ch in range(C):
                v = y[e, ch]
                s[b, ch] += v
                q[b, ch] += v * v
                if (v < chosen[p, ch]) if down[ch] else (v > chosen[p, ch]):
                    chosen[p, ch] = v
                    chosen_k[p, ch] = k


@numba.njit(nogil=True, cache=True)
def _bn_max_backward(y, K, per_sample, chosen_k, sparse, alpha, beta, dz, dz_sum, lo, hi):
    """dz = [y > 0]·(alpha + beta·y + sparse at the chosen edge), and its per-sample sums (B, C)."""
    C = y.shape[1]
    for p in range(lo * per_sample, hi * per_sample):
        b = p // per_sample
        for k in range(K):
            e = p * K + k
            for ch in range(C):
                v = y[e, ch]
                d = 0.0
                if v > 0:
                    d = alpha[ch] + beta[ch] * v
                    if chosen_k[p, ch] == k:
                        d += sparse[p, ch]
                dz[e, ch] = d
                dz_sum[b, ch] += d


@numba.njit(nogil=True, cache=True)
def _pair_sums(x, y, K, per_sample, s, sy, lo, hi):
    """Per-sample sums (B, C) of x and x·y over the edges of samples lo..hi − 1 (x = y: the sums of
    y and y² a BatchNorm's statistics need; x = dL/dy: those of its backward)."""
    C = y.shape[1]
    for p in range(lo * per_sample, hi * per_sample):
        b = p // per_sample
        for e in range(p * K, (p + 1) * K):
            for ch in range(C):
                s[b, ch] += x[e, ch]
                sy[b, ch] += x[e, ch] * y[e, ch]


@numba.njit(nogil=True, cache=True)
def _bn_relu_backward(dy, y, K, per_sample, scale, u, v, dz, dz_sum, lo, hi):
    """dz = [y > 0]·(scale·dy + u·y + v) per edge, and its per-sample sums (B, C)."""
    C = y.shape[1]
    for p in range(lo * per_sample, hi * per_sample):
        b = p // per_sample
        for e in range(p * K, (p + 1) * K):
            for ch in range(C):
                x = y[e, ch]
                d = 0.0
                if x > 0:
                    d = scale[ch] * dy[e, ch] + u[ch] * x + v[ch]
                dz[e, ch] = d
                dz_sum[b, ch] += d


@numba.njit(nogil=True, cache=True)
def _bn_relu_scatter_backward(dy, y, gi, per_sample, scale, u, v, da, dc, lo, hi):
    """dz = [y > 0]·(scale·dy + u·y + v) per edge, summed over k into da and scattered into dc."""
    K, C = gi.shape[1], y.shape[1]
    for p in range(lo * per_sample, hi * per_sample):
        for ch in range(C):
            da[p, ch] = 0.0
        for k in range(K):
            j = gi[p, k]
            e = p * K + k
            for ch in range(C):
                x = y[e, ch]
                if x > 0:
                    d = scale[ch] * dy[e, ch] + u[ch] * x + v[ch]
                    da[p, ch] += d
                    dc[j, ch] += d


@numba.njit(nogil=True, cache=True)
def _gather_relu(a, c, gi, r, lo, hi):
    """r[p·K + k] = relu(a[p] + c[gi[p, k]]) for rows lo..hi − 1 of a."""
    K, C = gi.shape[1], a.shape[1]
    for p in range(lo, hi):
        for k in range(K):
            j = gi[p, k]
            e = p * K + k
            for ch in range(C):
                r[e, ch] = max(a[p, ch] + c[j, ch], 0.0)


@numba.njit(nogil=True, cache=True)
def _signed_extreme(x, down, out, lo, hi):
    """out[r] = max over k of x[r, k] per channel (the min where down) for rows lo..hi − 1 of (R, K, C)."""
    K, C = x.shape[1], x.shape[2]
    for r in range(lo, hi):
        for ch in range(C):
            out[r, ch] = x[r, 0, ch]
        for k in range(1, K):
            for ch in range(C):
                v = x[r, k, ch]
                if (v < out[r, ch]) if down[ch] else (v > out[r, ch]):
                    out[r, ch] = v


def _compiled(*tensors: torch.Tensor) -> bool:
    """Whether the compiled passes may run: concrete CPU float data outside autograd."""
    return all(t.device.type == "cpu" and is_concrete(t) and not t.requires_grad for t in tensors) and tensors[0].dtype in (
        torch.float32,
        torch.float64,
    )


def gather_relu(a: torch.Tensor, c: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """``relu(a_i + c_idx[i,k])`` -> (B, M, K, C), a fresh tensor, for `a` (B, M, C), `c` (B, N, C)
    and `idx` (B, M, K) into the same sample's N points. One compiled pass on concrete CPU tensors
    without autograd; torch's gather, add and in-place ReLU elsewhere (the path cost counters see)."""
    B, M, K = idx.shape
    if not _compiled(a, c) or a.dtype != c.dtype:
        return F.relu(gather_points(c, idx) + a.unsqueeze(2), inplace=True)
    N, C = c.shape[1], c.shape[2]
    gi = flat_index(idx, N).reshape(B * M, K).contiguous()
    r = a.new_empty(B * M * K, C)
    over_rows(_gather_relu, B * M, _np(a.reshape(B * M, C).contiguous()), _np(c.reshape(B * N, C).contiguous()), _np(gi), _np(r))
    return r.view(B, M, K, C)


def signed_max(x: torch.Tensor, up: torch.Tensor, dim: int) -> torch.Tensor:
    """Per channel (the last dimension, `up` (C,) bool) the max over `dim` of `x` where `up` and the
    min elsewhere: ``where(up, x.amax(dim), x.amin(dim))``, in one compiled pass on concrete CPU
    tensors without autograd."""
    dim = dim % x.dim()
    if not _compiled(x) or dim == x.dim() - 1:
        return torch.where(up, x.amax(dim), x.amin(dim))
    shape = x.shape[:dim] + x.shape[dim + 1 :]
    rows = x.reshape(int(np.prod(x.shape[:dim], dtype=np.int64)), x.shape[dim], -1).contiguous()
    down = (~up).repeat(rows.shape[2] // x.shape[-1])  # one flag per element of the trailing dimensions
    out = x.new_empty(rows.shape[0], rows.shape[2])
    over_rows(_signed_extreme, rows.shape[0], _np(rows), down.numpy(), _np(out))
    return out.view(shape)


def _np(t: torch.Tensor) -> np.ndarray:
    return t.detach().numpy()


def _zeros(samples: int, channels: int) -> torch.Tensor:
    return torch.zeros(samples, channels, dtype=torch.float64)


def _affine(
    s: torch.Tensor, q: torch.Tensor, count: int, bn: nn.BatchNorm1d, weight: torch.Tensor, bias: torch.Tensor, dtype: torch.dtype
) -> tuple[torch.Tensor, ...]:
    """(mean, 1/std, scale, shift) of a training-mode BatchNorm from per-sample float64 sums of its
    input and its square over `count` rows, ``scale·y + shift`` being its output; `bn`'s running
    statistics updated as `nn.BatchNorm1d` updates them (unbiased variance)."""
    mean = s.sum(0) / count
    var = (q.sum(0) / count - mean.square()).clamp_(min=0.0)
    with torch.no_grad():
        bn.num_batches_tracked += 1
        m = bn.momentum if bn.momentum is not None else 1.0 / float(bn.num_batches_tracked)
        bn.running_mean.mul_(1 - m).add_(mean.to(bn.running_mean.dtype), alpha=m)
        bn.running_var.mul_(1 - m).add_((var * count / max(count - 1, 1)).to(bn.running_var.dtype), alpha=m)
    mean, inv = mean.to(dtype), (var + bn.eps).rsqrt().to(dtype)
    scale = weight * inv
    return mean, inv, scale, bias - mean * scale


class _EdgeMLPMax(torch.autograd.Function):
    """`params`: BN_0's weight and bias, then per following block its Linear's weight and bias and
    its BatchNorm's weight and bias; `bns`: the blocks' BatchNorm modules (running statistics)."""

    @staticmethod
    def forward(ctx, a, c, gi, samples, bns, *params):  # type: ignore[override]
        P, K = gi.shape
        E, per = P * K, P // samples
        layers = [params[2 + 4 * i : 6 + 4 * i] for i in range(len(bns) - 1)]
        x = a.new_empty(E, a.shape[1])
        s, q = _zeros(samples, a.shape[1]), _zeros(samples, a.shape[1])
        over_rows(_gather_relu_sums, samples, _np(a), _np(c), _np(gi), per, _np(x), _np(s), _np(q))
        affines = [_affine(s, q, E, bns[0], params[0], params[1], a.dtype)]
        acts = [x]
        for i, (weight, bias, g, b) in enumerate(layers):
            scale, shift = affines[-1][2:]
            y = linear_relu(x, weight * scale, torch.addmv(bias, weight, shift))  # (E, C)
            s, q = _zeros(samples, y.shape[1]), _zeros(samples, y.shape[1])
            if i < len(layers) - 1:
                over_rows(_pair_sums, samples, _np(y), _np(y), K, per, _np(s), _np(q))
            else:
                chosen, chosen_k = y.new_empty(P, y.shape[1]), torch.empty(P, y.shape[1], dtype=torch.int64)
                down = (g < 0).detach().numpy()
                over_rows(_sums_and_extreme, samples, _np(y), K, per, down, _np(s), _np(q), _np(chosen), _np(chosen_k))
            affines.append(_affine(s, q, E, bns[i + 1], g, b, a.dtype))
            acts.append(y)
            x = y
        weights = [layer[0] for layer in layers]
        ctx.save_for_backward(gi, chosen, chosen_k, layers[-1][2], *acts, *weights, *(t for aff in affines for t in aff))
        ctx.samples, ctx.blocks, ctx.sources = samples, len(bns), c.shape[0]
        _, _, scale, shift = affines[-1]
        return chosen * scale + shift

    @staticmethod
    def backward(ctx, grad):  # type: ignore[override]
        L, samples = ctx.blocks, ctx.samples
        gi, chosen, chosen_k, g_last, *saved = ctx.saved_tensors
        acts, weights, flat = saved[:L], saved[L : 2 * L - 1], saved[2 * L - 1 :]
        affines = [flat[4 * i : 4 * i + 4] for i in range(L)]
        P, K = gi.shape
        E, per = P * K, P // samples
        grad = grad.contiguous()
        # the last BatchNorm: the output is g·inv·(y* − mean) + b at the chosen edge y* of each point and channel
        mean, inv, _, _ = affines[-1]
        d_b = grad.sum(0)
        d_g = (grad * (chosen - mean) * inv).sum(0)
        m1, m2 = g_last * d_b / E, g_last * d_g / E  # edge means of dL/dx̂ and of dL/dx̂ · x̂
        alpha, beta = inv * (mean * inv * m2 - m1), -inv * inv * m2
        y = acts[-1]
        dz, dz_sum = torch.empty_like(y), _zeros(samples, y.shape[1])
        sparse = (grad * g_last * inv).contiguous()
        over_rows(_bn_max_backward, samples, _np(y), K, per, _np(chosen_k), _np(sparse), _np(alpha), _np(beta), _np(dz), _np(dz_sum))
        grads: list[torch.Tensor] = [d_b, d_g]  # parameter gradients, last first
        for i in reversed(range(L - 1)):  # block i + 1: acts[i] -> BN_i -> Linear -> ReLU -> acts[i + 1]
            r = acts[i]
            mean, inv, scale, shift = affines[i]
            d_bias = dz_sum.sum(0).to(r.dtype)
            d_weight = torch.addr(torch.mm(dz.t(), r) * scale, d_bias, shift)
            dy = dz @ weights[i]  # (E, C_i): the gradient at BN_i's output
            s, sy = _zeros(samples, r.shape[1]), _zeros(samples, r.shape[1])
            over_rows(_pair_sums, samples, _np(dy), _np(r), K, per, _np(s), _np(sy))
            d_b = s.sum(0).to(r.dtype)
            d_g = (sy.sum(0).to(r.dtype) - mean * d_b) * inv
            n1, nx = d_b / E, d_g / E
            u, v = -scale * nx * inv, scale * (nx * inv * mean - n1)
            grads += [d_bias, d_weight, d_b, d_g]
            if i > 0:
                dz, dz_sum = torch.empty_like(r), _zeros(samples, r.shape[1])
                over_rows(_bn_relu_backward, samples, _np(dy), _np(r), K, per, _np(scale), _np(u), _np(v), _np(dz), _np(dz_sum))
        r = acts[0]
        da, dc = r.new_empty(P, r.shape[1]), r.new_zeros(ctx.sources, r.shape[1])
        over_rows(_bn_relu_scatter_backward, samples, _np(dy), _np(r), _np(gi), per, _np(scale), _np(u), _np(v), _np(da), _np(dc))
        return da, dc, None, None, None, *reversed(grads)


def edge_mlp_max(
    a: torch.Tensor, c: torch.Tensor, idx: torch.Tensor, first_bn: nn.BatchNorm1d, layers: Sequence[tuple[nn.Linear, nn.BatchNorm1d]]
) -> torch.Tensor:
    """``max_k BN_L(ReLU(Linear_L(... BN_0(ReLU(a_i + c_idx[i,k])))))`` -> (B, M, C_L), in training mode.

    `a` (B, M, C0): the per-point terms (bias included) of the M points that aggregate; `c` (B, N,
    C0): the terms gathered at `idx` (B, M, K) among the same sample's N points; `first_bn` the
    first block's BatchNorm, then at least one (Linear, BatchNorm) block; CPU tensors. The same
    values, gradients and running statistics as autograd on the module chain, to float rounding
    (tests/test_layers.py, tests/test_reference_impl.py).
    """
    if not layers:
        raise ValueError("edge_mlp_max needs at least one (Linear, BatchNorm) block after the first BatchNorm")
    B, M, K = idx.shape
    N = c.shape[1]
    gi = flat_index(idx, N).reshape(B * M, K).contiguous()
    params = [first_bn.weight, first_bn.bias, *(t for linear, bn in layers for t in (linear.weight, linear.bias, bn.weight, bn.bias))]
    bns = (first_bn, *(bn for _, bn in layers))
    out = _EdgeMLPMax.apply(a.reshape(B * M, -1).contiguous(), c.reshape(B * N, -1).contiguous(), gi, B, bns, *params)
    return out.view(B, M, -1)
