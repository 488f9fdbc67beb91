"""PointNet++ (Qi et al. 2017) as ContactOpt's DeepContact network: 2 SA + global SA + 3 FP."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import torch
import torch.nn.functional as F
from torch import nn

from .base import PointBackbone
from .head import ContactHeadConfig
from .layers import MLP, LinearBlock, compiled_edge_training, folded_edge_max
from .ops import KNN_METHODS, KNNMethod, ball_query, farthest_point_sample, gather_points, knn_interpolate
from .ops.edge_mlp import edge_mlp_max
from .registry import register_backbone


@dataclass(frozen=True)
class PointNet2Config:
    """ContactOpt's DeepContact settings (docs/reference.md); radii in metres.

    `fps_start="random"` starts each FPS at a random point as torch_cluster does by default (seeded by
    torch's generator); ``"first"`` starts at index 0, deterministic and used by the tests.
    """

    in_features: int = 25
    sa1_ratio: float = 0.2
    sa1_radius: float = 0.1
    sa1_channels: tuple[int, ...] = (64, 64, 128)
    sa2_ratio: float = 0.25
    sa2_radius: float = 0.2
    sa2_channels: tuple[int, ...] = (128, 128, 256)
    max_neighbors: int = 64
    global_channels: tuple[int, ...] = (256, 512, 1024)
    fp3_channels: tuple[int, ...] = (256, 256)
    fp3_k: int = 1
    fp2_channels: tuple[int, ...] = (256, 128)
    fp1_channels: tuple[int, ...] = (128, 128, 128)
    fp_k: int = 3
    fps_start: Literal["random", "first"] = "random"
    knn: KNNMethod = "auto"

    def __post_init__(self) -> None:
        if self.fps_start not in ("random", "first"):
            raise ValueError(f"fps_start must be 'random' or 'first', got {self.fps_start!r}")
        if self.knn not in KNN_METHODS:
            raise ValueError(f"knn must be one of {KNN_METHODS}, got {self.knn!r}")
        for name in ("sa1_ratio", "sa2_ratio"):
            if not 0.0 < getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in (0, 1], got {getattr(self, name)}")
        for name in ("sa1_radius", "sa2_radius"):  # squared inside the ball query: a negative one would pass silently
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be a positive radius in metres, got {getattr(self, name)}")


class SetAbstraction(nn.Module):
    """FPS centres, ball-query groups, ``max_j MLP([x_j, pos_j − pos_i])`` (PyG PointNetConv).

    The first Linear is applied per source point before grouping:
    ``W [x_j, pos_j − pos_i] = W [x_j, pos_j] − W_pos pos_i``, the reference's function and
    parameters with ~`max_neighbors` times fewer multiply-adds in that layer. In CPU training the
    grouped MLP and its max run as compiled passes (`backbones.ops.edge_mlp`).
    """

    def __init__(self, in_features: int, channels: tuple[int, ...], ratio: float, radius: float, max_neighbors: int):
        super().__init__()
        self.ratio, self.radius, self.max_neighbors = ratio, radius, max_neighbors
        self.in_features = in_features
        self.first = LinearBlock(in_features + 3, channels[0])
        self.rest = MLP(channels)

    def forward(self, pos: torch.Tensor, x: torch.Tensor, start: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
        m = math.ceil(self.ratio * pos.shape[1])
        centres = gather_points(pos, farthest_point_sample(pos, m, start))  # (B, m, 3)
        group = ball_query(pos, centres, self.radius, self.max_neighbors)  # (B, m, S)
        w_pos = self.first.linear.weight[:, self.in_features :]
        src = self.first.linear(torch.cat([x, pos], dim=-1))  # (B, N, C1)
        centre = -F.linear(centres, w_pos)  # (B, m, C1): W [x_j, pos_j] + centre is the first Linear of the edge
        if self.rest.folds():
            return centres, folded_edge_max(self.first, self.rest, centre, src, group)
        if compiled_edge_training(x, self.first, self.rest):
            return centres, edge_mlp_max(centre, src, group, self.first.bn, [(b.linear, b.bn) for b in self.rest])
        h = gather_points(src, group) + centre.unsqueeze(2)  # a fresh base for the in-place ReLU
        return centres, self.rest.max_pool(self.first.post(h), dim=2)


class PointNet2(PointBackbone):
    """(B, N, 3) + (B, N, F) -> (B, N, fp1_channels[-1]) per-point features."""

    def __init__(self, cfg: PointNet2Config = PointNet2Config()):
        super().__init__()
        self.cfg = cfg
        self.in_features = cfg.in_features
        self.out_channels = cfg.fp1_channels[-1]
        self.min_points = cfg.fp_k
        c1, c2, cg = cfg.sa1_channels[-1], cfg.sa2_channels[-1], cfg.global_channels[-1]
        self.sa1 = SetAbstraction(cfg.in_features, cfg.sa1_channels, cfg.sa1_ratio, cfg.sa1_radius, cfg.max_neighbors)
        self.sa2 = SetAbstraction(c1, cfg.sa2_channels, cfg.sa2_ratio, cfg.sa2_radius, cfg.max_neighbors)
        self.global_sa = MLP([c2 + 3, *cfg.global_channels])
        self.fp3 = MLP([cg + c2, *cfg.fp3_channels])
        self.fp2 = MLP([cfg.fp3_channels[-1] + c1, *cfg.fp2_channels])
        self.fp1 = MLP([cfg.fp2_channels[-1] + cfg.in_features, *cfg.fp1_channels])

    def _start(self, pos: torch.Tensor) -> torch.Tensor | None:
        if self.cfg.fps_start == "first":
            return None
        return torch.randint(pos.shape[1], (pos.shape[0],)).to(pos.device)

    def forward_features(self, pos: torch.Tensor, feat: torch.Tensor) -> torch.Tensor:
        cfg = self.cfg
        pos1, x1 = self.sa1(pos, feat, self._start(pos))
        pos2, x2 = self.sa2(pos1, x1, self._start(pos1))
        g = self.global_sa.max_pool(torch.cat([x2, pos2], dim=-1), dim=1, split_ties=True).unsqueeze(1)  # (B, 1, Cg)
        origin = pos2.new_zeros(pos2.shape[0], 1, 3)  # the global point sits at the origin, as in PyG
        f3 = self.fp3(torch.cat([knn_interpolate(g, origin, pos2, cfg.fp3_k, cfg.knn), x2], dim=-1))
        f2 = self.fp2(torch.cat([knn_interpolate(f3, pos2, pos1, cfg.fp_k, cfg.knn), x1], dim=-1))
        return self.fp1(torch.cat([knn_interpolate(f2, pos1, pos, cfg.fp_k, cfg.knn), feat], dim=-1))


@register_backbone(PointNet2Config, head=ContactHeadConfig(hidden=(128, 128), norm=False, last_hidden_act=False))
def pointnet2(cfg: PointNet2Config) -> PointNet2:
    """PointNet++ as ContactOpt's DeepContact baseline: FPS + ball query SA, 3-NN feature propagation."""
    return PointNet2(cfg)
