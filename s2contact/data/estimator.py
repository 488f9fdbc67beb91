"""The simulated image-based estimator of the video worlds: how its initial hand and object poses err.

Errors are stationary AR(1) processes over a sequence's frames (temporally correlated, like a
per-frame network's), largest along the viewing ray (z), the depth ambiguity of monocular
estimates; hand and object errors are independent, which is what makes initial hands float off
or sink into objects (`s2contact.data.video.render_sequence` draws them).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class EstimatorNoise:
    """Stationary stds of the estimator's AR(1) errors (`rho` the frame-to-frame correlation),
    translation per camera axis (m, z = depth)."""

    rho: float = 0.9
    hand_transl: tuple[float, float, float] = (0.005, 0.005, 0.02)
    hand_rot: float = 0.08  # rad, per axis of the global rotation
    hand_pca: float = 0.22  # per PCA coefficient: ~11 mm aligned joint error, Table 2's "Initial Pose" (11.1 mm)
    obj_transl: tuple[float, float, float] = (0.004, 0.004, 0.015)
    obj_rot: float = 0.06  # rad
