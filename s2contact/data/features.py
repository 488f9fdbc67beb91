"""The network input: hand vertices + object surface points with 25 features (ContactOpt convention).

Per point, in this order: (1) 1 for hand, 0 for object; (2) (point − centroid of the other entity)
· own normal; (3) distance to the nearest point of the other entity (hand points look among the
sampled object points); (4) that nearest-point vector · own normal; (5–25) distance to each of
the 21 hand joints. Positions are given in the contact frame: origin at the object centroid, +X
towards the hand centroid, then optionally a random rotation about X.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from backbones.ops import gather_points, knn

NUM_FEATURES = 25


@dataclass(frozen=True)
class FeatureConfig:
    """`random_rotation`: a random rotation about X (ContactOpt applies it in training and test);
    `object_jitter`: std (m) of Gaussian noise on object points, 0.5 mm in training, 0 otherwise."""

    random_rotation: bool = True
    object_jitter: float = 0.0


def vertex_normals(verts: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """Area-weighted unit vertex normals (B, V, 3) of meshes `verts` (B, V, 3) with `faces` (F, 3)."""
    tri = verts[:, faces]  # (B, F, 3, 3)
    face_n = torch.cross(tri[:, :, 1] - tri[:, :, 0], tri[:, :, 2] - tri[:, :, 0], dim=-1)
    normals = torch.zeros_like(verts)
    for corner in range(3):
        normals = normals.index_add(1, faces[:, corner], face_n)
    return F.normalize(normals, dim=-1)


def contact_frame(
    hand_verts: torch.Tensor, obj_points: torch.Tensor, generator: torch.Generator | None, random_rotation: bool
) -> tuple[torch.Tensor, torch.Tensor]:
    """Rotation (B, 3, 3) and origin (B, 3): x_frame = (x − origin) @ R.

    The origin is the object centroid and R's first column points to the hand centroid; with
    `random_rotation`, the frame is turned about that axis by an angle uniform in [0, 2π).
    """
    origin = obj_points.mean(1)
    x = F.normalize(hand_verts.mean(1) - origin, dim=-1)
    helper = torch.where(x[:, :1].abs() < 0.9, torch.tensor([1.0, 0, 0]), torch.tensor([0, 1.0, 0])).to(x)
    y = F.normalize(torch.cross(helper, x, dim=-1), dim=-1)
    if random_rotation:
        angle = torch.rand(x.shape[0], 1, generator=generator).to(x) * (2 * math.pi)
        z0 = torch.cross(x, y, dim=-1)
        y = y * angle.cos() + z0 * angle.sin()
    z = torch.cross(x, y, dim=-1)
    return torch.stack([x, y, z], dim=-1), origin


def _side(points: torch.Tensor, normals: torch.Tensor, other: torch.Tensor) -> torch.Tensor:
    """Features 2–4 of `points` (B, N, 3) with unit `normals` against the `other` entity's points."""
    to_centroid = ((points - other.mean(1, keepdim=True)) * normals).sum(-1)
    _, idx = knn(points, other, 1)
    to_nearest = gather_points(other, idx[..., 0]) - points  # differentiable, unlike knn's distances
    along = (to_nearest * normals).sum(-1)
    return torch.stack([to_centroid, to_nearest.norm(dim=-1), along], -1)


def build_features(
    hand_verts: torch.Tensor,
    hand_normals: torch.Tensor,
    hand_joints: torch.Tensor,
    obj_points: torch.Tensor,
    obj_normals: torch.Tensor,
    cfg: FeatureConfig = FeatureConfig(),
    generator: torch.Generator | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """(pos (B, 778 + M, 3) in the contact frame, feat (B, 778 + M, 25)), hand points first.

    Inputs in any common frame (metres): hand vertices/normals (B, 778, 3), joints (B, 21, 3),
    object surface points/normals (B, M, 3). Features are rigid-motion invariant; positions are not.
    """
    if hand_joints.shape[1:] != (21, 3):
        raise ValueError(f"hand_joints must be (B, 21, 3), got {tuple(hand_joints.shape)}")
    if cfg.object_jitter > 0:
        noise = torch.randn(obj_points.shape, generator=generator).to(obj_points)
        obj_points = obj_points + cfg.object_jitter * noise
    obj_normals = F.normalize(obj_normals, dim=-1)
    hand_normals = F.normalize(hand_normals, dim=-1)
    points = torch.cat([hand_verts, obj_points], 1)
    flag = torch.cat([torch.ones_like(hand_verts[..., :1]), torch.zeros_like(obj_points[..., :1])], 1)
    geometric = torch.cat([_side(hand_verts, hand_normals, obj_points), _side(obj_points, obj_normals, hand_verts)], 1)
    # (B, N, 21) from the differences: cdist's default matrix-multiply form cancels near the joints
    # (points within 1 mm of a joint, 1 m from the origin: up to 0.49 mm off) and, measured here,
    # rounds differently in some processes on identical inputs (6 of 54 fresh processes here)
    joint_dist = torch.cdist(points, hand_joints, compute_mode="donot_use_mm_for_euclid_dist")
    rot, origin = contact_frame(hand_verts, obj_points, generator, cfg.random_rotation)
    pos = (points - origin.unsqueeze(1)) @ rot
    return pos, torch.cat([flag, geometric, joint_dist], -1)
