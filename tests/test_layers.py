"""The fast forms of the building blocks compute what the plain forms do: oneDNN's fused Linear +
ReLU against addmm + ReLU (values and gradients), and eval-mode BatchNorm folding (into the next
Linear, through a max) against running every layer as built, for every backbone."""

from __future__ import annotations

import copy

import pytest
import torch
import torch.nn.functional as F
from _helpers import BACKBONES, random_cloud
from torch import nn

from backbones import build_contact_model, pointnet2
from backbones.layers import EdgeConv, bn_affine, max_affine
from backbones.ops.edge_mlp import edge_mlp_max
from backbones.ops.linear import _fusable, linear_relu
from backbones.pointnet2 import SetAbstraction


def _scramble_norms(model: nn.Module, seed: int = 0) -> None:
    """Running statistics away from (0, 1) and BatchNorm scales of both signs, so a wrong fold shows."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for m in model.modules():
            if isinstance(m, nn.BatchNorm1d):
                for t, lo, hi in ((m.running_mean, -0.5, 0.5), (m.running_var, 0.5, 2.0), (m.weight, -1.5, 1.5), (m.bias, -0.5, 0.5)):
                    t.copy_(torch.rand(t.shape, generator=g, dtype=t.dtype) * (hi - lo) + lo)


def test_fused_linear_relu_matches_addmm_relu() -> None:
    g = torch.Generator().manual_seed(0)
    x, w, b = (torch.randn(*s, generator=g) for s in ((500, 24), (40, 24), (40,)))
    upstream = torch.randn(500, 40, generator=g)
    assert _fusable(x) == torch.backends.mkldnn.is_available()
    grads = []
    for fn in (linear_relu, lambda x, w, b: F.relu(F.linear(x, w, b))):
        leaves = [t.clone().requires_grad_() for t in (x, w, b)]
        out = fn(*leaves)
        out.backward(upstream)
        grads.append([out.detach(), *(t.grad for t in leaves)])
    for fast, ref in zip(*grads):
        torch.testing.assert_close(fast, ref, rtol=1e-5, atol=1e-5)
    assert not _fusable(x.double()) and not _fusable(torch.empty(2, 2, device="meta"))


def test_max_affine_is_max_of_the_affine() -> None:
    g = torch.Generator().manual_seed(1)
    a = torch.randn(3, 7, 5, generator=g)
    scale, shift = torch.tensor([2.0, -1.0, 0.0, -0.5, 1.0]), torch.randn(5, generator=g)
    torch.testing.assert_close(max_affine(a, (scale, shift), dim=1), (a * scale + shift).amax(1))
    bn = nn.BatchNorm1d(5).eval()
    _scramble_norms(bn)
    s, t = bn_affine(bn)
    torch.testing.assert_close(a.reshape(-1, 5) * s + t, bn(a.reshape(-1, 5)))


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
@pytest.mark.parametrize("name", BACKBONES)
def test_folded_inference_equals_layers_as_built(name: str, dtype: torch.dtype) -> None:
    """Eval without autograd folds every BatchNorm; with autograd it runs the layers as built.

    float64 shows the folds are exact algebra; float32 that the fused kernels agree to rounding
    (DGCNN rebuilds its graph from features, so a rounding-level change may swap a near-tied
    neighbour: its float32 tolerance is wider).
    """
    torch.manual_seed(0)
    model = build_contact_model(name, **({"fps_start": "first"} if name == "pointnet2" else {})).to(dtype).eval()
    _scramble_norms(model)
    pos, feat = random_cloud(2, 300, dtype=dtype)
    with torch.no_grad():
        folded = model(pos, feat)
    as_built = model(pos, feat).detach()
    tol = {torch.float64: 1e-10, torch.float32: 1e-3 if name == "dgcnn" else 1e-5}[dtype]
    torch.testing.assert_close(folded, as_built, rtol=tol, atol=tol)


def _edgeconv_step(conv: EdgeConv, x: torch.Tensor, idx: torch.Tensor, compiled: bool, grad: torch.Tensor) -> tuple:
    """Output, input gradient, parameter gradients and BatchNorm buffers of one training step."""
    conv = copy.deepcopy(conv).train()
    x = x.clone().requires_grad_(True)
    if not compiled:
        conv.compiled_training = lambda x: False
    assert conv.compiled_training(x) is compiled
    out = conv(x, idx)
    out.backward(grad)
    return out.detach(), x.grad, [p.grad for p in conv.parameters()], [b.clone() for b in conv.buffers()]


def _assert_same_step(got: tuple, want: tuple) -> None:
    """Output, input gradient, parameter gradients and BatchNorm buffers agree to float64 rounding."""
    torch.testing.assert_close(got[0], want[0], rtol=1e-10, atol=1e-12)
    torch.testing.assert_close(got[1], want[1], rtol=1e-9, atol=1e-11)
    for g, w in zip(got[2], want[2]):
        torch.testing.assert_close(g, w, rtol=1e-9, atol=1e-10)
    for g, w in zip(got[3], want[3]):
        torch.testing.assert_close(g, w, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("negative_bn", [False, True])
def test_compiled_edgeconv_training_equals_autograd_on_the_edges(negative_bn: bool) -> None:
    """`edge_mlp_max` against the module chain on the (B, N, K, C) edge tensor, float64: values,
    gradients of the input and of every parameter, running statistics. A negative BN2 weight takes
    the max through the min over K; repeated neighbours give exact ties."""
    torch.manual_seed(0)
    B, N, K, C = 2, 60, 6, 5
    conv = EdgeConv(C, (16, 12)).double()
    with torch.no_grad():
        for p in conv.parameters():
            p.copy_(torch.randn_like(p))
        if negative_bn:
            conv.rest[0].bn.weight[::2] *= -1
    x = torch.randn(B, N, C, dtype=torch.float64)
    idx = torch.randint(N, (B, N, K))
    idx[:, :, 1] = idx[:, :, 0]  # a neighbour twice: tied edges
    grad = torch.randn(B, N, 12, dtype=torch.float64)
    got, want = (_edgeconv_step(conv, x, idx, compiled, grad) for compiled in (True, False))
    _assert_same_step(got, want)


@pytest.mark.parametrize("negative_bn", [False, True])
def test_compiled_set_abstraction_training_equals_autograd(negative_bn: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    """PointNet++'s set abstraction (three blocks, ball-query groups padded with repeated points,
    so exact ties) through `edge_mlp_max` against the module chain, float64: output, gradients of
    the input features and of every parameter, running statistics."""
    torch.manual_seed(1)
    B, N, F_in = 2, 120, 4
    sa = SetAbstraction(F_in, (16, 12, 10), ratio=0.25, radius=0.3, max_neighbors=12).double()
    with torch.no_grad():
        for p in sa.parameters():
            p.copy_(torch.randn_like(p))
        if negative_bn:
            sa.rest[-1].bn.weight[::2] *= -1
            sa.rest[0].bn.weight[1::3] *= -1
    pos = torch.rand(B, N, 3, dtype=torch.float64)
    x = torch.randn(B, N, F_in, dtype=torch.float64)
    grad = torch.randn(B, 30, 10, dtype=torch.float64)

    def step(compiled: bool) -> tuple:
        module = copy.deepcopy(sa).train()
        feats = x.clone().requires_grad_(True)
        with monkeypatch.context() as mp:
            if not compiled:
                mp.setattr(pointnet2, "compiled_edge_training", lambda *args: False)
            assert pointnet2.compiled_edge_training(feats, module.first, module.rest) is compiled
            _, out = module(pos, feats, None)
        out.backward(grad)
        return out.detach(), feats.grad, [p.grad for p in module.parameters()], [b.clone() for b in module.buffers()]

    got, want = step(True), step(False)
    _assert_same_step(got, want)


def test_edge_mlp_max_needs_a_second_block() -> None:
    bn = nn.BatchNorm1d(4)
    with pytest.raises(ValueError, match="at least one \\(Linear, BatchNorm\\) block"):
        edge_mlp_max(torch.zeros(1, 3, 4), torch.zeros(1, 3, 4), torch.zeros(1, 3, 2, dtype=torch.long), bn, [])


def test_compiled_edgeconv_only_in_cpu_training_with_autograd() -> None:
    conv = EdgeConv(5, (16, 12))
    x = torch.randn(1, 8, 5)
    assert conv.train().compiled_training(x)
    assert not conv.eval().compiled_training(x)  # running statistics: the folded path
    with torch.no_grad():
        assert not conv.train().compiled_training(x)
    assert not EdgeConv(5, (16,)).train().compiled_training(x)  # one block: the chain
