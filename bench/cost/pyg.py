"""``python -m bench.cost.pyg``: DGCNN and GCN-Contact written with PyG's layers against this project's forms.

The PyG form of a model (`pyg_form`) is the model's own network with every EdgeConv run by
``torch_geometric.nn.EdgeConv(Seq(Linear, ReLU, BatchNorm1d), aggr="max")`` on an edge index of
B·N·K edges and every per-point MLP and the head as plain ``Seq(Linear, ReLU, BatchNorm1d)`` on
(B·N, C) rows, as the public S2Contact code builds them. It is a copy with the same weights, so
outputs and gradients can be compared. The K-NN graphs are this project's (`backbones.ops.knn_graph`,
converted to an edge index): torch_cluster, which PyG's `knn_graph` needs, is not used. Eval forwards
and training steps of the PyG form, the ``impl="reference"`` form and the default form alternate
`--repeats` times in one process (`bench.cost.speedup`'s timers); prints medians and ratios and writes
``pyg_b<B>.csv`` under ``--out``. Needs the optional extra: ``pip install -e '.[pyg]'``.
"""

from __future__ import annotations

import argparse
import copy
import logging
import statistics
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pandas as pd
import torch
from torch import nn

from backbones import ContactModel, build_contact_model, get_backbone_spec
from backbones.layers import MLP, EdgeConv, LinearBlock
from bench.core.cli import backbone_names, shared_parser
from bench.core.machine import process_line
from bench.cost.counting import Workload
from bench.cost.speedup import forward, max_relative_gap, seconds, train_step
from s2contact.util.cli import parse_with_plugins, positive_int, refuses, writable_dir
from s2contact.util.io import write_text_atomic
from s2contact.util.runtime import tune_allocator

FORMS = ("pyg", "reference", "default")
KNN_NOTE = "K-NN: backbones.ops.knn_graph converted to an edge index (torch_cluster not used)"

log = logging.getLogger(__name__)


def plain_seq(blocks: Sequence[LinearBlock]) -> nn.Sequential:
    """``Seq(Linear, ReLU, BatchNorm1d)`` per block, sharing the blocks' modules: the public code's MLP."""
    layers: list[nn.Module] = []
    for block in blocks:
        layers += [block.linear, *([nn.ReLU()] if block.act else []), *([block.bn] if block.bn is not None else [])]
    return nn.Sequential(*layers)


class Rows(nn.Module):
    """A per-point module applied as PyG applies it: (..., C) flattened to (B·N, C) rows and back."""

    def __init__(self, seq: nn.Module):
        super().__init__()
        self.seq = seq

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.seq(x.reshape(-1, x.shape[-1])).view(*x.shape[:-1], -1)


def edge_index(idx: torch.Tensor) -> torch.Tensor:
    """(B, N, K) neighbour indices -> PyG's (2, B·N·K) edge index: sources j (row 0) into the
    flattened batch, targets i (row 1), the flow of ``knn_graph(..., loop=True)``."""
    B, N, K = idx.shape
    offset = torch.arange(B, device=idx.device).view(B, 1, 1) * N
    source = (idx + offset).reshape(-1)
    target = torch.arange(B * N, device=idx.device).repeat_interleave(K)
    return torch.stack([source, target])


