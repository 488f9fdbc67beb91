"""Pseudo-label filters of S2Contact: a refined hand–object pose is kept only when it is
geometrically and visually consistent. Each filter is switchable and has its own threshold.

- ``chamfer`` (geometric): the paper's L_Cham between the refined hand and object vertex sets, the
  mean squared distance from each object vertex to its nearest hand vertex plus the mean from each
  hand vertex to its nearest object vertex, kept when ``<= t_dist = 0.7``.
- ``penetration`` (geometric): L_SDF = Σ over object vertices of −min(SDF_hand(v), 0), how deep
  the object's vertices sit inside the closed hand, kept when ``<= t_pen = 6``.
- ``ssim`` (visual): render the refined hand and object (`s2contact.geometry.render`) and compare it with the
  input image masked by the ground-truth hand–object segmentation: kept when
  ``1 − SSIM(I ⊙ M_gt, Ĩ_ho) <= t_SSIM = 0.25``. SSIM is scikit-image's (Wang et al. 2004, the
  7×7 window of its default), on RGB in [0, 1].

Units (the paper gives none for t_dist and t_pen; chosen so that the paper's numbers separate good
from bad poses on this data, see the measurements in README "Pseudo-label filters"):

- L_Cham in **dm²**. Its object term averages over *all* object vertices, most of them far from
  the hand (the far side of a bottle is ~6 cm away), and its hand term over all hand vertices
  (the back of the hand, the wrist), so even ground-truth grasps of the HO-3D-like world measure
  0.30 / 0.63 / 0.95 dm² (10th / 50th / 90th percentile, 10-20 cm² per term). In cm² the paper's
  0.7 would reject every grasp; in dm² (70 cm²) it rejects hands far from the object, but it
  also rejects large objects' grasps: on this data it keeps about half of the ground-truth and
  half of the estimated poses, a weak filter (the paper, too, finds the geometric filters matter
  least, Table 5).
- L_SDF in **cm**, summed over object vertices (objects are subdivided to 1 cm edges, so a vertex
  stands for about 1 cm² of surface): 6 cm is, e.g., twenty vertices 3 mm deep, gross
  interpenetration. Ground-truth grasps (which may press up to 4 mm into the object by
  construction) sum to 0.03 cm at the median and 1.1 cm at the 90th percentile and all pass;
  in mm the paper's 6 would already reject more than one ground-truth grasp in ten.

The renderer colours each part with the mean colour of the input image's pixels of that part
(under the ground-truth mask), so SSIM compares silhouettes and shading rather than albedo the
renderer cannot know; the comparison is on the bounding box of both masks (padded), since on the
full frame (``ssim_crop=False``) the black background both images share makes every pose look
similar (measured by ``python -m bench.studies.filter_stats``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np
import torch
import trimesh
from scipy.spatial import cKDTree
from skimage.metrics import structural_similarity

from backbones.registry import Registry
from s2contact.data.sample import HAND, OBJECT, Sample
from s2contact.geometry.render import RenderConfig, join_meshes, render
from s2contact.geometry.sdf import signed_distance

M2_TO_DM2 = 100.0
M_TO_CM = 100.0
SSIM_PAD = 4  # pixels around the masks' bounding box


@dataclass(frozen=True)
class FilterConfig:
    """Which filters run and their thresholds (the paper's values, units in the module docstring)."""

    chamfer: bool = True
    t_dist: float = 0.7  # dm²
    penetration: bool = True
    t_pen: float = 6.0  # cm, summed over object vertices
    ssim: bool = True
    t_ssim: float = 0.25  # 1 − SSIM
    ssim_crop: bool = True  # compare on both masks' bounding box (False: the whole frame, as the paper's formula reads)


@dataclass(frozen=True)
class PoseCandidate:
    """A refined hand–object pose to judge, in the sample (camera) frame."""

    sample: Sample  # the unlabelled frame: image, ground-truth mask, camera, object faces
    hand_verts: np.ndarray  # (778, 3) refined hand
    hand_faces: np.ndarray  # (F, 3) closed hand faces
    obj_verts: np.ndarray  # (V, 3) refined object


def chamfer_distance(a: np.ndarray, b: np.ndarray) -> float:
    """The paper's L_Cham of point sets (N, 3) and (M, 3): mean squared nearest distance both ways (m²)."""
    d_ab, _ = cKDTree(b).query(a)
    d_ba, _ = cKDTree(a).query(b)
    return float(np.mean(d_ab**2) + np.mean(d_ba**2))


def object_penetration(obj_verts: np.ndarray, hand_verts: np.ndarray, hand_faces: np.ndarray) -> float:
    """L_SDF: Σ −min(SDF_hand(v), 0) over object vertices (m), SDF of the closed hand mesh."""
    sdf = signed_distance(obj_verts, trimesh.Trimesh(hand_verts, hand_faces, process=False))
    return float(np.maximum(-sdf, 0.0).sum())


def render_candidate(c: PoseCandidate) -> tuple[np.ndarray, np.ndarray]:
    """(RGB (H, W, 3) float in [0, 1], part mask (H, W)) of the refined pose, each part in the mean
    colour of its ground-truth pixels in the input image (grey where a part is not visible)."""
    s = c.sample
    image = s.image.astype(np.float32) / 255.0
    colors = [image[s.mask == part].mean(0) if (s.mask == part).any() else np.full(3, 0.5) for part in (HAND, OBJECT)]
    verts, faces, labels = join_meshes(
        [
            (torch.as_tensor(c.hand_verts, dtype=torch.float32)[None], torch.as_tensor(c.hand_faces), HAND),
            (torch.as_tensor(c.obj_verts, dtype=torch.float32)[None], torch.as_tensor(s.obj_faces), OBJECT),
        ]
    )
    shot = render(
        verts,
        faces,
        torch.tensor(s.camera.K),
        s.camera.width,
        s.camera.height,
        labels,
        torch.as_tensor(np.stack(colors), dtype=torch.float32),
        RenderConfig(),
    )
    return shot.rgb[0].numpy(), shot.mask[0].numpy()


def ssim_loss(c: PoseCandidate, crop: bool = True) -> float:
    """1 − SSIM between the masked input image and the rendering, on both masks' bounding box
    (`crop`) or the whole frame."""
    s = c.sample
    if s.image is None or s.mask is None or s.camera is None:
        raise ValueError(f"sample {s.meta.get('id')!r}: the SSIM filter needs an image, a ground-truth mask and a camera")
    rgb, mask = render_candidate(c)
    masked = s.image.astype(np.float32) / 255.0 * (s.mask > 0)[..., None]
    rows, cols = np.nonzero((s.mask > 0) | (mask > 0))
    if not crop:
        rows, cols = np.array([0, mask.shape[0] - 1]), np.array([0, mask.shape[1] - 1])
    if len(rows) == 0:
        return 0.0  # nothing in either image: identical
    h, w = mask.shape
    side = 7  # SSIM's window: the crop is at least this large
    r0, r1 = _span(rows.min(), rows.max(), h, side)
    c0, c1 = _span(cols.min(), cols.max(), w, side)
    ssim = structural_similarity(masked[r0:r1, c0:c1], rgb[r0:r1, c0:c1], channel_axis=2, data_range=1.0)
    return float(1.0 - ssim)


def _span(lo: int, hi: int, size: int, least: int) -> tuple[int, int]:
    """[lo − pad, hi + pad] clipped to the image, widened to at least `least` pixels."""
    a, b = max(lo - SSIM_PAD, 0), min(hi + 1 + SSIM_PAD, size)
    while b - a < least:
        a, b = max(a - 1, 0), min(b + 1, size)
    return a, b


@dataclass(frozen=True)
class Filter:
    """One filter: its score of a candidate (in the threshold's unit) and the config fields it uses."""

    name: str
    score: Callable[[PoseCandidate, FilterConfig], float]
    enabled: str  # FilterConfig field switching it
    threshold: str  # FilterConfig field of its threshold
    unit: str


FILTERS: Registry[Filter] = Registry(
    "filter",
    {
        f.name: f
        for f in (
            Filter("chamfer", lambda c, cfg: chamfer_distance(c.obj_verts, c.hand_verts) * M2_TO_DM2, "chamfer", "t_dist", "dm²"),
            Filter(
                "penetration",
                lambda c, cfg: object_penetration(c.obj_verts, c.hand_verts, c.hand_faces) * M_TO_CM,
                "penetration",
                "t_pen",
                "cm",
            ),
            Filter("ssim", lambda c, cfg: ssim_loss(c, cfg.ssim_crop), "ssim", "t_ssim", "1 − SSIM"),
        )
    },
)


@dataclass(frozen=True)
class Verdict:
    """Scores of the enabled filters, the ones that rejected, and whether the candidate is kept."""

    scores: dict[str, float]
    rejected_by: tuple[str, ...]

    @property
    def accepted(self) -> bool:
        return not self.rejected_by


def filter_scores(c: PoseCandidate, cfg: FilterConfig = FilterConfig(), names: Sequence[str] | None = None) -> dict[str, float]:
    """The score of each filter in `names` (None: every filter, enabled or not) on `c`, in its
    threshold's unit; `cfg` gives the scoring options (``ssim_crop``)."""
    return {name: FILTERS[name].score(c, cfg) for name in (FILTERS if names is None else names)}


def verdict(scores: Mapping[str, float], cfg: FilterConfig = FilterConfig()) -> Verdict:
    """`cfg`'s verdict on a candidate whose filter `scores` are known: the enabled filters' scores
    and those above their thresholds. ValueError when an enabled filter has no score."""
    missing = [f.name for f in FILTERS.values() if getattr(cfg, f.enabled) and f.name not in scores]
    if missing:
        raise ValueError(f"no score of the enabled filter(s) {', '.join(missing)} to judge the candidate by")
    kept = {f.name: float(scores[f.name]) for f in FILTERS.values() if getattr(cfg, f.enabled)}
    return Verdict(kept, tuple(name for name, v in kept.items() if v > getattr(cfg, FILTERS[name].threshold)))


def judge(c: PoseCandidate, cfg: FilterConfig = FilterConfig()) -> Verdict:
    """Run every enabled filter on `c` (each is scored even when an earlier one rejected, so the
    per-filter rejection counts of an epoch are each filter's own)."""
    return verdict(filter_scores(c, cfg, [f.name for f in FILTERS.values() if getattr(cfg, f.enabled)]), cfg)


def calibrated(cfg: FilterConfig, scores: Mapping[str, Sequence[float]], keep: float = 0.5) -> FilterConfig:
    """`cfg` with each enabled filter's threshold placed on refined candidates: a threshold that keeps
    fewer than the share `keep` of the candidates' `scores` (filter name → one score per candidate,
    in the threshold's unit) is raised to their `keep`-quantile; one that keeps more stays as it is.

    Why: the paper's thresholds are constants of its data; where one rejects nearly every candidate
    of this world (L_SDF and SSIM on the teacher's refined HO-3D-like frames), it no longer filters
    but stops the stage. Placed at the median, a filter rejects the worse half by its own measure.
    """
    if not 0.0 < keep <= 1.0:
        raise ValueError(f"keep must lie in (0, 1], got {keep}")
    changes = {}
    for f in FILTERS.values():
        if not getattr(cfg, f.enabled):
            continue
        if f.name not in scores or len(scores[f.name]) == 0:
            raise ValueError(f"no scores of the enabled filter {f.name!r} to calibrate its threshold {f.threshold} on")
        v = np.asarray(scores[f.name], dtype=np.float64)
        if np.mean(v <= getattr(cfg, f.threshold)) < keep:
            changes[f.threshold] = float(np.quantile(v, keep, method="inverted_cdf"))
    return replace(cfg, **changes)
