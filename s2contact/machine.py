"""What a number was measured on: the CPU, its vector ISA, the thread count and the package versions.

Two machines of the same kind can disagree in the last digits of every metric (other BLAS kernels
for another ISA, another thread count reordering a reduction). Run records, cost tables and
benchmarks carry `machine()` so a disagreement can be traced to the field that differs.
"""

from __future__ import annotations

import functools
import importlib.metadata
import os
import platform
import re
from pathlib import Path
from typing import Any

import torch

DISTRIBUTION = "s2contact-bench"


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo`` on Linux, else what `platform` knows)."""
    info = Path("/proc/cpuinfo")
    lines = info.read_text().splitlines() if info.is_file() else []
    for line in lines:
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return platform.processor() or platform.machine() or "unknown"


def cpu_isa() -> str:
    """The widest vector ISA torch dispatches to on this CPU (``AVX512``, ``AVX2``, ``DEFAULT``...)."""
    return torch.backends.cpu.get_cpu_capability()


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
    """The fields of this machine and process that change results: CPU, ISA, threads, device,
    Python, platform and package versions."""
    return {
        "python": platform.python_version(),
        "platform": platform.platform(),
        "cpu_model": cpu_model(),
        "cpu_isa": cpu_isa(),
        "cpu_count": os.cpu_count(),
        "threads": torch.get_num_threads(),
        "device": torch.cuda.get_device_name() if torch.cuda.is_available() else None,
        "packages": package_versions(),
    }
