"""Exact K nearest neighbours without the full (B, N, N) distance matrix (dilation: `ops.dilation`).

Paths (all return the same neighbours up to ties, sorted by distance, the query itself included when
it is in the reference set):

- ``brute``: exact pairwise distances (`torch.cdist` without the matrix-multiply shortcut) and one
  `topk` over the whole (B, M, N) matrix. The tested reference; memory O(B·M·N).
- ``tiled``: squared distances less |q|², ``|r|² − 2 q·r``, by one `bmm` over query tiles of at
  most `tile_bytes`, the k smallest per tile row (`smallest_k`), then (`knn`) the k chosen distances
  recomputed exactly from the points; `knn_graph` skips the distances, it needs only the order.
  Memory O(B·M·K) plus one tile; CPU and CUDA.
- ``dense``: the public DGCNN and S2Contact code's way: the whole (B, M, N) matrix of
  ``|r|² − 2 q·r`` by one `bmm` and one `topk` over it (the tiled path with a single tile and
  `topk`; |q|² is constant along each row, so the order does not need it). Memory O(B·M·N): 2 GB at B = 64,
  N = 2826. The form the ``impl="reference"`` backbones use, for cost comparisons.
- ``kdtree``: SciPy's `cKDTree` per sample on CPU, samples spread over torch's threads. Fastest for 3-D positions
  on CPU (see `tests/benchmarks/test_speed_ops.py`), poor in high dimensions.
- ``auto``: ``kdtree`` for concrete CPU tensors of dimension <= 3, ``tiled`` otherwise.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Literal

import numba
import numpy as np
import torch
from scipy.spatial import cKDTree

from ._checks import is_concrete
from .gather import gather_points
from .threads import over_rows, pool

KNNMethod = Literal["auto", "brute", "tiled", "dense", "kdtree"]
KNN_METHODS: tuple[str, ...] = ("auto", "brute", "tiled", "dense", "kdtree")  # "auto" and the paths of `KNN_PATHS`
DEFAULT_TILE_BYTES = 16 * 2**20  # fastest of 1-256 MiB for B=16, N=2826 on 2 cores (10-25 % over 64 MiB)
KDTREE_MAX_DIM = 3


def _check(query: torch.Tensor, ref: torch.Tensor, k: int, method: str) -> None:
    if method not in KNN_METHODS:
        raise ValueError(f"knn method must be one of {KNN_METHODS}, got {method!r}")
    if query.dim() != 3 or ref.dim() != 3:
        raise ValueError(f"knn expects query (B, M, C) and ref (B, N, C); got query {tuple(query.shape)}, ref {tuple(ref.shape)}")
    if query.shape[0] != ref.shape[0] or query.shape[2] != ref.shape[2]:
        raise ValueError(f"knn: query {tuple(query.shape)} and ref {tuple(ref.shape)} must agree in B and C")
    if not 1 <= k <= ref.shape[1]:
        raise ValueError(f"knn: k={k} must be between 1 and the number of reference points N={ref.shape[1]}")


def _brute(query: torch.Tensor, ref: torch.Tensor, k: int) -> tuple[torch.Tensor, torch.Tensor]:
    d = torch.cdist(query, ref, compute_mode="donot_use_mm_for_euclid_dist")
    dist, idx = d.topk(k, dim=-1, largest=False, sorted=True)
    return dist.square(), idx


@numba.njit(nogil=True, cache=True, fastmath=True)
def _interleaved_minima(row, mins):
    """mins[t] = the smallest of row[t], row[t + m], row[t + 2m], ... (m = len(mins) <= len(row)):
    one vectorised pass. Interleaved rather than contiguous blocks, so that a row whose small
    entries cluster in index (a point cloud stored in spatial order) still spreads them over blocks."""
    m, N = mins.shape[0], row.shape[0]
    mins[:] = row[:m]
    c = m
    while c + m <= N:
        for t in range(m):
            mins[t] = min(mins[t], row[c + t])
        c += m
    for t in range(N - c):
        mins[t] = min(mins[t], row[c + t])


@numba.njit(nogil=True, cache=True)
def _select_smallest(key, k, out, lo, hi):
    """out[r] = the indices of the k smallest entries of key[r] (N,), smallest first, for rows
    lo..hi − 1. Ties: the lower index first (the order of a stable sort).

    The k-th smallest of the minima of m = min(N, 2k) disjoint blocks bounds the row's k-th
    smallest from above (k distinct entries are at or below it), so the pass that keeps a sorted
    buffer of k skips every entry above that bound and inserts about 1.4k candidates (54 of 2826
    at k = 40), where a plain buffer inserts about k·(1 + ln(N/k)), and every entry when they fall
    along the row. Against the plain buffer, same indices: 2.1x at GCN-Contact's K·d = 40 and 1.3x
    at k = 10 on the embedded world's inputs, 1.0-1.4x on random keys, 10-15x on rows sorted
    along the index (scratch runs, 2-core Xeon)."""
    N = key.shape[1]
    best = np.empty(k, key.dtype)
    at = np.empty(k, np.int64)
    mins = np.empty(min(N, 2 * k), key.dtype)
    for r in range(lo, hi):
        row = key[r]
        _interleaved_minima(row, mins)
        bound = np.partition(mins, k - 1)[k - 1]
        n = 0  # entries in the buffer
        for j in range(N):
            v = row[j]
            if v <= bound and (n < k or v < best[k - 1]):
                u = n if n < k else k - 1  # the free slot, or the dropped worst
                while u > 0 and best[u - 1] > v:
                    best[u] = best[u - 1]
                    at[u] = at[u - 1]
                    u -= 1
                best[u], at[u] = v, j
                n = min(n + 1, k)
        for t in range(k):
            out[r, t] = at[t]


def smallest_k(key: torch.Tensor, k: int) -> torch.Tensor:
    """Indices (..., k) of the k smallest entries along the last dimension of `key` (..., N),
    smallest first. On concrete CPU tensors a compiled selection (`_select_smallest`, rows over
    torch's threads): 1.6-2.4x faster than `topk` at the K-NN tiles of DGCNN and GCN-Contact
    (tests/benchmarks/test_speed_ops.py). Elsewhere `topk`. NaN keys are not supported."""
    if key.device.type != "cpu" or not is_concrete(key) or key.dtype not in (torch.float32, torch.float64):
        return _topk_smallest(key, k)
    rows = key.reshape(-1, key.shape[-1]).contiguous()
    out = torch.empty(rows.shape[0], k, dtype=torch.long)
    over_rows(_select_smallest, rows.shape[0], rows.detach().numpy(), k, out.numpy())
    return out.view(*key.shape[:-1], k)


def _topk_smallest(key: torch.Tensor, k: int) -> torch.Tensor:
    return key.topk(k, dim=-1, largest=False, sorted=True).indices


def _tiled(
    query: torch.Tensor, ref: torch.Tensor, k: int, tile_bytes: int, exact: bool, select: Callable[[torch.Tensor, int], torch.Tensor]
) -> tuple[torch.Tensor | None, torch.Tensor]:
    B, M, _ = query.shape
    N = ref.shape[1]
    rows = max(1, tile_bytes // (B * N * query.element_size()))
    # |r|² − 2 q·r as one bmm of [q, 1] with [−2r, |r|²]: no broadcast copy of |r|² into each tile
    ref_aug = torch.cat([ref * -2.0, ref.square().sum(-1, keepdim=True)], dim=-1).transpose(1, 2)  # (B, C+1, N)
    query_aug = torch.cat([query, query.new_ones(B, M, 1)], dim=-1)
    dist = query.new_empty(B, M, k) if exact else None
    idx = torch.empty(B, M, k, dtype=torch.long, device=query.device)
    for s in range(0, M, rows):
        key = torch.bmm(query_aug[:, s : s + rows], ref_aug)  # (B, T, N): the distance less |q|², same order
        i = select(key, k)
        if dist is not None:  # the expansion above cancels badly near 0: recompute the k chosen, re-sort
            v = (gather_points(ref, i) - query[:, s : s + rows].unsqueeze(2)).square_().sum(-1)
            v, order = v.sort(dim=-1, stable=True)
            dist[:, s : s + rows] = v
            i = i.gather(-1, order)
        idx[:, s : s + rows] = i
    return dist, idx


def _kdtree(query: torch.Tensor, ref: torch.Tensor, k: int) -> tuple[torch.Tensor, torch.Tensor]:
    """One `cKDTree` per sample. Several samples are built and queried on torch's thread count,
    one sample per thread (SciPy releases the GIL): at refinement's (128, 778) x (128, 2048) that
    is 2.2x faster on 2 cores than threading each small query (``workers=-1``). A single sample
    threads its query instead. The neighbours are the same either way."""
    q = query.detach().double().numpy()
    r = ref.detach().double().numpy()
    B, M, _ = q.shape
    dist = np.empty((B, M, k))
    idx = np.empty((B, M, k), dtype=np.int64)
    threads = torch.get_num_threads()

    def one(b: int, workers: int) -> None:
        d, i = cKDTree(r[b], balanced_tree=False, compact_nodes=False).query(q[b], k=k, workers=workers)
        dist[b], idx[b] = d.reshape(M, k), i.reshape(M, k)

    if B > 1 and threads > 1:
        list(pool(min(threads, B)).map(functools.partial(one, workers=1), range(B)))
    else:  # one sample (SciPy threads its query) or one thread
        for b in range(B):
            one(b, threads)
    return torch.from_numpy(dist).square_().to(query.dtype), torch.from_numpy(idx)


def resolve_knn_method(x: torch.Tensor, method: KNNMethod) -> str:
    """The path ``auto`` takes for `x` (B, N, C)."""
    if method != "auto":
        return method
    if x.device.type == "cpu" and x.shape[-1] <= KDTREE_MAX_DIM and is_concrete(x):
        return "kdtree"
    return "tiled"


def knn(
    query: torch.Tensor,
    ref: torch.Tensor,
    k: int,
    method: KNNMethod = "auto",
    tile_bytes: int = DEFAULT_TILE_BYTES,
) -> tuple[torch.Tensor, torch.Tensor]:
    """K nearest points of `ref` (B, N, C) for every `query` point (B, M, C).

    Returns squared distances (B, M, k) and indices into `ref` (B, M, k), nearest first. Not
    differentiable (indices are discrete); callers recompute what they need from gathered points.
    """
    return _knn(query, ref, k, method, tile_bytes, exact=True)


def knn_graph(x: torch.Tensor, k: int, method: KNNMethod = "auto", tile_bytes: int = DEFAULT_TILE_BYTES) -> torch.Tensor:
    """Indices (B, N, k) of the K-NN graph of `x` (B, N, C), self included, nearest first.

    The same neighbours as `knn(x, x, k)`; the tiled path skips recomputing exact distances that
    graph builders never read (order among near-ties may differ, as between any two paths).
    """
    return _knn(x, x, k, method, tile_bytes, exact=False)[1]


def _kdtree_path(query: torch.Tensor, ref: torch.Tensor, k: int, tile_bytes: int, exact: bool) -> tuple[torch.Tensor | None, torch.Tensor]:
    if query.device.type != "cpu" or not is_concrete(query):
        raise ValueError("knn method 'kdtree' needs concrete CPU tensors; use 'tiled'")
    return _kdtree(query, ref, k)


def _dense_path(query: torch.Tensor, ref: torch.Tensor, k: int, tile_bytes: int, exact: bool) -> tuple[torch.Tensor | None, torch.Tensor]:
    whole = query.shape[0] * query.shape[1] * ref.shape[1] * query.element_size()  # one tile, the whole matrix, and topk
    return _tiled(query, ref, k, whole, exact, _topk_smallest)


# path -> (query, ref, k, tile_bytes, exact) -> (squared distances or None where not `exact`, indices)
KNN_PATHS: dict[str, Callable[[torch.Tensor, torch.Tensor, int, int, bool], tuple[torch.Tensor | None, torch.Tensor]]] = {
    "brute": lambda query, ref, k, tile_bytes, exact: _brute(query, ref, k),
    "tiled": lambda query, ref, k, tile_bytes, exact: _tiled(query, ref, k, tile_bytes, exact, smallest_k),
    "dense": _dense_path,  # as the public code computes
    "kdtree": _kdtree_path,
}


@torch.no_grad()
def _knn(
    query: torch.Tensor, ref: torch.Tensor, k: int, method: KNNMethod, tile_bytes: int, exact: bool
) -> tuple[torch.Tensor, torch.Tensor]:
    _check(query, ref, k, method)
    dist, idx = KNN_PATHS[resolve_knn_method(query, method)](query, ref, k, tile_bytes, exact)
    return (query.new_empty(0) if dist is None else dist), idx
