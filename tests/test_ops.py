"""Correctness of the point-cloud ops in `backbones.ops` against naive references.

K-NN paths are compared with ``brute`` (itself checked against a float64 argsort); FPS, ball query,
edge slicing, interpolation and gather against plain-Python loops in `_helpers`.
"""

from __future__ import annotations

import math
import multiprocessing

import numpy as np
import pytest
import torch
from _helpers import (
    naive_ball_query,
    naive_edge_slice_sets,
    naive_fps,
    naive_knn,
    random_points,
    sq_dists,
)

from backbones.layers import Dropout
from backbones.ops import (
    ball_query,
    dilated_graphs,
    dropout,
    edge_slice,
    edge_sliced_graphs,
    farthest_point_sample,
    gather_points,
    knn,
    knn_graph,
    knn_interpolate,
    resolve_knn_method,
)
from backbones.ops.edge_mlp import gather_relu, signed_max
from backbones.ops.knn import smallest_k
from s2contact.util.runtime import torch_threads

FAST_METHODS = ("tiled", "kdtree")


def _knn(query: torch.Tensor, ref: torch.Tensor, k: int, method: str) -> tuple[torch.Tensor, torch.Tensor]:
    """knn with method names extended by ``tiled_small``: tiled with 4 KiB tiles (many tiles)."""
    if method == "tiled_small":
        return knn(query, ref, k, "tiled", tile_bytes=4096)
    return knn(query, ref, k, method)


# --------------------------------------------------------------------------------------------- knn


