"""Signed distance to a watertight mesh (negative inside): exact on points, and a grid for fast,
batched, differentiable lookups (grasp search, penetration tests).

Exact distances come from point-cloud-utils (`signed_distance_to_mesh`, a maintained C++
implementation); the grid samples them once per object and interpolates trilinearly in torch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import point_cloud_utils as pcu
import torch
import torch.nn.functional as F
import trimesh


def _queries(points: np.ndarray, mesh: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`points` (N, 3) as point-cloud-utils takes them, a single one asked twice (it mishandles a
    single query: keep the first answer), and the mesh's vertices and faces."""
    points = np.ascontiguousarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must be (N, 3), got {points.shape}")
    asked = np.repeat(points, 2, axis=0) if len(points) == 1 else points
    return asked, np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int32)


def surface_distance(points: np.ndarray, mesh: trimesh.Trimesh) -> np.ndarray:
    """Exact distance (N,) of `points` (N, 3) to the closest point on `mesh`'s surface (metres).

    point-cloud-utils' `closest_points_on_mesh` (an AABB tree): on the HO-3D-like evaluation's
    hands and objects it is 16× faster than `trimesh.proximity.closest_point`, whose candidate
    faces sometimes miss the closest one (its distances were up to 16 µm too long, never shorter).
    """
    asked, v, f = _queries(points, mesh)
    if len(asked) == 0:
        return np.zeros(0)
    return np.asarray(pcu.closest_points_on_mesh(asked, v, f)[0])[: len(points)]


def signed_distance(points: np.ndarray, mesh: trimesh.Trimesh) -> np.ndarray:
    """Exact signed distance (N,) of `points` (N, 3) to `mesh`, negative inside (metres).

    The magnitude is `surface_distance`'s (exact); the sign comes from `signed_distance_to_mesh`,
    whose magnitude is only approximate.
    """
    asked, v, f = _queries(points, mesh)
    if len(asked) == 0:
        return np.zeros(0)
    sign = np.asarray(pcu.signed_distance_to_mesh(asked, v, f)[0])
    dist = np.asarray(pcu.closest_points_on_mesh(asked, v, f)[0])
    return np.where(sign < 0, -dist, dist)[: len(points)]


@dataclass
class SDFGrid:
    """Signed distance sampled on a regular grid: `values` (X, Y, Z) at ``origin + pitch·index``.

    Lookups outside the grid return the nearest boundary value (at least `margin` from the
    surface), which is all the grasp search needs: "far away".
    """

    origin: torch.Tensor  # (3,)
    pitch: float
    values: torch.Tensor  # (X, Y, Z)

    @classmethod
    def from_mesh(cls, mesh: trimesh.Trimesh, pitch: float = 0.0025, margin: float = 0.05) -> SDFGrid:
        lo, hi = mesh.bounds[0] - margin, mesh.bounds[1] + margin
        axes = [np.arange(a, b + pitch, pitch) for a, b in zip(lo, hi)]
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1)
        values = signed_distance(grid.reshape(-1, 3), mesh).reshape(grid.shape[:3])
        return cls(torch.as_tensor(lo, dtype=torch.float32), pitch, torch.as_tensor(values, dtype=torch.float32))

    def to(self, device: torch.device | str) -> SDFGrid:
        return SDFGrid(self.origin.to(device), self.pitch, self.values.to(device))

    def __call__(self, points: torch.Tensor) -> torch.Tensor:
        """Signed distance (...) at `points` (..., 3), trilinear, differentiable in `points`."""
        size = torch.tensor(self.values.shape, dtype=points.dtype, device=points.device)
        coords = (points - self.origin.to(points)) / self.pitch / (size - 1) * 2 - 1  # [-1, 1] per axis
        flat = coords.reshape(1, -1, 1, 1, 3).flip(-1)  # grid_sample wants (x=W, y=H, z=D) = (Z, Y, X)
        out = F.grid_sample(self.values.to(points)[None, None], flat, mode="bilinear", padding_mode="border", align_corners=True)
        return out.reshape(points.shape[:-1])
