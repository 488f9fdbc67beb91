"""The Perturbed ContactPose protocol (ContactOpt): Gaussian noise on the MANO hand parameters."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch


@dataclass(frozen=True)
class PerturbConfig:
    """Noise stds: translation 5 cm, global axis-angle 0.1 rad, each PCA coefficient 0.5 (MANO's
    units; a world translates it into its hand's, one std per coefficient: `s2contact.data.world`);
    16 perturbations per training grasp and 4 per test grasp (22,624 / 1,416 on ContactPose). The
    object and the hand shape are left untouched."""

    transl_std: float = 0.05
    rot_std: float = 0.1
    pca_std: float | tuple[float, ...] = 0.5
    per_train: int = 16
    per_test: int = 4


def perturb_hand(
    global_orient: torch.Tensor,
    pose: torch.Tensor,
    transl: torch.Tensor,
    split: Literal["train", "test"],
    cfg: PerturbConfig = PerturbConfig(),
    generator: torch.Generator | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Perturbed copies of G grasps' (global_orient (G, 3), PCA pose (G, C), transl (G, 3)).

    Returns tensors of G·n rows, each grasp's n perturbations contiguous (n = per_train or
    per_test), so row ``g·n + i`` is perturbation i of grasp g.
    """
    if split not in ("train", "test"):
        raise ValueError(f"split must be 'train' or 'test', got {split!r}")
    n = cfg.per_train if split == "train" else cfg.per_test

    def noisy(x: torch.Tensor, std: float | tuple[float, ...]) -> torch.Tensor:
        rep = x.repeat_interleave(n, dim=0)
        scale = std if isinstance(std, float) else torch.as_tensor(std, dtype=rep.dtype)  # one per column
        return rep + scale * torch.randn(rep.shape, generator=generator, dtype=rep.dtype).to(rep.device)

    return noisy(global_orient, cfg.rot_std), noisy(pose, cfg.pca_std), noisy(transl, cfg.transl_std)
