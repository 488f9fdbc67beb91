"""Linear blend skinning shared by every hand model (MANO's and the synthetic hand's data).

A model is data: rest vertices and joints with linear shape directions, skinning weights over 16
joints, the kinematic tree, an optional PCA pose space and, for models whose joints rotate about
anatomical axes, a rest frame per joint in which its axis-angle is expressed (MANO's frames are the
identity). `forward` is batched and differentiable in every input.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from .base import HAND_VERTICES, MANO_TO_OPENPOSE, HandModel, HandOutput, cap_boundary

NUM_JOINTS = 16


def rodrigues(aa: torch.Tensor) -> torch.Tensor:
    """Axis-angle (..., 3) -> rotation matrices (..., 3, 3), smooth at zero."""
    angle = aa.norm(dim=-1, keepdim=True).clamp_min(1e-8)
    axis = aa / angle
    x, y, z = axis.unbind(-1)
    zero = torch.zeros_like(x)
    K = torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], -1).view(*aa.shape[:-1], 3, 3)
    s, c = angle.sin().unsqueeze(-1), angle.cos().unsqueeze(-1)
    eye = torch.eye(3, dtype=aa.dtype, device=aa.device)
    return eye + s * K + (1 - c) * (K @ K)


def _f32(a: np.ndarray) -> torch.Tensor:
    return torch.as_tensor(np.asarray(a, dtype=np.float32))


class SkinnedHand(HandModel):
    """``hand(global_orient (B,3), pose (B,P), betas (B,10), transl (B,3)) -> HandOutput``.

    The global rotation turns the hand about the root joint, then `transl` moves it (MANO's
    convention). `pose` is `ncomps` PCA coefficients, or 45 axis-angle values when `ncomps` is None;
    `pose_mean` is added in either case (zeros for a flat mean).
    """

    def __init__(
        self,
        *,
        v_template: np.ndarray,  # (778, 3)
        shapedirs: np.ndarray,  # (778, 3, 10)
        joint_template: np.ndarray,  # (16, 3)
        joint_shapedirs: np.ndarray,  # (16, 3, 10)
        weights: np.ndarray,  # (778, 16)
        parents: list[int],  # root first, -1
        faces: np.ndarray,  # (1538, 3) open at the wrist
        tips: tuple[int, ...],  # fingertip vertices: thumb, index, middle, ring, little
        components: np.ndarray,  # (45, 45) PCA basis, rows are components
        pose_mean: np.ndarray,  # (45,)
        ncomps: int | None,
        posedirs: np.ndarray | None = None,  # (135, 778·3) pose blend shapes
        joint_frames: np.ndarray | None = None,  # (16, 3, 3) rest frame per joint, columns = axes
    ):
        super().__init__()
        if ncomps is not None and not 1 <= ncomps <= components.shape[0]:
            raise ValueError(f"ncomps must be between 1 and {components.shape[0]} (or None for axis-angle), got {ncomps}")
        self.ncomps = ncomps
        self.register_buffer("v_template", _f32(v_template))
        self.register_buffer("shapedirs", _f32(shapedirs))
        self.register_buffer("joint_template", _f32(joint_template))
        self.register_buffer("joint_shapedirs", _f32(joint_shapedirs))
        self.register_buffer("weights", _f32(weights))
        self.register_buffer("components", _f32(components)[: ncomps or 45])
        self.register_buffer("pose_mean", _f32(pose_mean))
        self.register_buffer("posedirs", None if posedirs is None else _f32(posedirs))
        self.register_buffer("joint_frames", None if joint_frames is None else _f32(joint_frames))
        faces = np.asarray(faces, dtype=np.int64)
        self.register_buffer("faces", torch.as_tensor(faces))
        self.register_buffer("closed_faces", torch.as_tensor(np.concatenate([faces, cap_boundary(faces)])))
        self.parents = list(parents)
        self.tips = tuple(tips)

    @property
    def pose_width(self) -> int:
        return self.ncomps or 45

    def articulation(self, pose: torch.Tensor) -> torch.Tensor:
        """(B, P) pose coefficients -> (B, 45) axis-angle of the 15 finger joints."""
        return (pose @ self.components if self.ncomps else pose) + self.pose_mean

    def forward(self, global_orient: torch.Tensor, pose: torch.Tensor, betas: torch.Tensor, transl: torch.Tensor) -> HandOutput:
        B = pose.shape[0]
        width = self.pose_width
        if pose.shape != (B, width) or global_orient.shape != (B, 3) or betas.shape != (B, 10) or transl.shape != (B, 3):
            raise ValueError(
                f"{type(self).__name__} expects global_orient (B, 3), pose (B, {width}), betas (B, 10), transl (B, 3); got "
                f"{tuple(global_orient.shape)}, {tuple(pose.shape)}, {tuple(betas.shape)}, {tuple(transl.shape)}"
            )
        rot = rodrigues(torch.cat([global_orient, self.articulation(pose)], -1).view(B, NUM_JOINTS, 3))
        if self.joint_frames is not None:  # axis-angle about each joint's anatomical axes
            rot = self.joint_frames @ rot @ self.joint_frames.transpose(-1, -2)
        v_shaped = self.v_template + torch.einsum("vck,bk->bvc", self.shapedirs, betas)
        joints = self.joint_template + torch.einsum("jck,bk->bjc", self.joint_shapedirs, betas)  # (B, 16, 3)
        if self.posedirs is not None:
            eye = torch.eye(3, dtype=rot.dtype, device=rot.device)
            v_shaped = v_shaped + ((rot[:, 1:] - eye).reshape(B, 135) @ self.posedirs).view(B, HAND_VERTICES, 3)
        world: list[torch.Tensor] = []
        for j, parent in enumerate(self.parents):
            offset = joints[:, j] - (joints[:, parent] if parent >= 0 else 0)
            local = torch.cat([F.pad(rot[:, j], (0, 0, 0, 1)), F.pad(offset, (0, 1), value=1.0).unsqueeze(-1)], -1)
            world.append(local if parent < 0 else world[parent] @ local)
        G = torch.stack(world, 1)  # (B, 16, 4, 4)
        rest = torch.einsum("bjrc,bjc->bjr", G[..., :3, :3], joints)
        G = torch.cat([G[..., :3, :3], (G[..., :3, 3] - rest).unsqueeze(-1)], -1)  # relative to the rest pose
        T = torch.einsum("vj,bjrc->bvrc", self.weights, G)  # (B, 778, 3, 4)
        verts = (T[..., :3] @ v_shaped.unsqueeze(-1)).squeeze(-1) + T[..., 3] + transl.unsqueeze(1)
        posed_joints = torch.stack([w[:, :3, 3] for w in world], 1) + transl.unsqueeze(1)
        all_joints = torch.cat([posed_joints, verts[:, list(self.tips)]], 1)
        return HandOutput(verts, all_joints[:, list(MANO_TO_OPENPOSE)])
