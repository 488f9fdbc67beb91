"""Farthest-point sampling and ball query for PointNet++ set abstraction (CPU and CUDA)."""

from __future__ import annotations

import torch

from ._checks import is_concrete
from .knn import DEFAULT_TILE_BYTES, smallest_k
from .threads import pool


@torch.no_grad()
def farthest_point_sample(pos: torch.Tensor, m: int, start: torch.Tensor | None = None) -> torch.Tensor:
    """Indices (B, m) of `m` points of `pos` (B, N, 3) chosen by iterative farthest-point sampling.

    Sample 0 is `start` (B,) (index 0 when None); each next sample maximises the squared distance to
    those already chosen, ties going to the lowest index, as in PointNet++ and torch_cluster.
    Batched over B in torch, coordinates as (B, 3, N) planes so each step is a few contiguous (B, N)
    passes, 90x faster than reducing over a trailing dimension of 3 (`tests/benchmarks`). On CPU
    the batch is split over torch's threads, each chunk's loop on one intra-op thread: the m steps
    are thousands of small ops, and a team of threads meeting at every op was 3.5-5.6x slower on 2
    shared cores (B = 8 and 64, N = 2826, m = 566).
    """
    B, N, _ = pos.shape
    if not 1 <= m <= N:
        raise ValueError(f"farthest_point_sample: m={m} must be between 1 and N={N}")
    far = torch.zeros(B, dtype=torch.long, device=pos.device) if start is None else start.long()
    threads = min(torch.get_num_threads(), B)
    if pos.device.type != "cpu" or threads == 1 or not is_concrete(pos):
        return _fps(pos, m, far)
    chunks = torch.arange(B).tensor_split(threads)
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        parts = list(pool(threads).map(lambda c: _fps(pos[c], m, far[c]), chunks))
    finally:
        torch.set_num_threads(before)
    return torch.cat(parts)


def _fps(pos: torch.Tensor, m: int, far: torch.Tensor) -> torch.Tensor:
    B, N, _ = pos.shape
    planes = pos.transpose(1, 2).contiguous()  # (B, 3, N)
    far = far.view(B, 1, 1)
    idx = torch.empty(B, m, dtype=torch.long, device=pos.device)
    dist = torch.full((B, N), float("inf"), dtype=pos.dtype, device=pos.device)
    for s in range(m):
        idx[:, s] = far.view(B)
        centre = planes.gather(2, far.expand(B, 3, 1))  # (B, 3, 1)
        torch.minimum(dist, (planes - centre).square_().sum(1), out=dist)
        far = dist.argmax(-1).view(B, 1, 1)
    return idx


@torch.no_grad()
def ball_query(
    pos: torch.Tensor,
    centres: torch.Tensor,
    radius: float,
    nsample: int,
    tile_bytes: int = DEFAULT_TILE_BYTES,
) -> torch.Tensor:
    """Up to `nsample` points of `pos` (B, N, 3) within `radius` of each centre (B, M, 3).

    The first `nsample` in index order are taken (the PointNet++ and torch_cluster CUDA rule) and
    short lists are padded with their first entry, so max aggregation sees the same set. Centres
    must have a point within `radius` (a centre taken from `pos`, as FPS gives, always does).
    Tiled over centres like `knn`. Returns indices (B, M, nsample).
    """
    B, N, _ = pos.shape
    M = centres.shape[1]
    take = min(nsample, N)
    rows = max(1, tile_bytes // (B * N * pos.element_size()))
    order = torch.arange(N, device=pos.device, dtype=pos.dtype)
    far = torch.tensor(float(N), device=pos.device, dtype=pos.dtype)
    pos_sq = pos.square().sum(-1).unsqueeze(1)
    pos_t = pos.transpose(1, 2)
    out = torch.empty(B, M, take, dtype=torch.long, device=pos.device)
    r2 = radius * radius
    for s in range(0, M, rows):
        c = centres[:, s : s + rows]
        d2 = torch.baddbmm(pos_sq, c, pos_t, alpha=-2.0).add_(c.square().sum(-1, keepdim=True))
        key = torch.where(d2 <= r2, order, far)  # index if inside the ball, N otherwise
        first = key.gather(-1, smallest_k(key, take))
        out[:, s : s + rows] = torch.where(first < N, first, first[..., :1]).long()
    if is_concrete(out) and bool((out[..., 0] >= N).any()):
        raise ValueError(f"ball_query: some centres have no point of pos within radius {radius}")
    if take < nsample:
        out = torch.cat([out, out[..., :1].expand(B, M, nsample - take)], dim=-1)
    return out
