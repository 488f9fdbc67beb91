"""Dilated K-NN graphs: the S2Contact paper's core idea, in its two readings.

A dilated graph gives each point K neighbours spread over a wider neighbourhood than its K nearest.
Both rules here return, for each requested dilation d, a (dense, dilated) pair of index tensors from
**one** K-NN search of `x`, so the branches of a network that share a space share its search:

- `dilated_graphs` (the paper, after DeepGCNs): the K·d nearest are found once (for the largest d)
  and every d-th is kept, so each point has exactly K neighbours over a d-times larger
  neighbourhood; the dense graph is the K nearest.
- `edge_sliced_graphs` (the public S2Contact code): the dense graph is the K nearest and the dilated
  one keeps every d-th edge of its flattened edge list (`edge_slice`), about K/d neighbours each.

`span(k, dilations)` of a rule is how many neighbours its search needs (a network's minimum N).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch

from .knn import KNNMethod, knn_graph

GraphPairs = list[tuple[torch.Tensor, torch.Tensor]]


def _check(k: int, dilations: Sequence[int]) -> None:
    if k < 1 or not dilations or min(dilations) < 1:
        raise ValueError(f"dilated graphs need k >= 1 and dilations >= 1, got k={k}, dilations={tuple(dilations)}")


def dilated_graphs(x: torch.Tensor, k: int, dilations: Sequence[int], method: KNNMethod = "auto") -> GraphPairs:
    """Per dilation d, (K nearest, every d-th of the K·d nearest) of `x` (B, N, C): (B, N, k) each.

    One K-NN over k·max(d) neighbours serves every dilation; d = 1 gives the dense graph twice.
    """
    _check(k, dilations)
    idx = knn_graph(x, k * max(dilations), method)
    return [(idx[..., :k], idx[..., ::d][..., :k]) for d in dilations]


def edge_slice(idx: torch.Tensor, d: int) -> torch.Tensor:
    """The public S2Contact code's dilation: every d-th edge of the flattened K-NN edge list.

    `idx` (B, N, K) is read as the edge list ``(b·N + i)·K + j``; edges whose position is a
    multiple of `d` are kept, which leaves each point ``ceil`` or ``floor`` of K/d neighbours.
    Points with fewer are padded with their own first kept neighbour, which leaves max
    aggregation unchanged. Returns (B, N, ceil(K/d)).
    """
    B, N, K = idx.shape
    if not 1 <= d <= K:
        raise ValueError(f"edge_slice: d={d} must be between 1 and K={K}, or some points keep no edge")
    rows = torch.arange(B * N, device=idx.device).view(B, N, 1)
    first = (-(rows * K)) % d  # first kept slot of each point's neighbour list
    slots = first + d * torch.arange(-(-K // d), device=idx.device)
    slots = torch.where(slots < K, slots, first)
    return idx.gather(-1, slots)


def edge_sliced_graphs(x: torch.Tensor, k: int, dilations: Sequence[int], method: KNNMethod = "auto") -> GraphPairs:
    """Per dilation d, (K nearest, `edge_slice` of them by d) of `x` (B, N, C); needs d <= k."""
    _check(k, dilations)
    if max(dilations) > k:
        raise ValueError(f"edge_slice dilation needs d <= k, got k={k}, d={tuple(dilations)}")
    idx = knn_graph(x, k, method)
    return [(idx, edge_slice(idx, d)) for d in dilations]


@dataclass(frozen=True)
class DilationRule:
    """A dilation rule: its graph builder and the neighbours its one search needs."""

    graphs: Callable[[torch.Tensor, int, Sequence[int], KNNMethod], GraphPairs]
    span: Callable[[int, Sequence[int]], int]


PAPER_DILATION = DilationRule(dilated_graphs, lambda k, dilations: k * max(dilations))
EDGE_SLICE_DILATION = DilationRule(edge_sliced_graphs, lambda k, dilations: k)
