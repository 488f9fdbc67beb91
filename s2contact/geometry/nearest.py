"""Exact nearest neighbours between point sets that move a little from one call to the next.

Refinement asks, every iteration, for the nearest object point of each hand vertex and the nearest
hand vertex of each object point, for (B·R) rows. `NearestSearch` partitions each set once, at its
first positions, into a balanced binary tree of median splits (`leaf` points per leaf); every call
refits the tree's boxes to the current positions and, per leaf of query points, walks the reference
tree pruning boxes farther than the previous call's answers (a bound: the previous nearest point,
where it is now). Pruning only skips boxes that provably hold no point as near as the bound, so the
answer is the exact nearest point whatever the sets did between calls: the argmin of squared
distances computed in float64, as SciPy's cKDTree computes them; among exactly equal distances the
lowest index wins. Refinement's restarts of one sample share one partition (`share`): they differ by
a small rigid motion, so it serves them all. Points that coincide (object points drawn with
replacement) enter the trees once, as their first occurrence: a repeated query takes its first
occurrence's answer, and a repeated reference point could only tie with it and lose on its index.
The kernels are compiled with numba (cached on disk);
`over_rows` spreads rows over torch's thread count (the kernels release the GIL), and
`serial_torch` keeps that count for them while torch's own ops run on one thread.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator

import numba
import numpy as np
import torch

from backbones.ops.threads import over_rows as threads_over_rows

_ROW_THREADS: int | None = None  # inside `serial_torch`: the thread count the compiled kernels keep


@contextlib.contextmanager
def serial_torch() -> Iterator[None]:
    """Inside, torch's own ops run on one thread while the compiled row kernels (`over_rows`) keep
    torch's thread count. Refinement's torch ops are small (LBS over (B·R, 16, 3, 3), Adam): a
    second OpenMP thread gains them little, and its spinning between regions takes a core from the
    row kernels' threads (measured on a loaded 2-core machine: 2.3x slower refinement)."""
    global _ROW_THREADS
    threads, before = torch.get_num_threads(), _ROW_THREADS
    _ROW_THREADS = threads if before is None else before
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)
        _ROW_THREADS = before


def over_rows(kernel: Callable[..., None], rows: int, *args: object) -> None:
    """`backbones.ops.threads.over_rows` over torch's thread count, or inside `serial_torch` the count
    it kept."""
    threads_over_rows(kernel, rows, *args, threads=_ROW_THREADS)


