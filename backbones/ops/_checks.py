"""When may an op leave pure torch for a library path (SciPy K-D tree, NumPy)?"""

from __future__ import annotations

import torch
from torch._subclasses.fake_tensor import is_fake


def is_concrete(t: torch.Tensor) -> bool:
    """True when `t` holds real data that NumPy can read: not meta, not fake, not traced or compiled.

    Library-backed fast paths run only on concrete tensors; everything else (cost counting on
    meta/fake tensors, fvcore's JIT trace, torch.compile) takes the pure-torch reference path.
    """
    return not (t.is_meta or is_fake(t) or torch.jit.is_tracing() or torch.compiler.is_compiling())