@pytest.mark.parametrize("C", [3, 25])
def test_brute_matches_float64_argsort(C: int) -> None:
    """The reference path itself: brute equals a float64 argsort of exact distances."""
    x = random_points(2, 300, C, seed=1, dtype=torch.float64)
    dist, idx = knn(x, x, 8, "brute")
    ref_d, ref_i = naive_knn(x, x, 8)
    np.testing.assert_array_equal(idx.numpy(), ref_i)
    np.testing.assert_allclose(dist.numpy(), ref_d, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("method", ["tiled", "tiled_small", "dense", "kdtree"])
@pytest.mark.parametrize("C", [3, 25])
@pytest.mark.parametrize("M", [300, 137])
def test_knn_methods_match_brute(method: str, C: int, M: int) -> None:
    """tiled (one or many tiles), dense and kdtree give brute's neighbours, in 3-D and 25-D, M == or != N.

    float64 inputs, so that the |r|²−2q·r form of ``tiled`` cannot reorder near-equal distances.
    """
    ref = random_points(2, 300, C, seed=2, dtype=torch.float64)
    query = ref if M == 300 else random_points(2, M, C, seed=3, dtype=torch.float64)
    k = 7
    d_b, i_b = knn(query, ref, k, "brute")
    d_m, i_m = _knn(query, ref, k, method)
    assert d_m.shape == i_m.shape == (2, M, k)
    assert i_m.dtype == torch.long and d_m.dtype == query.dtype
    torch.testing.assert_close(i_m, i_b, rtol=0, atol=0)
    torch.testing.assert_close(d_m, d_b, rtol=1e-9, atol=1e-10)


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("B", [1, 5])
def test_kdtree_threading_paths_match_brute(B: int, threads: int) -> None:
    """The K-D tree path spreads samples over torch's threads (B > 1, threads > 1), or threads one
    sample's query: every path gives brute's neighbours, and torch's thread count is left as it was."""
    ref = random_points(B, 200, 3, seed=4, dtype=torch.float64)
    query = random_points(B, 90, 3, seed=5, dtype=torch.float64)
    with torch_threads(threads):
        d_m, i_m = _knn(query, ref, 4, "kdtree")
        assert torch.get_num_threads() == threads
    d_b, i_b = knn(query, ref, 4, "brute")
    torch.testing.assert_close(i_m, i_b, rtol=0, atol=0)
    torch.testing.assert_close(d_m, d_b, rtol=1e-9, atol=1e-10)


def test_kdtree_pool_works_in_a_forked_worker() -> None:
    """The parent's thread pool has no threads in a forked child (ProcessPoolExecutor workers of
    data generation): the child must make its own instead of waiting forever on the parent's."""
    ref = random_points(4, 100, 3, seed=6)
    expected = _knn(ref, ref, 3, "kdtree")[1]  # the parent's pool exists now
    ctx = multiprocessing.get_context("fork")
    out = ctx.Queue()
    child = ctx.Process(target=_kdtree_in_child, args=(ref, out))
    child.start()
    child.join(120)
    hung = child.is_alive()
    if hung:
        child.terminate()
    assert not hung, "the K-D tree search hung in a forked child"
    np.testing.assert_array_equal(out.get(timeout=10), expected.numpy())


def _kdtree_in_child(ref: torch.Tensor, out: multiprocessing.Queue) -> None:
    torch.set_num_threads(2)
    out.put(_knn(ref, ref, 3, "kdtree")[1].numpy())


@pytest.mark.parametrize("method", ["brute", "tiled", "dense", "kdtree"])
def test_knn_float32_matches_brute_distances(method: str) -> None:
    """In float32 every path returns the k smallest distances (up to rounding), nearest first."""
    x = random_points(2, 400, 3, seed=4)
    d, i = knn(x, x, 10, method)
    ref_d, _ = naive_knn(x, x, 10)
    np.testing.assert_allclose(d.numpy(), ref_d, rtol=1e-4, atol=1e-5)
    assert bool((d[..., 1:] >= d[..., :-1] - 1e-6).all()), "distances must be sorted nearest first"


@pytest.mark.parametrize("method", ["brute", "tiled", "tiled_small", "dense", "kdtree"])
@pytest.mark.parametrize("C", [3, 25])
def test_knn_with_ties(method: str, C: int) -> None:
    """Duplicate points (exact ties): sorted distances equal brute's, and each index has its distance.

    Points are small integers, so every path computes the squared distances exactly; which of the
    tied indices is returned may differ between paths, so indices are not compared directly.
    """
    g = torch.Generator().manual_seed(5)
    base = torch.randint(0, 3, (2, 40, C), generator=g).float()
    ref = torch.cat([base, base, base[:, :20]], dim=1)  # 100 points, each of the first 20 three times
    query = torch.cat([ref[:, :30], torch.randint(0, 3, (2, 11, C), generator=g).float()], dim=1)
    k = 9
    d_b, _ = knn(query, ref, k, "brute")
    d_m, i_m = _knn(query, ref, k, method)
    torch.testing.assert_close(d_m.sort(-1).values, d_b.sort(-1).values, rtol=1e-6, atol=1e-6)
    actual = np.take_along_axis(sq_dists(query, ref), i_m.numpy(), -1)
    np.testing.assert_allclose(d_m.numpy(), actual, rtol=1e-6, atol=1e-6)
    # no neighbour returned twice for one query
    s = i_m.sort(-1).values
    assert bool((s[..., 1:] != s[..., :-1]).all())


@pytest.mark.parametrize("method", ["brute", "tiled", "dense", "kdtree", "auto"])
def test_knn_self_is_nearest(method: str) -> None:
    """knn(x, x): every point is its own nearest neighbour, at distance exactly 0 on every path
    (``tiled`` recomputes the chosen distances from the points, so no |r|²−2q·r+|q|² rounding)."""
    x = random_points(2, 250, 3, seed=6)
    d, i = knn(x, x, 4, method)
    torch.testing.assert_close(i[..., 0], torch.arange(250).expand(2, 250))
    torch.testing.assert_close(d[..., 0], torch.zeros(2, 250), rtol=0, atol=0)


@pytest.mark.parametrize("method", ["brute", "tiled", "dense", "kdtree"])
def test_knn_graph_matches_knn(method: str) -> None:
    """knn_graph(x, k) gives knn(x, x, k)'s neighbours (it only skips the exact distances)."""
    x = random_points(2, 200, 3, seed=21, dtype=torch.float64)
    torch.testing.assert_close(knn_graph(x, 7, method), knn(x, x, 7, method)[1])


@pytest.mark.parametrize(("method", "rows"), [("dense", 700), ("tiled", 599)])
def test_dense_knn_forms_the_whole_matrix(method: str, rows: int) -> None:
    """``dense`` (the public code's K-NN) computes the whole (B, M, N) matrix in one bmm; ``tiled``
    never holds more than `DEFAULT_TILE_BYTES` of it (here 599 of the 700 query rows)."""
    x = random_points(10, 700, 25, seed=22)
    shapes: list[tuple[int, ...]] = []
    real = torch.bmm

    def bmm(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        out = real(a, b)
        shapes.append(tuple(out.shape))
        return out

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(torch, "bmm", bmm)
        knn_graph(x, 5, method)
    assert max(s[1] for s in shapes) == rows and all(s[0] == 10 and s[2] == 700 for s in shapes)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize(("shape", "k"), [((3, 7, 300), 15), ((2, 50), 1), ((4, 40), 40), ((5, 130), 64)])
@pytest.mark.parametrize("threads", [1, 2])
def test_smallest_k_matches_topk(shape: tuple[int, ...], k: int, dtype: torch.dtype, threads: int) -> None:
    """The compiled selection gives `topk`'s indices, smallest first, on distinct keys: k = 1,
    k = N, k above half of N, and rows split over 1 or 2 threads."""
    key = torch.randn(shape, generator=torch.Generator().manual_seed(k), dtype=dtype)
    with torch_threads(threads):
        got = smallest_k(key, k)
    want = key.topk(k, dim=-1, largest=False, sorted=True).indices
    torch.testing.assert_close(got, want)
    assert bool((key.gather(-1, got).diff(dim=-1) >= 0).all())


def test_smallest_k_ties_take_the_lower_index_and_views_work() -> None:
    """Tied keys: the lower index first (stable). A non-contiguous view gives its own rows'
    selection, and a meta tensor takes `topk` (shapes only)."""
    key = torch.tensor([[2.0, 1.0, 1.0, 0.0, 1.0, 2.0], [5.0, 5.0, 5.0, 5.0, 5.0, 5.0]])
    assert smallest_k(key, 3).tolist() == [[3, 1, 2], [0, 1, 2]]
    base = torch.randn(6, 20, generator=torch.Generator().manual_seed(2))
    view = base.t()  # (20, 6), not contiguous
    torch.testing.assert_close(smallest_k(view, 4), view.topk(4, dim=-1, largest=False).indices)
    assert smallest_k(torch.empty(2, 9, 30, device="meta"), 5).shape == (2, 9, 5)


@pytest.mark.parametrize("order", ["decreasing", "increasing", "clustered", "few values"])
@pytest.mark.parametrize("k", [1, 7, 40, 100])
def test_smallest_k_is_the_stable_order_on_structured_rows(order: str, k: int) -> None:
    """Rows whose entries fall, rise, cluster in index (a point cloud in spatial order) or repeat
    a few values: the compiled selection's bound on the k-th smallest must never drop one of them,
    and ties go to the lower index, as a stable sort orders them."""
    g = torch.Generator().manual_seed(k)
    N = 300
    base = torch.rand(6, N, generator=g)
    key = {
        "decreasing": base.sort(dim=-1, descending=True).values,
        "increasing": base.sort(dim=-1).values,
        "clustered": (torch.arange(N) - torch.randint(0, N, (6, 1), generator=g)).abs().float() + base,
        "few values": torch.randint(0, 4, (6, N), generator=g).float(),
    }[order]
    want = key.argsort(dim=-1, stable=True)[..., :k]
    assert smallest_k(key, k).tolist() == want.tolist()


def test_resolve_auto() -> None:
    """auto takes the K-D tree for concrete CPU 3-D data, the tiled path in 25-D or on meta tensors."""
    assert resolve_knn_method(torch.rand(1, 10, 3), "auto") == "kdtree"
    assert resolve_knn_method(torch.rand(1, 10, 25), "auto") == "tiled"
    assert resolve_knn_method(torch.empty(1, 10, 3, device="meta"), "auto") == "tiled"
    assert resolve_knn_method(torch.rand(1, 10, 3), "brute") == "brute"


def test_knn_meta_tensors() -> None:
    """On meta tensors (cost counting) auto runs and gives shapes; kdtree refuses with a clear error."""
    q = torch.empty(2, 50, 3, device="meta")
    d, i = knn(q, q, 5)
    assert d.shape == i.shape == (2, 50, 5) and d.is_meta
    with pytest.raises(ValueError, match="concrete CPU"):
        knn(q, q, 5, "kdtree")


@pytest.mark.parametrize(
    ("query", "ref", "k", "method", "match"),
    [
        ((2, 10, 3), (2, 10, 3), 11, "brute", r"k=11 must be between 1 and .* N=10"),
        ((2, 10, 3), (2, 10, 3), 0, "brute", r"k=0 must be between 1"),
        ((2, 10, 3), (2, 10, 3), -1, "tiled", r"k=-1 must be between 1"),
        ((10, 3), (10, 3), 2, "brute", r"query \(B, M, C\).*got query \(10, 3\)"),
        ((2, 10, 3), (2, 10), 2, "tiled", r"ref \(2, 10\)"),
        ((2, 10, 3), (3, 10, 3), 2, "brute", r"must agree in B and C"),
        ((2, 10, 3), (2, 10, 4), 2, "kdtree", r"must agree in B and C"),
        ((2, 10, 3), (2, 10, 3), 2, "ball", r"knn method must be one of .*'ball'"),
    ],
)
def test_knn_errors(query: tuple, ref: tuple, k: int, method: str, match: str) -> None:
    """Bad k, rank, B/C mismatch and unknown method raise ValueError naming the problem."""
    with pytest.raises(ValueError, match=match):
        knn(torch.rand(*query), torch.rand(*ref), k, method)


def test_every_knn_method_but_auto_is_a_path() -> None:
    from backbones.ops.knn import KNN_METHODS, KNN_PATHS

    assert KNN_METHODS == ("auto", *KNN_PATHS)


# -------------------------------------------------------------------------------------- dilation


@pytest.mark.parametrize(("k", "dilations"), [(5, (1,)), (5, (3,)), (10, (4,)), (4, (8,)), (4, (2, 5)), (6, (5, 1, 3))])
def test_dilated_graphs_definition(k: int, dilations: tuple[int, ...]) -> None:
    """Per d: (k nearest, every d-th of the k·d nearest), each (B, N, k), from one search; d = 1 is
    the dense graph twice."""
    x = random_points(2, 200, 3, seed=7, dtype=torch.float64)
    pairs = dilated_graphs(x, k, dilations)
    assert len(pairs) == len(dilations)
    for (dense, dilated), d in zip(pairs, dilations):
        assert dense.shape == dilated.shape == (2, 200, k)
        _, ref_i = naive_knn(x, x, k * d)
        np.testing.assert_array_equal(dense.numpy(), ref_i[..., :k])
        np.testing.assert_array_equal(dilated.numpy(), ref_i[..., ::d])
        if d == 1:
            torch.testing.assert_close(dilated, dense)


def test_dilated_graphs_errors() -> None:
    """d < 1 is rejected; k·d > N is rejected by knn's own range check."""
    x = torch.rand(1, 20, 3)
    with pytest.raises(ValueError, match="dilations >= 1"):
        dilated_graphs(x, 3, (0,))
    with pytest.raises(ValueError, match="k=21"):
        dilated_graphs(x, 7, (3,))


def test_edge_sliced_graphs_definition() -> None:
    """Per d: (k nearest, edge_slice(k nearest, d)); d > k is rejected."""
    x = random_points(2, 50, 3, seed=8, dtype=torch.float64)
    (dense, sliced2), (_, sliced5) = edge_sliced_graphs(x, 6, (2, 5))
    np.testing.assert_array_equal(dense.numpy(), naive_knn(x, x, 6)[1])
    torch.testing.assert_close(sliced2, edge_slice(dense, 2))
    torch.testing.assert_close(sliced5, edge_slice(dense, 5))
    with pytest.raises(ValueError, match="needs d <= k"):
        edge_sliced_graphs(x, 4, (5,))


@pytest.mark.parametrize(("B", "N", "K", "d"), [(2, 7, 10, 4), (1, 5, 9, 2), (3, 4, 6, 6), (2, 3, 5, 1), (2, 6, 7, 3)])
def test_edge_slice_definition(B: int, N: int, K: int, d: int) -> None:
    """edge_slice keeps exactly the flat edges (b·N+i)·K+j divisible by d, padded with kept entries.

    Row values are distinct, so each value identifies its slot and set equality means slot equality.
    """
    g = torch.Generator().manual_seed(B * 100 + K * 10 + d)
    idx = torch.stack([torch.randperm(1000, generator=g)[:K] for _ in range(B * N)]).view(B, N, K)
    out = edge_slice(idx, d)
    assert out.shape == (B, N, math.ceil(K / d))
    expected = naive_edge_slice_sets(idx, d)
    for b in range(B):
        for i in range(N):
            assert set(out[b, i].tolist()) == expected[b][i], (b, i)
            assert len(expected[b][i]) >= 1
    if d == 1:
        torch.testing.assert_close(out, idx)


def test_edge_slice_d_larger_than_k() -> None:
    """d > K would leave points without edges: ValueError."""
    with pytest.raises(ValueError, match=r"d=6 must be between 1 and K=5"):
        edge_slice(torch.zeros(1, 4, 5, dtype=torch.long), 6)
    with pytest.raises(ValueError, match=r"d=0"):
        edge_slice(torch.zeros(1, 4, 5, dtype=torch.long), 0)


# -------------------------------------------------------------------------------------- sampling


@pytest.mark.parametrize("use_start", [True, False])
def test_fps_matches_naive(use_start: bool) -> None:
    """FPS equals a per-sample Python loop; starts at `start` (index 0 when None); no duplicates."""
    pos = random_points(3, 120, 3, seed=8, dtype=torch.float64)
    start = torch.tensor([5, 0, 119]) if use_start else None
    idx = farthest_point_sample(pos, 30, start)
    first = start.tolist() if use_start else [0, 0, 0]
    assert idx.shape == (3, 30) and idx.dtype == torch.long
    np.testing.assert_array_equal(idx.numpy(), naive_fps(pos, 30, first))
    assert idx[:, 0].tolist() == first
    for row in idx:
        assert len(set(row.tolist())) == 30


def test_fps_float32_full_permutation() -> None:
    """m = N picks every point exactly once (float32 path)."""
    pos = random_points(2, 64, 3, seed=9)
    idx = farthest_point_sample(pos, 64)
    for row in idx:
        assert sorted(row.tolist()) == list(range(64))


def test_fps_errors() -> None:
    """m > N and m < 1 raise ValueError."""
    pos = torch.rand(1, 10, 3)
    with pytest.raises(ValueError, match=r"m=11 must be between 1 and N=10"):
        farthest_point_sample(pos, 11)
    with pytest.raises(ValueError, match=r"m=0"):
        farthest_point_sample(pos, 0)


@pytest.mark.parametrize("tile_bytes", [None, 4096])
@pytest.mark.parametrize(("radius", "nsample"), [(0.15, 8), (0.3, 16), (0.08, 64)])
def test_ball_query_matches_naive(tile_bytes: int | None, radius: float, nsample: int) -> None:
    """First `nsample` in index order within `radius`, padded with the first entry; tiling agnostic."""
    pos = random_points(2, 300, 3, seed=10, dtype=torch.float64)
    centres = pos[:, ::7]
    kw = {} if tile_bytes is None else {"tile_bytes": tile_bytes}
    out = ball_query(pos, centres, radius, nsample, **kw)
    assert out.shape == (2, centres.shape[1], nsample) and out.dtype == torch.long
    expected = naive_ball_query(pos, centres, radius, nsample)
    np.testing.assert_array_equal(out.numpy(), expected)
    d2 = np.take_along_axis(sq_dists(centres, pos), out.numpy(), -1)
    assert (d2 <= radius * radius).all()
    # the test must exercise both full and padded lists
    counts = (sq_dists(centres, pos) <= radius * radius).sum(-1)
    if nsample == 8:
        assert (counts > nsample).any() and (counts < nsample).any()


def test_ball_query_pads_with_first_and_handles_nsample_above_n() -> None:
    """A lone point pads with itself; nsample > N pads to nsample with the first entry."""
    pos = torch.tensor([[[0.0, 0, 0], [0.05, 0, 0], [5.0, 0, 0]]])
    centres = torch.tensor([[[0.0, 0, 0], [5.0, 0, 0]]])
    out = ball_query(pos, centres, 0.1, 5)
    assert out.tolist() == [[[0, 1, 0, 0, 0], [2, 2, 2, 2, 2]]]


def test_ball_query_empty_ball_raises() -> None:
    """A centre with no point within radius raises ValueError."""
    pos = torch.rand(1, 50, 3)
    centres = torch.tensor([[[0.5, 0.5, 0.5], [10.0, 10.0, 10.0]]])
    with pytest.raises(ValueError, match="no point of pos within radius"):
        ball_query(pos, centres, 0.2, 8)


# --------------------------------------------------------------------------------- interpolation


def test_knn_interpolate_k1_is_nearest() -> None:
    """With k = 1 each target takes the features of its nearest source point."""
    src = random_points(2, 80, 3, seed=11, dtype=torch.float64)
    tgt = random_points(2, 150, 3, seed=12, dtype=torch.float64)
    x = torch.randn(2, 80, 6, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    out = knn_interpolate(x, src, tgt, k=1)
    nearest = torch.from_numpy(sq_dists(tgt, src).argmin(-1))
    torch.testing.assert_close(out, torch.stack([x[b, nearest[b]] for b in range(2)]))


def test_knn_interpolate_matches_inverse_distance_formula() -> None:
    """k = 3: sum_j w_j x_j / sum_j w_j with w_j = 1 / squared distance to the 3 nearest sources."""
    src = random_points(2, 60, 3, seed=13, dtype=torch.float64)
    tgt = random_points(2, 90, 3, seed=14, dtype=torch.float64)
    x = torch.randn(2, 60, 5, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    d2, nn_idx = naive_knn(tgt, src, 3)
    w = 1.0 / d2
    ref = np.stack([(x[b].numpy()[nn_idx[b]] * w[b][..., None]).sum(1) / w[b].sum(-1, keepdims=True) for b in range(2)])
    np.testing.assert_allclose(knn_interpolate(x, src, tgt, k=3).numpy(), ref, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize(
    "method",
    ["auto", "brute", "tiled"],
)
def test_knn_interpolate_at_source_points(method: str) -> None:
    """Targets on source points reproduce the source features (the 1/1e-16 weight dominates)."""
    src = random_points(2, 100, 3, seed=15)
    x = torch.randn(2, 100, 4, generator=torch.Generator().manual_seed(2))
    perm = torch.randperm(100, generator=torch.Generator().manual_seed(3))[:40]
    out = knn_interpolate(x, src, src[:, perm], k=3, method=method)
    torch.testing.assert_close(out, x[:, perm], rtol=1e-4, atol=1e-4)


def test_knn_interpolate_constant_and_k_clamped() -> None:
    """Weights sum to one (a constant stays constant), also when k exceeds the number of sources."""
    src = random_points(2, 30, 3, seed=16)
    tgt = random_points(2, 70, 3, seed=17)
    x = torch.full((2, 30, 3), 2.5)
    torch.testing.assert_close(knn_interpolate(x, src, tgt, k=3), torch.full((2, 70, 3), 2.5))
    few = knn_interpolate(x[:, :2], src[:, :2], tgt, k=3)  # only 2 sources: k clamped to 2
    torch.testing.assert_close(few, torch.full((2, 70, 3), 2.5))


# -------------------------------------------------------------------------------------- gather


@pytest.mark.parametrize("idx_shape", [(2, 17), (2, 17, 5), (2, 4, 3, 2)])
def test_gather_points_matches_indexing(idx_shape: tuple[int, ...]) -> None:
    """gather_points(x, idx)[b] == x[b, idx[b]] for index tensors of any trailing shape."""
    g = torch.Generator().manual_seed(18)
    x = torch.randn(2, 30, 6, generator=g)
    idx = torch.randint(0, 30, idx_shape, generator=g)
    out = gather_points(x, idx)
    assert out.shape == (*idx_shape, 6)
    torch.testing.assert_close(out, torch.stack([x[b][idx[b]] for b in range(2)]), rtol=0, atol=0)


def test_gather_points_backward() -> None:
    """The gather's gradient accumulates once per use of each source row (index_add semantics)."""
    x = torch.randn(1, 5, 2, requires_grad=True)
    idx = torch.tensor([[0, 0, 3, 4, 0]])
    gather_points(x, idx).sum().backward()
    assert x.grad is not None
    torch.testing.assert_close(x.grad[0, :, 0], torch.tensor([3.0, 0.0, 0.0, 1.0, 1.0]))


# ----------------------------------------------------------------------------------------- dropout


@pytest.mark.parametrize("p", [0.5, 0.2, 0.9])
def test_dropout_keeps_the_right_share_scaled(p: float) -> None:
    """Kept entries are x / (1 − p), the others 0, and the kept share is 1 − p within 5 binomial
    standard deviations over 200,000 entries."""
    x = torch.rand(500, 400) + 0.5  # never 0, so a zero output means dropped
    torch.manual_seed(0)
    y = dropout(x, p, True)
    kept = y != 0
    n = x.numel()
    assert abs(float(kept.float().mean()) - (1 - p)) < 5 * math.sqrt(p * (1 - p) / n)
    torch.testing.assert_close(y[kept], x[kept] / (1 - p))


def test_dropout_is_seeded_by_torch_and_independent_of_threads() -> None:
    """The same torch seed gives the same mask at 1 and 2 threads; another seed another mask;
    consecutive calls differ."""
    x = torch.rand(300, 64) + 0.5
    outs = []
    for threads, seed in ((1, 7), (2, 7), (2, 8)):
        with torch_threads(threads):
            torch.manual_seed(seed)
            outs.append((dropout(x, 0.5, True), dropout(x, 0.5, True)))
    torch.testing.assert_close(outs[0][0], outs[1][0], rtol=0, atol=0)
    assert not torch.equal(outs[0][0], outs[2][0]) and not torch.equal(outs[0][0], outs[0][1])


def test_dropout_backward_uses_the_forward_mask() -> None:
    """The gradient is the forward's mask times 1 / (1 − p) (gradcheck in float64), for a
    (B, N, C) input."""
    x = (torch.rand(2, 30, 8, dtype=torch.float64) + 0.5).requires_grad_()
    torch.manual_seed(1)
    y = dropout(x, 0.25, True)
    (grad,) = torch.autograd.grad(y, x, torch.ones_like(y))
    torch.testing.assert_close(grad, (y != 0).double() / 0.75)

    def fixed_seed(t: torch.Tensor) -> torch.Tensor:
        torch.manual_seed(2)
        return dropout(t, 0.25, True)

    assert torch.autograd.gradcheck(fixed_seed, (x,))


def test_dropout_identity_fallback_and_errors() -> None:
    """Identity outside training and at p = 0; meta tensors take F.dropout (shapes); p outside
    [0, 1) is refused; the module form follows train/eval."""
    x = torch.rand(10, 4)
    assert dropout(x, 0.5, False) is x and dropout(x, 0.0, True) is x
    assert dropout(torch.empty(3, 5, device="meta"), 0.5, True).shape == (3, 5)
    with pytest.raises(ValueError, match=r"dropout probability must be in \[0, 1\), got 1.0"):
        dropout(x, 1.0, True)
    module = Dropout(0.5)
    assert bool((module(x) == 0).any()) and module.eval()(x) is x


# ------------------------------------------------------------------------ compiled inference passes


@pytest.mark.parametrize("threads", [1, 2])
def test_gather_relu_matches_torch(threads: int) -> None:
    """relu(a_i + c_idx) by the compiled pass equals gather + add + ReLU exactly, for M != N."""
    g = torch.Generator().manual_seed(3)
    a, c = torch.randn(3, 7, 5, generator=g), torch.randn(3, 11, 5, generator=g)
    idx = torch.randint(11, (3, 7, 4), generator=g)
    with torch_threads(threads):
        got = gather_relu(a, c, idx)
    torch.testing.assert_close(got, torch.relu(gather_points(c, idx) + a.unsqueeze(2)), rtol=0, atol=0)


@pytest.mark.parametrize(("shape", "dim"), [((2, 9, 6, 5), 2), ((3, 40, 7), 1), ((4, 6), 0)])
def test_signed_max_is_max_or_min_per_channel(shape: tuple[int, ...], dim: int) -> None:
    """The max over `dim` on channels flagged up and the min elsewhere, in any position of `dim`
    but the channel one; with autograd on it is the torch form (gradients flow)."""
    x = torch.randn(shape, generator=torch.Generator().manual_seed(len(shape)))
    up = torch.arange(shape[-1]) % 3 != 1
    want = torch.where(up, x.amax(dim), x.amin(dim))
    torch.testing.assert_close(signed_max(x, up, dim), want, rtol=0, atol=0)
    xg = x.clone().requires_grad_()
    signed_max(xg, up, dim).sum().backward()
    assert xg.grad is not None and float(xg.grad.abs().sum()) > 0