class PyGEdgeConv(nn.Module):
    """`EdgeConv`'s interface, x (B, N, C) and idx (B, N, K) -> (B, N, C'), computed by PyG's
    EdgeConv on the (E, 2C) messages ``[x_i, x_j − x_i]`` with max aggregation (scatter)."""

    def __init__(self, conv: EdgeConv):
        super().__init__()
        from torch_geometric.nn import EdgeConv as PyGConv

        seq = plain_seq([conv.first, *conv.rest])
        weights = copy.deepcopy(seq.state_dict())
        self.conv = PyGConv(seq, aggr="max")
        seq.load_state_dict(weights)  # PyG's constructor re-initialises its nn

    def forward(self, x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
        B, N, C = x.shape
        return self.conv(x.reshape(B * N, C), edge_index(idx)).view(B, N, -1)


def _swap(module: nn.Module) -> None:
    """Replace, below `module`, each EdgeConv by its PyG form and each MLP by plain rows."""
    for name, child in module.named_children():
        if isinstance(child, EdgeConv):
            setattr(module, name, PyGEdgeConv(child))
        elif isinstance(child, MLP):
            setattr(module, name, Rows(plain_seq(list(child))))
        else:
            _swap(child)


def pyg_form(model: ContactModel) -> ContactModel:
    """A copy of `model` (same weights and BatchNorm statistics) written with PyG's layers; its
    K-NN graphs and network topology are the model's own."""
    form = copy.deepcopy(model)
    _swap(form.backbone)
    form.head = Rows(nn.Sequential(*(plain_seq([m]) if isinstance(m, LinearBlock) else m for m in form.head.layers)))  # type: ignore[assignment]
    return form


def compare(name: str, work: Workload, repeats: int) -> list[dict[str, Any]]:
    """The three forms of `name` on the same weights: output and gradient gaps to the default
    form, then interleaved median timings. One row per form."""
    torch.manual_seed(0)
    models = {"default": build_contact_model(name)}
    models["reference"] = build_contact_model(name, impl="reference")
    models["reference"].load_state_dict(models["default"].state_dict())
    models["pyg"] = pyg_form(models["default"])
    pos, feat = work.inputs()
    outs = {f: forward(m, pos, feat) for f, m in models.items()}
    for m in models.values():
        train_step(m, pos, feat)
    grads = {f: [p.grad for p in m.parameters()] for f, m in models.items()}
    times: dict[str, dict[str, list[float]]] = {f: {"forward": [], "train": []} for f in FORMS}
    for _ in range(repeats):
        for f in FORMS:
            times[f]["forward"].append(seconds(forward, models[f], pos, feat)[0])
            times[f]["train"].append(seconds(train_step, models[f], pos, feat)[0])
    median = {f: {s: statistics.median(v) for s, v in t.items()} for f, t in times.items()}
    return [
        {
            "model": name,
            "form": f,
            "batch": work.batch,
            "inputs": work.source,
            "forward_gap": max_relative_gap([outs[f]], [outs["default"]]),
            "grad_gap": max_relative_gap(grads[f], grads["default"]),
            "forward_ms": median[f]["forward"] * 1e3,
            "train_ms": median[f]["train"] * 1e3,
            "pyg_over_forward": median["pyg"]["forward"] / median[f]["forward"],
            "pyg_over_train": median["pyg"]["train"] / median[f]["train"],
        }
        for f in FORMS
    ]


@refuses
def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m bench.cost.pyg",
        description=__doc__.splitlines()[0],
        parents=[shared_parser("out", backbones={"default": "dgcnn,gcn_contact", "help": "comma-separated backbones with an impl field"})],
    )
    Workload.add_arguments(p, batch=8)
    p.add_argument("--repeats", type=positive_int, default=3, help="interleaved timed runs per form")
    args = parse_with_plugins(p, argv)
    try:
        names = backbone_names(args.backbones)
    except ValueError as err:
        p.error(str(err))
    for name in names:
        if "impl" not in get_backbone_spec(name).config_keys():
            p.error(f"{name} has no EdgeConv reference form; PyG forms exist for backbones with an impl field")
    try:
        writable_dir(args.out)
    except ValueError as err:
        p.error(str(err))
    try:
        import torch_geometric
    except ImportError:
        p.error("torch_geometric is not installed: pip install -e '.[pyg]'")
    allocator = tune_allocator()
    work = Workload.from_args(p, args)
    print(
        f"# {process_line(allocator)}, batch {work.batch}, "
        f"N = {work.points} ({work.source} inputs), torch_geometric {torch_geometric.__version__}; {KNN_NOTE}"
    )
    df = pd.DataFrame([row for n in names for row in compare(n, work, args.repeats)])
    print(df.to_string(index=False, float_format=lambda v: f"{v:.3g}"))
    log.info("wrote %s", write_text_atomic(Path(args.out) / f"pyg_b{work.batch}.csv", df.to_csv(index=False)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
