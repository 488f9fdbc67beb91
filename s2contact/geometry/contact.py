"""Contact values, their 10 bins, class weights, and the capsule contact model (ContactOpt).

Contact is a value in [0, 1] per point. Networks predict one of `CONTACT_BINS` classes,
``class = clamp(floor(10 v), 0, 9)``, read back as the bin centre ``(class + 0.5) / 10``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from backbones import CONTACT_BINS
from backbones.ops import gather_points, knn

# ContactOpt's bin histogram over the ContactPose training set, hand and object points (docs/reference.md)
CONTACTPOSE_HISTOGRAM = (
    36265350,
    14278068,
    3364023,
    1697927,
    1196913,
    1070915,
    1032953,
    1181615,
    1708205,
    2139535,
)

# ContactPose's object-contact histogram: texture_proc'd scanned vertices of its 2,266 grasps, summed
# (samarth-robo/ContactPose-ML data/texture_hists.npy, in %; docs/world.md)
CONTACTPOSE_OBJECT_HISTOGRAM = (42.14, 31.74, 7.43, 3.59, 2.55, 2.19, 2.17, 2.52, 3.60, 2.08)


def contact_to_class(value: torch.Tensor, bins: int = CONTACT_BINS) -> torch.Tensor:
    """Contact values in [0, 1] -> class indices (long), ``clamp(floor(bins·v), 0, bins − 1)``."""
    return (value * bins).floor().clamp(0, bins - 1).long()


def class_to_contact(cls: torch.Tensor, bins: int = CONTACT_BINS) -> torch.Tensor:
    """Class indices -> bin-centre contact values ``(class + 0.5) / bins``."""
    return (cls.float() + 0.5) / bins


def class_weights(histogram: torch.Tensor | tuple[int, ...]) -> torch.Tensor:
    """Inverse-frequency loss weights from a bin histogram h: ``w = 1/p`` scaled so ``Σ w·p = 1``.

    With ContactOpt's ContactPose histogram this gives w ≈ [0.1763, 0.4478, ..., 2.9883]. A bin
    that never occurs makes the weights undefined and raises.
    """
    h = torch.as_tensor(histogram, dtype=torch.float64)
    if h.dim() != 1 or bool((h <= 0).any()):
        raise ValueError(f"class_weights needs a 1-D histogram of positive counts, got {h.tolist()}")
    p = h / h.sum()
    w = 1.0 / p
    return (w / (w * p).sum()).float()


def histogram(values: torch.Tensor, bins: int = CONTACT_BINS) -> torch.Tensor:
    """Counts of each contact class among `values` (any shape): the input of `class_weights`."""
    return torch.bincount(contact_to_class(values, bins).reshape(-1), minlength=bins)


def normalize_thermal(red: torch.Tensor, low: float = 0.05, high: float = 0.95) -> torch.Tensor:
    """ContactPose's thermal contact (vertex red channel) -> [0, 1] contact, as ContactPose does it.

    The non-zero values go through the logistic curve that takes the smallest to `low` and the
    largest to `high` (``1 / (1 + exp(-k (x − mu)))``, mu the midpoint); zeros stay zero.
    """
    red = red.float()
    nz = red > 0
    if not bool(nz.any()):
        return torch.zeros_like(red)
    lo, hi = red[nz].min(), red[nz].max()
    if hi <= lo:
        return torch.where(nz, torch.full_like(red, high), torch.zeros_like(red))
    logit = lambda p: torch.log(torch.tensor(p / (1 - p)))  # noqa: E731
    k = (logit(high) - logit(low)) / (hi - lo)
    mu = (lo * logit(high) - hi * logit(low)) / (logit(high) - logit(low))
    return torch.where(nz, torch.sigmoid(k * (red - mu)), torch.zeros_like(red))


@dataclass(frozen=True)
class Capsule:
    """A capsule along each anchor's normal, from ``top`` above to ``bottom`` below the surface (m).

    Defaults are the ground-truth labelling model; `REFINE_CAPSULE` is DiffContact's.
    """

    top: float = 0.0005
    bottom: float = 0.0015
    radius: float = 0.001


REFINE_CAPSULE = Capsule(top=0.0005, bottom=0.0010, radius=0.001)


def capsule_contact(
    points: torch.Tensor,
    anchors: torch.Tensor,
    normals: torch.Tensor,
    capsule: Capsule = Capsule(),
    nearest: torch.Tensor | None = None,
) -> torch.Tensor:
    """Contact (B, M) of `points` (B, M, 3) against the capsule of their nearest anchor.

    `anchors` (B, N, 3) carry unit `normals` (B, N, 3); the capsule axis runs from
    ``anchor + top·n`` to ``anchor − bottom·n``, and contact is
    ``clamp(1 / (d_axis / radius + 1e-4), 0, 1)`` with d_axis the distance to that segment:
    1 within one radius, 0.5 at two, falling off smoothly. Differentiable in `points`, `anchors`
    and `normals` (the nearest-anchor choice is not), as pose refinement needs. `nearest` (B, M)
    passes the nearest-anchor indices when the caller has them already.
    """
    if nearest is None:
        nearest = knn(points, anchors, 1)[1][..., 0]
    a = gather_points(anchors, nearest)
    n = gather_points(normals, nearest)
    start = a + capsule.top * n
    axis = -(capsule.top + capsule.bottom) * n  # start -> end
    t = ((points - start) * axis).sum(-1) / axis.square().sum(-1)
    closest = start + t.clamp(0.0, 1.0).unsqueeze(-1) * axis
    d_axis = (points - closest).norm(dim=-1)
    return (1.0 / (d_axis / capsule.radius + 1e-4)).clamp(0.0, 1.0)
