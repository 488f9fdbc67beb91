"""Linear + ReLU as one oneDNN kernel on CPU (bias and ReLU in the GEMM's epilogue)."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from ._checks import is_concrete


def _fusable(x: torch.Tensor) -> bool:
    """Whether `linear_relu` may use oneDNN's fused kernel: concrete float32 CPU data (traced, fake
    and meta tensors take the addmm path, which the cost counters see)."""
    return x.device.type == "cpu" and x.dtype == torch.float32 and torch.backends.mkldnn.is_available() and is_concrete(x)


class _OneDNNLinearReLU(torch.autograd.Function):
    """relu(x Wᵀ + b) by oneDNN with bias and ReLU in the GEMM's epilogue; backward as autograd's
    for addmm + ReLU (the mask from the output)."""

    @staticmethod
    def forward(ctx, x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:  # type: ignore[override]
        out = torch.ops.mkldnn._linear_pointwise(x, weight, bias, "relu", [], "")
        ctx.save_for_backward(x, weight, out)
        return out

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> tuple[torch.Tensor | None, ...]:  # type: ignore[override]
        x, weight, out = ctx.saved_tensors
        g = torch.ops.aten.threshold_backward(grad, out, 0)
        need_x, need_w, need_b = ctx.needs_input_grad
        return (g @ weight if need_x else None, g.t() @ x if need_w else None, g.sum(0) if need_b else None)


def linear_relu(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """``relu(x Wᵀ + b)`` for `x` (M, C_in) -> (M, C_out), a fresh tensor.

    On CPU one oneDNN kernel: addmm first copies the bias into its output and the ReLU then reads
    and writes it again, two extra passes over a tensor that is memory-bound at edge scale
    (measured: 2x faster for (452160, 64) x (64, 64), bit-identical). Elsewhere addmm + ReLU.
    """
    if _fusable(x):
        return _OneDNNLinearReLU.apply(x, weight, bias)
    return F.relu(F.linear(x, weight, bias), inplace=True)
