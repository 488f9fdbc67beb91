"""The CPU kernels torch runs, at the AVX2 level on every x86-64 CPU with AVX2, set before torch loads.

torch's own elementwise and reduction kernels, its matrix products (MKL) and its convolutions and
linear layers (oneDNN) each come in versions per vector ISA and run the widest the CPU has, so the
same float32 op rounds differently on an AVX-512 machine than on an AVX2 one. On an AVX-512 AMD EPYC
the generated worlds' contact labels then differed in their last bits from those generated on the
AVX2 EPYC of the committed records (other content fingerprints), and the first training epoch's
loss in its fourth digit. With the three libraries held at AVX2 (``ATEN_CPU_CAPABILITY=avx2``,
``MKL_ENABLE_INSTRUCTIONS=AVX2``, ``DNNL_MAX_CPU_ISA=AVX2``) the AVX-512 machine generated the worlds
and trained bit for bit as the AVX2 one (docs/reproducibility.md, "The same numbers on AVX2 and
AVX-512 machines"). This package's compiled kernels (numba, no fast-math) round alike without it.

A variable the user set is left as it is. Nothing is set when ``S2CONTACT_CPU_KERNELS=native``, when
the CPU is not x86-64 with AVX2, or when torch was imported first (too late: the libraries read
the variables as they load). `STATE` says which.
"""

from __future__ import annotations

import os
import platform
import sys
from pathlib import Path

LEVELS = {"ATEN_CPU_CAPABILITY": "avx2", "MKL_ENABLE_INSTRUCTIONS": "AVX2", "DNNL_MAX_CPU_ISA": "AVX2"}
ENV_OPT_OUT = "S2CONTACT_CPU_KERNELS"  # set to "native" to let each library pick the CPU's widest kernels
CPUINFO = Path("/proc/cpuinfo")


def cpu_flags() -> frozenset[str]:
    """The x86-64 CPU's feature flags (``/proc/cpuinfo``); empty elsewhere or when unreadable."""
    if platform.machine().lower() not in ("x86_64", "amd64"):
        return frozenset()
    try:
        line = next((line for line in CPUINFO.read_text().splitlines() if line.startswith("flags")), "")
    except OSError:
        return frozenset()
    return frozenset(line.partition(":")[2].split())


def _apply() -> str:
    if os.environ.get(ENV_OPT_OUT) == "native":
        return f"native ({ENV_OPT_OUT}=native)"
    if "avx2" not in cpu_flags():
        return "native (no x86-64 AVX2)"
    if "torch" in sys.modules:
        return "native (torch was imported before backbones, too late to set the kernels' level)"
    own = {var: os.environ[var] for var in LEVELS if var in os.environ}
    for var, level in LEVELS.items():
        os.environ.setdefault(var, level)
    return "AVX2" + "".join(f", {var}={value} (from the environment)" for var, value in own.items())


STATE = _apply()
