"""The hand-model contract: batched, differentiable (pose, shape, translation) -> mesh and joints."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

HAND_VERTICES = 778
HAND_FACES = 1538
# MANO's 16 joints + 5 fingertips (thumb, index, middle, ring, little) -> OpenPose order
MANO_TO_OPENPOSE = (0, 13, 14, 15, 16, 1, 2, 3, 17, 4, 5, 6, 18, 10, 11, 12, 19, 7, 8, 9, 20)
HAND_JOINTS = len(MANO_TO_OPENPOSE)  # 21


@dataclass
class HandOutput:
    vertices: torch.Tensor  # (B, 778, 3) metres
    joints: torch.Tensor  # (B, 21, 3) OpenPose order


class HandModel(nn.Module):
    """``hand(global_orient (B, 3), pose (B, P), betas (B, 10), transl (B, 3)) -> HandOutput``.

    `pose` is 45 axis-angle values or `ncomps` PCA coefficients; `faces` (1538, 3) is the open mesh
    and `closed_faces` adds the wrist cap for inside/outside tests.
    """

    faces: torch.Tensor
    closed_faces: torch.Tensor
    ncomps: int | None


def cap_boundary(faces: np.ndarray) -> np.ndarray:
    """Faces that close the single boundary loop of an oriented mesh, as a fan (L − 2 triangles).

    The loop is followed against the direction its edges have in their one face, so the cap is
    oriented like the rest of the surface. A mesh with no boundary, or more than one, raises.
    """
    directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    edge_set = {tuple(e) for e in directed.tolist()}
    boundary = [(a, b) for a, b in directed.tolist() if (b, a) not in edge_set]
    if not boundary:
        raise ValueError("cap_boundary: the mesh has no boundary to close")
    nxt = {b: a for a, b in boundary}  # reverse direction: walk b -> a
    if len(nxt) != len(boundary):
        raise ValueError("cap_boundary: the boundary is not a simple loop")
    start = boundary[0][1]
    loop = [start]
    while (v := nxt[loop[-1]]) != start:
        loop.append(v)
        if len(loop) > len(boundary):
            raise ValueError("cap_boundary: the boundary is not a simple loop")
    if len(loop) != len(boundary):
        raise ValueError(f"cap_boundary: the mesh has more than one boundary loop ({len(boundary)} boundary edges, first loop {len(loop)})")
    return np.array([(loop[0], loop[i], loop[i + 1]) for i in range(1, len(loop) - 1)], dtype=np.int64)
