"""A two-layer EdgeConv MLP and its max over neighbours in training, in compiled passes.

``max_k BN2(ReLU(Linear2(BN1(ReLU(a_i + c_j)))))`` over the K neighbours j of each point i, both
BatchNorms in training mode (batch statistics; running statistics updated as `nn.BatchNorm1d`
updates them), where ``a_i + c_j`` is the factorised first Linear of `backbones.layers.EdgeConv`.
Autograd on the module chain makes about 20 element-wise passes over (B·N·K, C) edge tensors per
training step (gather, ReLU, each BatchNorm's statistics, normalisation and backward, the max and
its backward), and those passes, not the multiply-adds, take most of DGCNN's and GCN-Contact's step.
Here each direction is two compiled passes (numba, the GIL released, rows spread over torch's threads)
around the GEMMs, which stay torch's:

- forward: gather + add + ReLU + BN1's sums -> r; BN1 folds into Linear2 with its batch statistics
  (``W·diag(s1)``, ``b + W·t1``), as inference folds it, one oneDNN GEMM with the ReLU; then BN2's sums + the max over K of
  ``y = ReLU(z)`` in one pass. BN2 is an affine ``s2·y + t2`` per channel, so its max is
  ``s2·max_k y + t2`` (``min_k`` where s2 < 0, i.e. where BN2's weight is negative).
- backward: BN2's gradient is dense over the edges but its upstream part sparse (one edge per point
  and channel), so ``dz = [y > 0]·(α + β·y + sparse)`` with per-channel α, β, in one pass with its
  sums; the GEMMs; then BN1's two sums, and one pass for ``dr = [r > 0]·(s1·dr1 + u·r + v)``, summed
  over K into a_i and scattered into c_j. The gradient at tied maxima goes to the first, as
  `torch.max`'s does (ties at 0 are masked by the ReLU).

Rows are split by sample (a sample's neighbours are its own points), so the scatter has no races.
"""

from __future__ import annotations

import numba
import numpy as np
import torch
from torch import nn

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
def _bn2_backward(y, K, per_sample, chosen_k, sparse, alpha, beta, dz, dz_sum, lo, hi):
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
def _bn1_sums(dr1, r, K, per_sample, s, sr, lo, hi):
    """Per-sample sums (B, C) of dr1 and dr1·r."""
    C = r.shape[1]
    for p in range(lo * per_sample, hi * per_sample):
        b = p // per_sample
        for k in range(K):
            e = p * K + k
            for ch in range(C):
                s[b, ch] += dr1[e, ch]
                sr[b, ch] += dr1[e, ch] * r[e, ch]


@numba.njit(nogil=True, cache=True)
def _bn1_backward(dr1, r, gi, per_sample, s1, u, v, da, dc, lo, hi):
    """dr = [r > 0]·(s1·dr1 + u·r + v) per edge, summed over k into da and scattered into dc."""
    K, C = gi.shape[1], r.shape[1]
    for p in range(lo * per_sample, hi * per_sample):
        for ch in range(C):
            da[p, ch] = 0.0
        for k in range(K):
            j = gi[p, k]
            e = p * K + k
            for ch in range(C):
                x = r[e, ch]
                if x > 0:
                    d = s1[ch] * dr1[e, ch] + u[ch] * x + v[ch]
                    da[p, ch] += d
                    dc[j, ch] += d


def _np(t: torch.Tensor) -> np.ndarray:
    return t.detach().numpy()


def _stats(s: torch.Tensor, q: torch.Tensor, count: int, bn: nn.BatchNorm1d, dtype: torch.dtype) -> tuple[torch.Tensor, torch.Tensor]:
    """(mean, 1/std) from per-sample float64 sums, and `bn`'s running statistics updated as
    `nn.BatchNorm1d` updates them (unbiased variance)."""
    mean = s.sum(0) / count
    var = (q.sum(0) / count - mean.square()).clamp_(min=0.0)
    with torch.no_grad():
        bn.num_batches_tracked += 1
        m = bn.momentum if bn.momentum is not None else 1.0 / float(bn.num_batches_tracked)
        bn.running_mean.mul_(1 - m).add_(mean.to(bn.running_mean.dtype), alpha=m)
        bn.running_var.mul_(1 - m).add_((var * count / max(count - 1, 1)).to(bn.running_var.dtype), alpha=m)
    return mean.to(dtype), (var + bn.eps).rsqrt().to(dtype)


