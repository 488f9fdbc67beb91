"""Process-level CPU settings for the harness's long runs (cost, benchmarks, sweeps).

glibc serves every allocation above 32 MiB with a fresh `mmap` and unmaps it on free, so each large
activation tensor is page-faulted in again on every forward pass. On this project's 2-core machine
that cost more time than the arithmetic: a DGCNN training step at batch 16 took 8.4 s with the
default allocator, 3.7 s with glibc told to keep freed memory (and 3.8 s with tcmalloc preloaded).
`tune_allocator` does that for the current process; the price is a higher resident high-water mark
(5.6 GB instead of 3.7 GB in that run). It is never applied on import, only by the commands.
`openmp_spin` reports the other process setting, OpenMP's idle spin, which `backbones` sets on import.
"""

from __future__ import annotations

import ctypes
import os
import platform
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import torch

from backbones import _kernels, _openmp

ENV_OPT_OUT = "S2CONTACT_MALLOC"  # set to "default" to leave the allocator alone
_M_TRIM_THRESHOLD, _M_TOP_PAD, _M_MMAP_MAX = -1, -2, -4
_NEVER = -1  # as M_TRIM_THRESHOLD: glibc converts the int to size_t, so the threshold is never reached
_state: str | None = None


def preloaded_allocator() -> str | None:
    """Name of a tcmalloc / jemalloc / mimalloc mapped into this process, if any."""
    try:
        maps = Path("/proc/self/maps").read_text()
    except OSError:
        return None
    for name in ("tcmalloc", "jemalloc", "mimalloc"):
        if name in maps:
            return name
    return None


def tune_allocator() -> str:
    """Keep freed tensor memory in this process (glibc only); returns what the allocator now is.

    Sets ``M_MMAP_MAX=0`` (no per-allocation mmap), ``M_TRIM_THRESHOLD`` to −1 (glibc reads it as
    SIZE_MAX: the heap is never trimmed) and ``M_TOP_PAD`` to 1 GiB. With a finite threshold (it was
    2 GiB, the largest positive int) every training step at batch 64 handed its activations back to
    the kernel and faulted them in again, which on this project's VMs costs seconds per step.
    Leaves a preloaded tcmalloc/jemalloc alone, and does nothing when the environment variable
    ``S2CONTACT_MALLOC=default`` is set. Idempotent.
    """
    global _state
    if _state is not None:
        return _state
    other = preloaded_allocator()
    if other:
        _state = f"{other} (preloaded)"
    elif os.environ.get(ENV_OPT_OUT) == "default":
        _state = f"glibc default ({ENV_OPT_OUT}=default)"
    elif platform.system() == "Linux" and platform.libc_ver()[0] == "glibc":
        libc = ctypes.CDLL("libc.so.6")
        ok = all(libc.mallopt(opt, value) for opt, value in ((_M_MMAP_MAX, 0), (_M_TRIM_THRESHOLD, _NEVER), (_M_TOP_PAD, 2**30)))
        _state = "glibc, freed memory kept (mallopt)" if ok else "glibc default (mallopt refused)"
    else:
        _state = "system default"
    return _state


def openmp_spin() -> str:
    """How idle OpenMP threads wait in this process: set when `backbones` was first imported
    (`backbones._openmp`; it must precede torch's loading, so unlike the allocator it is applied on
    import). Commands print it beside the allocator."""
    return _openmp.STATE


def cpu_kernels() -> str:
    """The level torch's, MKL's and oneDNN's CPU kernels run at in this process (`backbones._kernels`:
    ``AVX2`` on every AVX2 CPU unless the user chose otherwise, so that machines round alike).
    Commands print it beside the allocator."""
    return _kernels.state()


@contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """Run the block on `n` torch intra-op threads and restore the caller's count afterwards, so a
    path that wants one thread (a worker task that may also run in the caller's process) leaves no
    global setting behind for whatever runs next."""
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)
