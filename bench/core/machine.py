"""What a number was measured on: the CPU, its vector ISA, the thread count and the package versions.

Two machines of the same kind can disagree in the last digits of every metric (other BLAS kernels
for another ISA, another thread count reordering a reduction). Run records, cost tables and
benchmarks carry `machine()` so a disagreement can be traced to the field that differs.
"""

from __future__ import annotations

import functools
import importlib.metadata
import math
import os
import platform
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from backbones import _kernels
from backbones._kernels import cpu_flags
from s2contact.util.runtime import openmp_spin

DISTRIBUTION = "s2contact-bench"


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo`` on Linux, else what `platform` knows)."""
    model = _kernels.cpuinfo_field("model name")
    return model if model is not None else platform.processor() or platform.machine() or "unknown"


AVX512 = frozenset({"avx512f", "avx512bw", "avx512vl", "avx512dq"})  # what torch's AVX512 kernels need


def cpu_isa() -> str:
    """The CPU's widest vector ISA as torch names it (``AVX512``, ``AVX2``, ``DEFAULT``), from its
    flags; torch's own level where the flags cannot be read. The level torch's kernels run at may
    be lower (`torch_kernels`)."""
    flags = cpu_flags()
    if not flags:
        return torch_kernels()
    return "AVX512" if AVX512 <= flags else "AVX2" if "avx2" in flags else "DEFAULT"


def torch_kernels() -> str:
    """The vector ISA torch's own CPU kernels run at in this process: ``AVX2`` on every AVX2 CPU
    unless the user chose otherwise (`backbones._kernels`, which holds MKL and oneDNN there too)."""
    return torch.backends.cpu.get_cpu_capability()


# fp32 lanes per vector and FMA pipes per core for each ISA torch dispatches to: two pipes is the
# server-core figure (Intel Skylake-SP Gold/Platinum and later, AMD Zen 2 and later); a part with one
# (Xeon Silver/Bronze AVX-512) has half the peak. DEFAULT (no AVX2) gets no figure.
ISA_FMA: dict[str, tuple[int, int]] = {"AVX512": (16, 2), "AVX2": (8, 2)}
MAX_FREQ = Path("/sys/devices/system/cpu/cpu0/cpufreq/cpuinfo_max_freq")


def cpu_ghz() -> tuple[float | None, str]:
    """The core clock in GHz and where it came from: the cpufreq maximum (what ``lscpu`` calls max
    MHz) when the kernel exposes it, else ``cpu MHz`` of ``/proc/cpuinfo`` (on a virtual machine
    the host's nominal clock: turbo may exceed it), else (None, "unknown")."""
    if MAX_FREQ.is_file():
        return int(MAX_FREQ.read_text()) / 1e6, "cpufreq cpuinfo_max_freq"
    mhz = _kernels.cpuinfo_field("cpu MHz")
    return (float(mhz) / 1e3, "/proc/cpuinfo cpu MHz") if mhz is not None else (None, "unknown")


@dataclass(frozen=True)
class CPUPeak:
    """The theoretical fp32 peak of `threads` cores: FMA pipes x lanes x 2 FLOPs x GHz x threads."""

    isa: str
    lanes: int | None
    fma_units: int | None
    ghz: float | None
    ghz_source: str
    threads: int

    @property
    def gflops(self) -> float:
        """GFLOP/s, NaN when the ISA or the clock is unknown (never a guess)."""
        if self.lanes is None or self.fma_units is None or self.ghz is None:
            return math.nan
        return self.fma_units * self.lanes * 2 * self.ghz * self.threads


ISA_ORDER = ("DEFAULT", "AVX2", "AVX512")  # torch's levels, narrowest first


def kernel_isa() -> str:
    """The widest ISA the matrix kernels may use here: the CPU's, or torch's held level where lower
    (`backbones._kernels` holds MKL and oneDNN with it)."""
    rank = {isa: i for i, isa in enumerate(ISA_ORDER)}
    return min(cpu_isa(), torch_kernels(), key=lambda isa: rank.get(isa, 0))


def cpu_peak(threads: int) -> CPUPeak:
    """The theoretical fp32 peak on `threads` cores at the ISA the kernels may use (`kernel_isa`:
    an AVX-512 CPU with its kernels held at AVX2 has AVX2's peak), from `ISA_FMA` and `cpu_ghz`."""
    isa = kernel_isa()
    lanes, units = ISA_FMA.get(isa, (None, None))
    ghz, source = cpu_ghz()
    return CPUPeak(isa, lanes, units, ghz, source, threads)


@functools.lru_cache(maxsize=1)
def package_versions() -> dict[str, str]:
    """Name -> version of this harness and of every package it requires (its own metadata), sorted."""
    names = {"torch", "numpy"}
    try:
        requires = importlib.metadata.requires(DISTRIBUTION) or []
    except importlib.metadata.PackageNotFoundError:
        requires = []
    for req in requires:
        if "extra ==" not in req:
            match = re.match(r"[A-Za-z0-9][A-Za-z0-9._-]*", req)
            if match:
                names.add(match.group(0))
    out = {}
    for name in sorted({DISTRIBUTION, *names}, key=str.lower):
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def machine() -> dict[str, Any]:
    """The fields of this machine and process that change results: CPU, its ISA and torch's kernel
    level, threads, device, Python, platform and package versions."""
    return {
        "python": platform.python_version(),
        "platform": platform.platform(),
        "cpu_model": cpu_model(),
        "cpu_isa": cpu_isa(),
        "torch_kernels": torch_kernels(),
        "kernel_limits": _kernels.limits(),
        "cpu_count": os.cpu_count(),
        "threads": torch.get_num_threads(),
        "device": torch.cuda.get_device_name() if torch.cuda.is_available() else None,
        "packages": package_versions(),
    }


def current_fields(versions: Mapping[str, Any]) -> dict[str, Any]:
    """A record's `machine()` fields as this version names them: a record made before
    ``torch_kernels`` was kept has torch's level in ``cpu_isa`` (the CPU's own was not kept)."""
    if "torch_kernels" in versions or "cpu_isa" not in versions:
        return dict(versions)
    return {**{k: v for k, v in versions.items() if k != "cpu_isa"}, "torch_kernels": versions["cpu_isa"]}


def process_line(allocator: str) -> str:
    """``AMD EPYC (AVX512, torch kernels AVX2, 2 threads, cpu), allocator A, GOMP_SPINCOUNT=10000``:
    what a timing ran on and the process settings that move it, for a command's header line."""
    fields = {"cpu_model": cpu_model(), "cpu_isa": cpu_isa(), "torch_kernels": torch_kernels(), "threads": torch.get_num_threads()}
    return f"{describe_machine(fields)}, allocator {allocator}, {openmp_spin()}"


def describe_machine(fields: Mapping[str, Any]) -> str:
    """``AMD EPYC (AVX512, torch kernels AVX2, 2 threads, cpu)``: the CPU, its vector ISA (and
    torch's kernel level where lower), threads and device of `machine()`'s fields, as a run record
    keeps them (``versions``)."""
    device = fields.get("device") or "cpu"
    isa = fields.get("cpu_isa", "?")
    kernels = fields.get("torch_kernels", isa)  # records made before it was kept: their cpu_isa is torch's level
    isa += f", torch kernels {kernels}" if kernels != isa else ""
    return f"{fields.get('cpu_model', 'unknown CPU')} ({isa}, {fields.get('threads', '?')} threads, {device})"
