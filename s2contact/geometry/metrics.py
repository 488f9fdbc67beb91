"""Evaluation metrics, as plain functions on arrays or trimesh meshes in metres.

- Hand joint / mesh error (mm): mean Euclidean error per sample, unaligned (ContactOpt) or after
  Procrustes alignment (S2Contact reports aligned).
- ADD-0.1D (%): share of samples whose mean object-vertex error is below 10 % of the diameter.
- Intersection volume (cm³, ObMan convention): voxel centres at `pitch` (0.5 cm) inside both meshes,
  the hand closed at the wrist, times pitch³.
- Contact coverage (%): the share of hand vertices whose distance to the object surface is at most
  2 mm, on either side. That is |signed distance| <= 2 mm: touching, hovering up to 2 mm, or
  penetrating up to 2 mm; deeper penetration does not count as contact.
- Contact precision / recall / F1 of binarised contact maps (value >= threshold is "in contact").
"""

from __future__ import annotations

import numpy as np
import trimesh

from s2contact.geometry.sdf import surface_distance

M_TO_MM = 1000.0
M3_TO_CM3 = 1e6


def procrustes_align(pred: np.ndarray, target: np.ndarray) -> np.ndarray:
    """`pred` (N, 3) or (B, N, 3) moved by the similarity transform (scale, rotation, translation)
    that best fits it to `target` in the least-squares sense (Umeyama, reflections excluded)."""
    pred, target = np.asarray(pred, dtype=np.float64), np.asarray(target, dtype=np.float64)
    if pred.shape != target.shape or pred.shape[-1] != 3:
        raise ValueError(f"procrustes_align: pred {pred.shape} and target {target.shape} must both be (..., N, 3)")
    single = pred.ndim == 2
    p, t = (pred[None], target[None]) if single else (pred, target)
    mp, mt = p.mean(1, keepdims=True), t.mean(1, keepdims=True)
    p0, t0 = p - mp, t - mt
    u, s, vt = np.linalg.svd(np.einsum("bni,bnj->bij", p0, t0))
    d = np.sign(np.linalg.det(np.einsum("bij,bjk->bik", u, vt)))
    s[:, -1] *= d
    u[:, :, -1] *= d[:, None]
    rot = np.einsum("bij,bjk->bik", u, vt)  # p0 @ rot ~ t0
    scale = s.sum(1) / np.square(p0).sum((1, 2))
    out = scale[:, None, None] * p0 @ rot + mt
    return out[0] if single else out


def point_error_mm(pred: np.ndarray, target: np.ndarray, aligned: bool = False) -> np.ndarray:
    """Mean Euclidean error (mm) per sample of (B, N, 3) point sets: joints or mesh vertices."""
    pred, target = np.asarray(pred, dtype=np.float64), np.asarray(target, dtype=np.float64)
    if aligned:
        pred = procrustes_align(pred, target)
    return np.linalg.norm(pred - target, axis=-1).mean(-1) * M_TO_MM


def joint_error_mm(pred_joints: np.ndarray, gt_joints: np.ndarray, aligned: bool = True) -> np.ndarray:
    """Hand joint error (mm) per sample, (B, 21, 3) in metres; Procrustes-aligned by default."""
    return point_error_mm(pred_joints, gt_joints, aligned)


def mesh_error_mm(pred_verts: np.ndarray, gt_verts: np.ndarray, aligned: bool = True) -> np.ndarray:
    """Hand mesh (vertex) error (mm) per sample, (B, 778, 3) in metres; aligned by default."""
    return point_error_mm(pred_verts, gt_verts, aligned)


def add_01d(pred_verts: np.ndarray, gt_verts: np.ndarray, diameter: float | np.ndarray) -> float:
    """ADD-0.1D (%) over samples (B, V, 3): mean vertex error below 0.1 × object diameter."""
    err = np.linalg.norm(np.asarray(pred_verts) - np.asarray(gt_verts), axis=-1).mean(-1)
    return float(np.mean(err < 0.1 * np.asarray(diameter)) * 100.0)


def intersection_volume(mesh_a: trimesh.Trimesh, mesh_b: trimesh.Trimesh, pitch: float = 0.005) -> float:
    """Volume (cm³) inside both watertight meshes, from voxel centres at `pitch` metres."""
    for name, m in (("mesh_a", mesh_a), ("mesh_b", mesh_b)):
        if not m.is_watertight:
            raise ValueError(f"intersection_volume: {name} is not watertight (close the hand at the wrist)")
    lo = np.maximum(mesh_a.bounds[0], mesh_b.bounds[0])
    hi = np.minimum(mesh_a.bounds[1], mesh_b.bounds[1])
    if np.any(hi <= lo):
        return 0.0
    start = np.floor(lo / pitch) * pitch + pitch / 2  # a fixed world grid: results do not depend on bounds
    axes = [np.arange(s, h, pitch) for s, h in zip(start, hi)]
    centres = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    centres = centres[np.all(centres >= lo, axis=1)]
    if len(centres) == 0:
        return 0.0
    inside = _contains(mesh_a, centres)
    inside[inside] = _contains(mesh_b, centres[inside])
    return float(inside.sum() * pitch**3 * M3_TO_CM3)


def _contains(mesh: trimesh.Trimesh, points: np.ndarray, chunk: int = 2048) -> np.ndarray:
    """trimesh's ray-parity inside test, in chunks. With embreex installed (a dependency on x86-64)
    trimesh casts the rays with Embree: 62,500 points against a 5k-face sphere in 0.1 s. Its
    pure-NumPy fallback takes about 30 s for that and memory growing with rays × candidate
    triangles (24 GB was exhausted unchunked), hence the chunks."""
    return np.concatenate([np.zeros(0, bool)] + [mesh.contains(points[i : i + chunk]) for i in range(0, len(points), chunk)])


def contact_coverage(hand_verts: np.ndarray, obj_mesh: trimesh.Trimesh, threshold: float = 0.002) -> float:
    """Contact coverage (%): hand vertices (V, 3) within `threshold` metres of the object surface."""
    return float(np.mean(surface_distance(hand_verts, obj_mesh) <= threshold) * 100.0)


def contact_prf(pred: np.ndarray, target: np.ndarray, threshold: float = 0.5) -> tuple[float, float, float]:
    """Precision, recall and F1 of contact maps in [0, 1], a point being in contact at >= `threshold`.

    An empty prediction has precision 1 and an empty target recall 1 (nothing was missed or invented).
    """
    p, t = np.asarray(pred) >= threshold, np.asarray(target) >= threshold
    tp = float(np.sum(p & t))
    precision = tp / p.sum() if p.any() else 1.0
    recall = tp / t.sum() if t.any() else 1.0
    f1 = 2 * precision * recall / (precision + recall) if precision + recall > 0 else 0.0
    return precision, recall, f1
