"""How long idle OpenMP threads spin, set before torch loads (GNU OpenMP reads it once, at load).

torch's CPU ops run on GNU OpenMP threads, which busy-wait after each parallel region so that the
next one starts at once: ``GOMP_SPINCOUNT`` rounds, 300,000 by default (about 16 ms if ``pause``
takes the ~140 cycles documented for Skylake-generation Xeons). This package's compiled kernels (K-NN selection, the edge
passes, K-D trees) run on their own Python threads (`backbones.ops.threads`) right after such
regions, and where there are as many cores as threads the spinning threads take the cores from
them: on the 2-core development machine the K-NN selection of GCN-Contact's feature graph ran 2x
slower behind its distance tiles. 10,000 rounds (a thirtieth of the default) keeps back-to-back torch
ops warm and gives the cores back to the kernels. Measured there in seven alternating pairs of
fresh processes at the sweep's training shape (batch 16, N = 1290), mean forward / training step:
DGCNN 1.29x / 1.23x, GCN-Contact 1.20x / 1.14x, PointNet++ 1.17x / 1.06x, PointNet 1.03x / 1.04x
(README, "OpenMP threads that spin").

Nothing is changed when the user set ``GOMP_SPINCOUNT`` or ``OMP_WAIT_POLICY``, when
``S2CONTACT_OMP_SPIN=default`` is set, or when torch was imported first (too late: the setting
would not be read). `STATE` says which; this module's own value inherited from a harness
process (a sweep's workers) reads as set, not as the user's.
"""

from __future__ import annotations

import os
import sys

SPIN_COUNT = 10_000
ENV_OPT_OUT = "S2CONTACT_OMP_SPIN"  # set to "default" to leave OpenMP's own spin


def _apply() -> str:
    if os.environ.get(ENV_OPT_OUT) == "default":
        return f"OpenMP default ({ENV_OPT_OUT}=default)"
    if os.environ.get("GOMP_SPINCOUNT") == str(SPIN_COUNT) and "OMP_WAIT_POLICY" not in os.environ:
        return f"GOMP_SPINCOUNT={SPIN_COUNT}"  # this setting, inherited from a harness process (a sweep's workers)
    for var in ("GOMP_SPINCOUNT", "OMP_WAIT_POLICY"):
        if var in os.environ:
            return f"{var}={os.environ[var]} (from the environment)"
    if "torch" in sys.modules:
        return "OpenMP default (torch was imported before backbones, too late to set GOMP_SPINCOUNT)"
    os.environ["GOMP_SPINCOUNT"] = str(SPIN_COUNT)
    return f"GOMP_SPINCOUNT={SPIN_COUNT}"


STATE = _apply()
