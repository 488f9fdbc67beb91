"""The CPU kernels torch runs, held at the AVX2 level on every x86-64 Linux CPU with AVX2.

torch's own elementwise and reduction kernels, its matrix products (MKL) and its convolutions and
linear layers (oneDNN) each come in versions per vector ISA and run the widest the CPU has, so the
same float32 op rounds differently on an AVX-512 machine than on an AVX2 one. On an AVX-512 AMD EPYC
the generated worlds' contact labels then differed in their last bits from those generated on the
AVX2 EPYC of the committed records (other content fingerprints), and the first training epoch's
loss in its fourth digit. With the three libraries held at AVX2 (``ATEN_CPU_CAPABILITY=avx2``,
``MKL_ENABLE_INSTRUCTIONS=AVX2``, ``DNNL_MAX_CPU_ISA=AVX2``) the AVX-512 machine generated the worlds
and trained bit for bit as the AVX2 one (docs/reproducibility.md, "The same numbers on AVX2 and
AVX-512 machines"). This package's compiled kernels (numba) need no such hold: their one fast-math
loop takes a minimum, which rounds alike at every width.

The variables are set on import, before torch loads when this package is imported first; each
library reads its own at its first use, so setting them after ``import torch`` still holds unless a
torch op already ran. A variable the user set is kept. Nothing is set when
``S2CONTACT_CPU_KERNELS=native`` or where the CPU is not x86-64 with AVX2 (forcing AVX2 kernels on a
CPU without it would fault). `state` says what is in effect.
"""

from __future__ import annotations

import os
import platform
import warnings
from pathlib import Path

LEVELS = {"ATEN_CPU_CAPABILITY": "avx2", "MKL_ENABLE_INSTRUCTIONS": "AVX2", "DNNL_MAX_CPU_ISA": "AVX2"}
ENV_OPT_OUT = "S2CONTACT_CPU_KERNELS"  # "native" lets each library pick the CPU's widest kernels; "avx2" (default) holds them
CHOICES = ("avx2", "native")
CPUINFO = Path("/proc/cpuinfo")


def cpuinfo_field(name: str) -> str | None:
    """The value of the first ``/proc/cpuinfo`` line that starts with `name` (the first core's); None
    where there is no such line or no readable file."""
    try:
        lines = CPUINFO.read_text().splitlines() if CPUINFO.is_file() else []
    except OSError:
        return None
    return next((line.partition(":")[2].strip() for line in lines if line.startswith(name)), None)


def cpu_flags() -> frozenset[str]:
    """The x86-64 CPU's feature flags (``/proc/cpuinfo``); empty elsewhere or when unreadable."""
    if platform.machine().lower() not in ("x86_64", "amd64"):
        return frozenset()
    return frozenset((cpuinfo_field("flags") or "").split())


def _choice() -> str:
    value = os.environ.get(ENV_OPT_OUT, "avx2")
    if value.lower() not in CHOICES:
        warnings.warn(f"{ENV_OPT_OUT}={value!r} is neither of {', '.join(CHOICES)}: holding the kernels at AVX2", stacklevel=2)
        return "avx2"
    return value.lower()


def _apply() -> str:
    """Set the unset `LEVELS` unless opted out or unsupported; why not, where not ("" where set)."""
    if _choice() == "native":
        return f"{ENV_OPT_OUT}=native"
    if "avx2" not in cpu_flags():
        return "no x86-64 AVX2"
    for var, level in LEVELS.items():
        os.environ.setdefault(var, level)
    return ""


def limits() -> dict[str, str | None]:
    """The three libraries' limits in this process's environment (None: unset, the library's widest)."""
    return {var: os.environ.get(var) for var in LEVELS}


def state() -> str:
    """What is in effect: ``AVX2`` where torch runs at AVX2 and MKL and oneDNN are held there, else
    each library's level, e.g. ``torch AVX512, MKL native, oneDNN native (S2CONTACT_CPU_KERNELS=native)``."""
    import torch  # the level torch took at its first op (this module runs before torch loads)

    torch_level = torch.backends.cpu.get_cpu_capability()
    mkl, dnnl = (limits()[var] for var in ("MKL_ENABLE_INSTRUCTIONS", "DNNL_MAX_CPU_ISA"))
    if torch_level == "AVX2" and mkl == dnnl == "AVX2":
        return "AVX2"
    levels = f"torch {torch_level}, MKL {mkl or 'native'}, oneDNN {dnnl or 'native'}"
    return f"{levels} ({WHY_NOT})" if WHY_NOT else levels


WHY_NOT = _apply()
