"""The ``impl="reference"`` forms of DGCNN and GCN-Contact: the public code's computation (dense
distance matrices, concatenated (B, N, K, 2C) edge messages through unfactorised layers) with the
default form's parameters, so the same weights give the same function, forward and backward.
"""

from __future__ import annotations

from typing import Any

import pytest
import torch
from _helpers import random_cloud
from torch import nn
from torch.utils._python_dispatch import TorchDispatchMode

import backbones.dgcnn as dgcnn_mod
from backbones import build_contact_model
from backbones.layers import EdgeConv
from backbones.ops import dilation as dilation_mod

B, N = 2, 120

CASES = [
    pytest.param("dgcnn", {}, id="dgcnn"),
    pytest.param("gcn_contact", {}, id="gcn_contact"),
    pytest.param("gcn_contact", {"dilation": "edge_slice", "d": 3}, id="gcn_contact-edge_slice"),
    pytest.param("gcn_contact_combined", {}, id="gcn_contact_combined"),
]


def _pair(name: str, cfg: dict[str, Any]) -> tuple[nn.Module, nn.Module]:
    """(default, reference) float64 models with the same weights and non-trivial BN statistics."""
    torch.manual_seed(0)
    default = build_contact_model(name, **cfg).double()
    with torch.no_grad():
        for m in default.modules():
            if isinstance(m, nn.BatchNorm1d):
                m.running_mean.uniform_(-1, 1)
                m.running_var.uniform_(0.5, 2)
                m.weight.uniform_(-1.5, 1.5)  # negative scales too: the folded max must take the min there
    reference = build_contact_model(name, impl="reference", **cfg).double()
    reference.load_state_dict(default.state_dict())  # strict: same keys and shapes
    return default, reference


@pytest.mark.parametrize(("name", "cfg"), CASES)
def test_same_parameters_and_state_dict_keys(name: str, cfg: dict[str, Any]) -> None:
    default = build_contact_model(name, **cfg)
    reference = build_contact_model(name, impl="reference", **cfg)
    assert {k: v.shape for k, v in default.state_dict().items()} == {k: v.shape for k, v in reference.state_dict().items()}
    edge_convs = [m for m in reference.modules() if isinstance(m, EdgeConv)]
    assert edge_convs and {m.impl for m in edge_convs} == {"reference"}
    assert {m.impl for m in default.modules() if isinstance(m, EdgeConv)} == {"default"}


@pytest.mark.parametrize(("name", "cfg"), CASES)
def test_eval_outputs_match(name: str, cfg: dict[str, Any]) -> None:
    """Eval mode, with and without autograd (the default form folds its BatchNorms without)."""
    pos, feat = random_cloud(B, N, seed=31, dtype=torch.float64)
    default, reference = (m.eval() for m in _pair(name, cfg))
    with torch.no_grad():
        expected = default(pos, feat)
        torch.testing.assert_close(reference(pos, feat), expected, rtol=1e-9, atol=1e-11)
    torch.testing.assert_close(reference(pos, feat), expected, rtol=1e-9, atol=1e-11)


@pytest.mark.parametrize(("name", "cfg"), CASES)
def test_train_outputs_gradients_and_statistics_match(name: str, cfg: dict[str, Any]) -> None:
    """Train mode: the same logits, the same gradient for every parameter and the input features,
    and the same BatchNorm running statistics afterwards (same dropout masks via the same seed)."""
    pos, feat = random_cloud(B, N, seed=32, dtype=torch.float64)
    target = torch.randn(B, N, 10, generator=torch.Generator().manual_seed(33), dtype=torch.float64)
    runs = []
    for model in _pair(name, cfg):
        model.train()
        x = feat.clone().requires_grad_(True)
        torch.manual_seed(123)
        out = model(pos, x)
        (out * target).sum().backward()
        runs.append((out.detach(), x.grad, dict(model.named_parameters()), model.state_dict()))
    (out_d, gx_d, params_d, state_d), (out_r, gx_r, params_r, state_r) = runs
    torch.testing.assert_close(out_r, out_d, rtol=1e-9, atol=1e-10)
    torch.testing.assert_close(gx_r, gx_d, rtol=1e-8, atol=1e-9)
    for pname, p in params_d.items():
        assert p.grad is not None and bool(p.grad.abs().sum() > 0), pname
        torch.testing.assert_close(params_r[pname].grad, p.grad, rtol=1e-8, atol=1e-9, msg=lambda m, n=pname: f"{n}: {m}")
    for key, value in state_d.items():
        torch.testing.assert_close(state_r[key], value, rtol=1e-9, atol=1e-12)


