"""Contact labels computed from geometry at the true pose.

- Object contact shaped like ContactPose's thermal maps: a thermal reading of every object vertex
  (ambient, heat falling off with the distance to the hand surface, reading noise), quantised to
  an 8-bit "red channel" and normalised the way ContactPose's is (smallest non-zero -> 0.05,
  largest -> 0.95, zeros stay zero); `ThermalConfig`.
- Hand contact from the capsule model of ContactOpt (`s2contact.geometry.contact.capsule_contact`) against
  densely sampled object surface points, as ContactOpt labels ContactPose hands.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch
import trimesh
from scipy.spatial import cKDTree

from s2contact.geometry.contact import Capsule, capsule_contact, normalize_thermal

CM2_PER_M2 = 1e4


@dataclass(frozen=True)
class ThermalConfig:
    """The thermal-like object contact, as a raw thermal reading normalised the way ContactPose's is.

    Each object vertex at distance d from the hand surface gets the heat ``1`` for d <= `plateau`,
    falling off beyond it (`falloff`: ``exp(-(d - plateau) / length)`` or ``exp(-(d - plateau)² /
    2 length²)``) and zero beyond `cutoff` (m). `reference` says which vertices are read: "scanned",
    as in ContactPose, reads every vertex as ambient + heat + Gaussian noise of std `ambient_noise`
    (relative to the contact heat), so the sigmoid's 0.05 end is the coldest scanned vertex;
    "touched" (world v1) reads only the heated vertices and leaves the rest at zero. Readings are
    quantised to `levels` steps like an 8-bit colour channel. The defaults are calibrated on
    ContactPose's object-contact histogram (docs/world.md, ``python -m bench.studies.thermal_fit``).
    """

    falloff: Literal["exponential", "gaussian"] = "exponential"
    length: float = 0.010
    plateau: float = 0.003
    cutoff: float = math.inf
    ambient_noise: float = 0.035
    reference: Literal["scanned", "touched"] = "scanned"
    levels: int = 255
    samples_per_face: int = 6

    def __post_init__(self) -> None:
        if self.falloff not in FALLOFFS or self.reference not in ("scanned", "touched"):
            raise ValueError(f"ThermalConfig: falloff must be one of {', '.join(FALLOFFS)} and reference scanned or touched")
        if not (self.length > 0 and self.plateau >= 0 and self.cutoff > 0 and self.ambient_noise >= 0 and self.levels >= 1):
            raise ValueError(f"ThermalConfig needs length, cutoff > 0 and plateau, ambient_noise >= 0, got {self}")

    def heat(self, d: np.ndarray) -> np.ndarray:
        """Heat in [0, 1] at distances `d` (m) from the hand surface."""
        x = np.maximum(d - self.plateau, 0.0) / self.length
        return np.where(d < self.cutoff, FALLOFFS[self.falloff](x), 0.0)


FALLOFFS = {"exponential": lambda x: np.exp(-x), "gaussian": lambda x: np.exp(-0.5 * x**2)}
# world v1's labels: a 4 mm Gaussian cut at 12 mm, only touched vertices read
V1_THERMAL = ThermalConfig(falloff="gaussian", length=0.004, plateau=0.0, cutoff=0.012, ambient_noise=0.0, reference="touched")


def _barycentric(per_face: int) -> torch.Tensor:
    """(per_face, 3) fixed barycentric coordinates spread over a triangle (a low-discrepancy set)."""
    i = torch.arange(per_face, dtype=torch.float64) + 0.5
    u, v = (i / per_face), (i * 0.6180339887498949) % 1.0
    flip = u + v > 1
    u, v = torch.where(flip, 1 - u, u), torch.where(flip, 1 - v, v)
    return torch.stack([1 - u - v, u, v], 1).float()


def surface_points(verts: torch.Tensor, faces: torch.Tensor, per_face: int = 6) -> torch.Tensor:
    """(B, V + F·per_face, 3): the vertices plus fixed barycentric samples of every face of
    meshes `verts` (B, V, 3), so distances to the surface are accurate to a fraction of an edge."""
    w = _barycentric(per_face).to(verts)
    tri = verts[:, faces]  # (B, F, 3, 3)
    inner = torch.einsum("sk,bfkc->bfsc", w, tri).reshape(verts.shape[0], -1, 3)
    return torch.cat([verts, inner], 1)


def object_contact(
    obj_verts: np.ndarray,
    hand_verts: np.ndarray,
    hand_faces: np.ndarray,
    cfg: ThermalConfig = ThermalConfig(),
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """Thermal-like contact (V,) in [0, 1] of object vertices `obj_verts` (V, 3) touched by the
    hand mesh (`hand_verts` (778, 3), `hand_faces`); `rng` draws the reading noise (required when
    `cfg.ambient_noise` > 0, so labels are reproducible)."""
    return thermal_reading(surface_distance(obj_verts, hand_verts, hand_faces, cfg.samples_per_face, cfg.cutoff), cfg, rng)


def surface_distance(
    obj_verts: np.ndarray, hand_verts: np.ndarray, hand_faces: np.ndarray, per_face: int = 6, cutoff: float = math.inf
) -> np.ndarray:
    """Distance (V,) (m) of each object vertex to the hand surface (its vertices and `per_face`
    samples of each face), inf at `cutoff` or beyond."""
    dense = surface_points(torch.as_tensor(hand_verts[None], dtype=torch.float32), torch.as_tensor(hand_faces), per_face)[0]
    return cKDTree(dense.numpy()).query(obj_verts, distance_upper_bound=cutoff)[0]


def thermal_reading(d: np.ndarray, cfg: ThermalConfig, rng: np.random.Generator | None = None) -> np.ndarray:
    """Normalised thermal contact (V,) of vertices at distances `d` (m) from the hand (`object_contact`)."""
    heat = cfg.heat(d)  # inf beyond the cutoff: no heat
    if cfg.reference == "touched":
        red = np.round(heat * cfg.levels)
    else:
        if cfg.ambient_noise > 0 and rng is None:
            raise ValueError("object_contact: thermal noise needs an rng (a seeded numpy Generator)")
        noise = cfg.ambient_noise * rng.standard_normal(len(heat)) if cfg.ambient_noise > 0 else 0.0
        raw = np.maximum(1.0 + heat + noise, 0.0)  # ambient 1: as warm again as contact
        red = np.maximum(np.round(raw / raw.max() * cfg.levels), 1.0)  # every vertex scanned: none reads 0
    return normalize_thermal(torch.as_tensor(red)).numpy().astype(np.float32)


def object_surface(mesh: trimesh.Trimesh, count: int = 20000, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(points (count, 3), unit normals) sampled uniformly by area, deterministic in `seed`."""
    points, face = trimesh.sample.sample_surface(mesh, count, seed=seed)
    return points.astype(np.float32), mesh.face_normals[face].astype(np.float32)


def hand_contact(hand_verts: np.ndarray, surface: tuple[np.ndarray, np.ndarray], capsule: Capsule = Capsule()) -> np.ndarray:
    """Capsule-model contact (778,) of hand vertices against object surface points and normals."""
    pts, nrm = (torch.as_tensor(a[None]) for a in surface)
    return capsule_contact(torch.as_tensor(hand_verts[None], dtype=torch.float32), pts, nrm, capsule)[0].numpy()


def contact_area(mesh: trimesh.Trimesh, touching: np.ndarray) -> float:
    """Surface area (cm²) of the object around the vertices flagged `touching` (V,) bool: each vertex
    owns a third of the area of its faces."""
    vertex_area = np.zeros(len(mesh.vertices))
    np.add.at(vertex_area, mesh.faces.ravel(), np.repeat(mesh.area_faces / 3, 3))
    return float(vertex_area[touching].sum() * CM2_PER_M2)
