"""One thread pool per thread count for compiled kernels that release the GIL (numba ``nogil``,
SciPy's trees), sized by torch's thread count: Python threads rather than numba's threading
layers, whose OpenMP one kills any process forked after it ran (the sweep's worker pool forks)."""

from __future__ import annotations

import functools
import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import torch


@functools.lru_cache(maxsize=4)
def pool(threads: int) -> ThreadPoolExecutor:
    return ThreadPoolExecutor(threads, thread_name_prefix="backbones-rows")


os.register_at_fork(after_in_child=pool.cache_clear)  # a forked worker has none of the parent's threads


def over_rows(kernel: Callable[..., None], rows: int, *args: object, threads: int | None = None) -> None:
    """``kernel(*args, lo, hi)`` for row ranges covering [0, rows), one per thread (`threads`, default
    torch's thread count), in parallel."""
    threads = max(1, min(threads or torch.get_num_threads(), rows))
    bounds = np.linspace(0, rows, threads + 1).astype(np.int64)
    if threads == 1:
        kernel(*args, 0, rows)
        return
    list(pool(threads).map(lambda t: kernel(*args, bounds[t], bounds[t + 1]), range(threads)))