def test_float32_outputs_match() -> None:
    """In float32 (the training dtype) the two forms agree to float rounding."""
    pos, feat = random_cloud(B, N, seed=34)
    torch.manual_seed(0)
    default = build_contact_model("gcn_contact").eval()
    reference = build_contact_model("gcn_contact", impl="reference").eval()
    reference.load_state_dict(default.state_dict())
    with torch.no_grad():
        torch.testing.assert_close(reference(pos, feat), default(pos, feat), rtol=1e-4, atol=1e-5)


class _Shapes(TorchDispatchMode):
    """Records the shape of every tensor an aten op returns."""

    def __init__(self) -> None:
        super().__init__()
        self.shapes: set[tuple[int, ...]] = set()

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):  # type: ignore[override]
        out = func(*args, **(kwargs or {}))
        for t in out if isinstance(out, (tuple, list)) else (out,):
            if isinstance(t, torch.Tensor):
                self.shapes.add(tuple(t.shape))
        return out


@pytest.mark.parametrize("impl", ["default", "reference"])
def test_edge_messages_are_formed_only_by_the_reference(impl: str) -> None:
    """The reference form builds the (B, N, K, 2C) messages and the K-times larger first layer
    output; the default form neither (its first layer runs per point)."""
    x = torch.randn(B, 50, 5, generator=torch.Generator().manual_seed(35))
    idx = torch.randint(0, 50, (B, 50, 7), generator=torch.Generator().manual_seed(36))
    conv = EdgeConv(5, (16, 8), impl).train()
    with _Shapes() as rec:
        conv(x, idx)
    assert ((B, 50, 7, 10) in rec.shapes) == (impl == "reference")


class _MethodRecorder:
    """Wraps `knn_graph`, recording the method of each call, then running the real op."""

    def __init__(self, real: Any, methods: list[str]):
        self.real, self.methods = real, methods

    def __call__(self, x: torch.Tensor, k: int, method: str = "auto", *args: Any, **kw: Any) -> torch.Tensor:
        self.methods.append(method)
        return self.real(x, k, method, *args, **kw)


@pytest.mark.parametrize("impl", ["default", "reference"])
def test_reference_knn_is_dense(monkeypatch: pytest.MonkeyPatch, impl: str) -> None:
    """The reference form searches each K-NN graph on the dense distance matrix; the searches are
    the same in number as the default form's (three for DGCNN, one per space for GCN-Contact)."""
    methods: list[str] = []
    for mod in (dgcnn_mod, dilation_mod):
        monkeypatch.setattr(mod, "knn_graph", _MethodRecorder(mod.knn_graph, methods))
    pos, feat = random_cloud(B, 80, seed=37)
    with torch.no_grad():
        for name in ("dgcnn", "gcn_contact"):
            build_contact_model(name, impl=impl).eval()(pos, feat)
    assert methods == (["dense"] if impl == "reference" else ["auto"]) * 5


def test_meta_tensors() -> None:
    """The reference forms run on meta tensors (the cost-counting path)."""
    for name in ("dgcnn", "gcn_contact"):
        with torch.device("meta"):
            model = build_contact_model(name, impl="reference")
            pos, feat = torch.empty(B, N, 3), torch.empty(B, N, 25)
        out = model(pos, feat)
        assert out.is_meta and out.shape == (B, N, 10)