class _EdgeMLPMax(torch.autograd.Function):
    @staticmethod
    def forward(ctx, a, c, gi, samples, g1, b1, weight, bias, g2, b2, bn1, bn2):  # type: ignore[override]
        P, K = gi.shape
        E, C1, per = P * K, a.shape[1], P // samples
        f64 = {"dtype": torch.float64}
        r = a.new_empty(E, C1)
        s, q = torch.zeros(samples, C1, **f64), torch.zeros(samples, C1, **f64)
        over_rows(_gather_relu_sums, samples, _np(a), _np(c), _np(gi), per, _np(r), _np(s), _np(q))
        mu1, inv1 = _stats(s, q, E, bn1, a.dtype)
        s1 = g1 * inv1
        t1 = b1 - mu1 * s1
        y = linear_relu(r, weight * s1, torch.addmv(bias, weight, t1))  # (E, C2)
        C2 = y.shape[1]
        s, q = torch.zeros(samples, C2, **f64), torch.zeros(samples, C2, **f64)
        chosen, chosen_k = a.new_empty(P, C2), torch.empty(P, C2, dtype=torch.int64)
        down = (g2 < 0).detach().numpy()
        over_rows(_sums_and_extreme, samples, _np(y), K, per, down, _np(s), _np(q), _np(chosen), _np(chosen_k))
        mu2, inv2 = _stats(s, q, E, bn2, a.dtype)
        s2 = g2 * inv2
        ctx.save_for_backward(r, y, gi, weight, mu1, inv1, s1, t1, g2, mu2, inv2, chosen, chosen_k)
        ctx.samples = samples
        return chosen * s2 + (b2 - mu2 * s2)

    @staticmethod
    def backward(ctx, grad):  # type: ignore[override]
        r, y, gi, weight, mu1, inv1, s1, t1, g2, mu2, inv2, chosen, chosen_k = ctx.saved_tensors
        samples = ctx.samples
        P, K = gi.shape
        E, C1, C2, per = P * K, r.shape[1], y.shape[1], P // samples
        grad = grad.contiguous()
        # BN2: the output is s2·(y* − mu2) + b2 at the chosen edge y* of each point and channel
        d_b2 = grad.sum(0)
        d_g2 = (grad * (chosen - mu2) * inv2).sum(0)
        m1, m2 = g2 * d_b2 / E, g2 * d_g2 / E  # edge means of dL/dx̂2 and of dL/dx̂2 · x̂2
        alpha, beta = inv2 * (mu2 * inv2 * m2 - m1), -inv2 * inv2 * m2
        dz, dz_sum = torch.empty_like(y), torch.zeros(samples, C2, dtype=torch.float64)
        sparse = (grad * g2 * inv2).contiguous()
        over_rows(_bn2_backward, samples, _np(y), K, per, _np(chosen_k), _np(sparse), _np(alpha), _np(beta), _np(dz), _np(dz_sum))
        d_bias = dz_sum.sum(0).to(y.dtype)
        # Linear2 on the BN1-normalised edges r1 = r·s1 + t1
        d_weight = torch.addr(torch.mm(dz.t(), r) * s1, d_bias, t1)
        dr1 = dz @ weight  # (E, C1)
        # BN1
        s, sr = torch.zeros(samples, C1, dtype=torch.float64), torch.zeros(samples, C1, dtype=torch.float64)
        over_rows(_bn1_sums, samples, _np(dr1), _np(r), K, per, _np(s), _np(sr))
        d_b1 = s.sum(0).to(r.dtype)
        d_g1 = (sr.sum(0).to(r.dtype) - mu1 * d_b1) * inv1
        n1, nx = d_b1 / E, d_g1 / E
        u = -s1 * nx * inv1
        v = s1 * (nx * inv1 * mu1 - n1)
        da, dc = r.new_empty(P, C1), r.new_zeros(P, C1)
        over_rows(_bn1_backward, samples, _np(dr1), _np(r), _np(gi), per, _np(s1), _np(u), _np(v), _np(da), _np(dc))
        return da, dc, None, None, d_g1, d_b1, d_weight, d_bias, d_g2, d_b2, None, None


def edge_mlp_max(
    a: torch.Tensor, c: torch.Tensor, idx: torch.Tensor, bn1: nn.BatchNorm1d, linear: nn.Linear, bn2: nn.BatchNorm1d
) -> torch.Tensor:
    """``max_k BN2(ReLU(linear(BN1(ReLU(a_i + c_idx[i,k])))))`` -> (B, N, C2), in training mode.

    `a` (B, N, C1) per-point terms (bias included), `c` (B, N, C1) the terms gathered at `idx`
    (B, N, K) among the same sample's points; CPU tensors. The same values, gradients and running
    statistics as autograd on the module chain, to float rounding (tests/test_reference_impl.py).
    """
    B, N, K = idx.shape
    offset = torch.arange(B, device=idx.device).mul_(N).view(B, 1, 1)
    gi = (idx + offset).reshape(B * N, K).contiguous()
    flat = [t.reshape(B * N, -1).contiguous() for t in (a, c)]
    out = _EdgeMLPMax.apply(*flat, gi, B, bn1.weight, bn1.bias, linear.weight, linear.bias, bn2.weight, bn2.bias, bn1, bn2)
    return out.view(B, N, -1)