@numba.njit(cache=True)
def _partition(points: np.ndarray, keep: np.ndarray, depth: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Median splits of the points `keep` (indices into `points` (N, 3)) along each node's widest
    axis, `depth` levels deep.

    Returns the permutation of `keep` (len(keep),) that puts each node's points together, node i's
    range [start[i], end[i]) in it (heap order: root 1, children 2i and 2i + 1; leaves are nodes
    2^depth .. 2^(depth+1) − 1, some empty where `keep` is short).
    """
    n = keep.shape[0]
    perm = keep.copy()
    start = np.zeros(1 << (depth + 1), np.int64)
    end = np.zeros(1 << (depth + 1), np.int64)
    end[1] = n
    for node in range(1, 1 << depth):
        s, e = start[node], end[node]
        axis, width = 0, -1.0
        for d in range(3):
            lo, hi = np.inf, -np.inf
            for i in range(s, e):
                lo, hi = min(lo, points[perm[i], d]), max(hi, points[perm[i], d])
            if hi - lo > width:
                axis, width = d, hi - lo
        values = np.empty(e - s)
        for i in range(s, e):
            values[i - s] = points[perm[i], axis]
        perm[s:e] = perm[s:e][np.argsort(values, kind="mergesort")]
        mid = (s + e) // 2
        start[2 * node], end[2 * node], start[2 * node + 1], end[2 * node + 1] = s, mid, mid, e
    return perm, start, end


@numba.njit(nogil=True, cache=True)
def _partition_rows(points, rep, counts, depths, perm, start, end, lo, hi) -> None:
    """`_partition` of rows lo..hi − 1 of `points` (B, N, 3), each over its first occurrences
    (where `rep` (B, N) points at itself), into `perm`, `start`, `end`."""
    for b in range(lo, hi):
        keep = np.empty(counts[b], np.int64)
        n = 0
        for i in range(rep.shape[1]):
            if rep[b, i] == i:
                keep[n] = i
                n += 1
        nodes = 2 << depths[b]
        perm[b, : counts[b]], start[b, :nodes], end[b, :nodes] = _partition(points[b], keep, depths[b])


def first_occurrences(points: np.ndarray) -> np.ndarray:
    """(B, N) index of the first point of each row of `points` (B, N, 3) with the same coordinates
    (equal bits): a point's own index unless an earlier one coincides with it."""
    rep = np.empty(points.shape[:2], np.int64)
    for b, row in enumerate(points):
        keys = np.ascontiguousarray(row).view(np.dtype((np.void, row.dtype.itemsize * 3)))[:, 0]
        _, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
        rep[b] = first[inverse.reshape(-1)]
    return rep


def _partitions(points: np.ndarray, leaf: int, rep: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, np.ndarray]:
    """`_partition` of every row of `points` (B, N, 3) over its first occurrences (`rep`, see
    `first_occurrences`), each row as deep as its count needs for leaves of `leaf` points: a
    tree (perm, start, end, depths (B,), rep), its arrays sized for the deepest row."""
    B, n, _ = points.shape
    counts = (rep == np.arange(n)).sum(1)
    depths = np.zeros(B, np.int64)
    for b, count in enumerate(counts):
        while -(-int(count) // (1 << int(depths[b]))) > leaf:
            depths[b] += 1
    nodes = 2 << int(depths.max())
    perm = np.full((B, n), -1, np.int64)  # past a row's count: unused
    start, end = np.zeros((B, nodes), np.int64), np.zeros((B, nodes), np.int64)
    over_rows(_partition_rows, B, points, rep, counts, depths, perm, start, end)
    return perm, start, end, depths, rep


@numba.njit(nogil=True, cache=True)
def _coincide(points, rep, share, bad, lo, hi) -> None:
    """bad[b] = 1 where a point of row b no longer has the coordinates of its first occurrence
    (`rep` of partition b // `share`)."""
    for b in range(lo, hi):
        r = rep[b // share]
        for i in range(points.shape[1]):
            j = r[i]
            if j != i and (points[b, i, 0] != points[b, j, 0] or points[b, i, 1] != points[b, j, 1] or points[b, i, 2] != points[b, j, 2]):
                bad[b] = 1
                break


@numba.njit(nogil=True, cache=True)
def _refit(points, perm, start, end, depth, ordered, lo, hi) -> None:
    """Points (N, 3) in tree order into `ordered` (float64) and every node's box into `lo`, `hi`
    (nodes, 3): the leaves' from their points, the others' from their children."""
    for i in range(end[1]):
        for d in range(3):
            ordered[i, d] = points[perm[i], d]
    first = 1 << depth
    for node in range(first, 2 * first):
        for d in range(3):
            low, high = np.inf, -np.inf
            for i in range(start[node], end[node]):
                low, high = min(low, ordered[i, d]), max(high, ordered[i, d])
            lo[node, d], hi[node, d] = low, high
    for node in range(first - 1, 0, -1):
        for d in range(3):
            lo[node, d], hi[node, d] = min(lo[2 * node, d], lo[2 * node + 1, d]), max(hi[2 * node, d], hi[2 * node + 1, d])


@numba.njit(inline="always")
def _gap(ax, ay, az, bx, by, bz, lo, hi, node) -> float:
    """Squared distance between box (a, b) and node's box (a lower bound of every pair of points in
    them; float subtraction and addition are monotonic, so it stays one for the computed distances)."""
    gx = max(lo[node, 0] - bx, 0.0, ax - hi[node, 0])
    gy = max(lo[node, 1] - by, 0.0, ay - hi[node, 1])
    gz = max(lo[node, 2] - bz, 0.0, az - hi[node, 2])
    return gx * gx + gy * gy + gz * gz


@numba.njit(inline="always")
def _span(ax, ay, az, bx, by, bz, lo, hi, node) -> float:
    """Squared largest distance between box (a, b) and node's box (an upper bound of every pair)."""
    sx = max(bx - lo[node, 0], hi[node, 0] - ax)
    sy = max(by - lo[node, 1], hi[node, 1] - ay)
    sz = max(bz - lo[node, 2], hi[node, 2] - az)
    return sx * sx + sy * sy + sz * sz


@numba.njit(nogil=True, cache=True)
def _nearest(query, q_tree, ref, r_tree, share, previous, out, lo, hi) -> None:
    """out[b, m] = index of the nearest `ref[b]` point of `query[b, m]` for rows lo..hi − 1 (see the
    module docstring); row b uses partition b // `share` of each tree; `previous` (B, M) are earlier
    answers used as bounds, or all −1 for none. The trees hold first occurrences only: a query
    takes its first occurrence's answer, and a reference point's first occurrence is the lowest
    index at its distance."""
    q_perms, q_starts, q_ends, q_depths, q_reps = q_tree
    r_perms, r_starts, r_ends, r_depths, _ = r_tree
    warm = previous[0, 0] >= 0
    M, N = query.shape[1], ref.shape[1]
    q_nodes, r_nodes = q_starts.shape[1], r_starts.shape[1]
    qs, q_lo, q_hi = np.empty((M, 3)), np.empty((q_nodes, 3)), np.empty((q_nodes, 3))
    rs, r_lo, r_hi = np.empty((N, 3)), np.empty((r_nodes, 3)), np.empty((r_nodes, 3))
    leaves, gaps = np.empty(r_nodes // 2, np.int64), np.empty(r_nodes // 2)
    stack, stack_gap = np.empty(r_nodes, np.int64), np.empty(r_nodes)
    bound = np.empty(M)
    for b in range(lo, hi):
        k = b // share
        q_depth, r_depth = q_depths[k], r_depths[k]
        first_leaf = 1 << r_depth
        q_perm, q_start, q_end = q_perms[k], q_starts[k], q_ends[k]
        r_perm, r_start, r_end = r_perms[k], r_starts[k], r_ends[k]
        _refit(query[b], q_perm, q_start, q_end, q_depth, qs, q_lo, q_hi)
        _refit(ref[b], r_perm, r_start, r_end, r_depth, rs, r_lo, r_hi)
        for group in range(1 << q_depth, 1 << (q_depth + 1)):
            s, e = q_start[group], q_end[group]
            ax, ay, az = q_lo[group, 0], q_lo[group, 1], q_lo[group, 2]
            bx, by, bz = q_hi[group, 0], q_hi[group, 1], q_hi[group, 2]
            limit = 0.0 if warm else np.inf
            for j in range(s, e):
                if warm:
                    p = previous[b, q_perm[j]]
                    px, py, pz = np.float64(ref[b, p, 0]), np.float64(ref[b, p, 1]), np.float64(ref[b, p, 2])
                    bound[j] = (qs[j, 0] - px) ** 2 + (qs[j, 1] - py) ** 2 + (qs[j, 2] - pz) ** 2
                    limit = max(limit, bound[j])
                else:
                    bound[j] = np.inf
            if not warm:  # any point of the nearest-spanning leaf bounds every query of the group
                for node in range(first_leaf, 2 * first_leaf):
                    if r_end[node] > r_start[node]:
                        limit = min(limit, _span(ax, ay, az, bx, by, bz, r_lo, r_hi, node))
            count, top = 0, 1
            stack[0], stack_gap[0] = 1, _gap(ax, ay, az, bx, by, bz, r_lo, r_hi, 1)
            while top > 0:  # the reference leaves that may hold a query's nearest point, nearer first
                top -= 1
                node, gap = stack[top], stack_gap[top]
                if gap > limit:
                    continue
                if node >= first_leaf:
                    leaves[count], gaps[count] = node, gap
                    count += 1
                    continue
                g0 = _gap(ax, ay, az, bx, by, bz, r_lo, r_hi, 2 * node)
                g1 = _gap(ax, ay, az, bx, by, bz, r_lo, r_hi, 2 * node + 1)
                near, far, g_near, g_far = (2 * node, 2 * node + 1, g0, g1) if g0 <= g1 else (2 * node + 1, 2 * node, g1, g0)
                if g_far <= limit:
                    stack[top], stack_gap[top] = far, g_far
                    top += 1
                if g_near <= limit:
                    stack[top], stack_gap[top] = near, g_near
                    top += 1
            for t in range(1, count):  # insertion sort by the group's gap: few leaves, nearly in order already
                gap, node = gaps[t], leaves[t]
                u = t
                while u > 0 and gaps[u - 1] > gap:
                    gaps[u], leaves[u] = gaps[u - 1], leaves[u - 1]
                    u -= 1
                gaps[u], leaves[u] = gap, node
            for j in range(s, e):
                x, y, z = qs[j, 0], qs[j, 1], qs[j, 2]
                best = bound[j]
                pick = previous[b, q_perm[j]] if warm else -1
                for t in range(count):
                    if gaps[t] > best:  # the group's gap bounds each query's: all later leaves are farther
                        break
                    node = leaves[t]
                    if _gap(x, y, z, x, y, z, r_lo, r_hi, node) > best:
                        continue
                    for i in range(r_start[node], r_end[node]):
                        d2 = (x - rs[i, 0]) ** 2 + (y - rs[i, 1]) ** 2 + (z - rs[i, 2]) ** 2
                        if d2 < best or (d2 == best and r_perm[i] < pick):
                            best, pick = d2, r_perm[i]
                out[b, q_perm[j]] = pick
        q_rep = q_reps[k]
        for m in range(M):  # a first occurrence comes first: its answer is there
            out[b, m] = out[b, q_rep[m]]


class NearestSearch:
    """``search(query (B, M, 3), ref (B, N, 3)) -> (B, M)`` indices of each query point's nearest
    `ref` point, exact, for repeated calls on the same rows as they move (see the module docstring).

    The trees are built from the first call's positions, one per `share` consecutive rows (from
    the first of them: refinement's restarts of one sample, which differ by a small rigid motion);
    any later positions give exact answers, only slower the farther the sets have moved from
    their partition. Points that coincide at the first call (object points drawn with replacement
    from a mesh's vertices: about 30 % of 2,048 on the synthetic objects) enter the trees once;
    every call checks that they still coincide in every row, and rebuilds the trees without
    merging any when they do not.
    """

    def __init__(self, leaf: int = 8, query_leaf: int = 16, share: int = 1):
        self.leaf, self.query_leaf, self.share = leaf, query_leaf, share
        self.trees: tuple | None = None
        self.previous: np.ndarray | None = None

    def _build(self, q: np.ndarray, r: np.ndarray, merge: bool) -> None:
        """Both trees from the first row of each `share` rows, coinciding points merged or not."""
        firsts = slice(None, None, self.share)
        reps = [first_occurrences(x[firsts]) if merge else np.tile(np.arange(x.shape[1]), (x[firsts].shape[0], 1)) for x in (q, r)]
        self.trees = (_partitions(q[firsts], self.query_leaf, reps[0]), _partitions(r[firsts], self.leaf, reps[1]))
        self.merged = [bool((rep != np.arange(rep.shape[1])).any()) for rep in reps]

    def _still_coincide(self, q: np.ndarray, r: np.ndarray) -> bool:
        for x, tree, merged in zip((q, r), self.trees, self.merged):
            if merged:
                bad = np.zeros(x.shape[0], np.uint8)
                over_rows(_coincide, x.shape[0], x, tree[4], self.share, bad)
                if bad.any():
                    return False
        return True

    def __call__(self, query: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
        q = query.detach().cpu().float().contiguous().numpy()  # the kernels compute in float64
        r = ref.detach().cpu().float().contiguous().numpy()
        if self.trees is None:
            if q.shape[0] % self.share:
                raise ValueError(f"NearestSearch(share={self.share}) needs a multiple of {self.share} rows, got {q.shape[0]}")
            self._build(q, r, merge=True)
            self.previous = -np.ones(q.shape[:2], np.int64)
        if not self._still_coincide(q, r):  # in every row, not only the partitions' first
            self._build(q, r, merge=False)
        out = np.empty(q.shape[:2], np.int64)
        over_rows(_nearest, q.shape[0], q, self.trees[0], r, self.trees[1], self.share, self.previous, out)
        self.previous = out
        return torch.from_numpy(out).to(query.device)
