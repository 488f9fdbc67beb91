"""Vanilla PointNet (Qi et al. 2017), segmentation form, with optional T-Nets."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from .base import PointBackbone
from .head import ContactHeadConfig
from .layers import MLP, LinearBlock
from .registry import register_backbone


@dataclass(frozen=True)
class PointNetConfig:
    in_features: int = 25
    local_channels: tuple[int, ...] = (64, 64)
    global_channels: tuple[int, ...] = (64, 128, 1024)
    input_transform: bool = False
    feature_transform: bool = False


class TNet(nn.Module):
    """Predicts a (k, k) transform from a (B, N, k) point set, initialised to the identity."""

    def __init__(self, k: int):
        super().__init__()
        self.k = k
        self.encode = MLP([k, 64, 128, 1024])
        self.regress = nn.Sequential(LinearBlock(1024, 512), LinearBlock(512, 256), nn.Linear(256, k * k))
        nn.init.zeros_(self.regress[-1].weight)
        nn.init.zeros_(self.regress[-1].bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        t = self.regress(self.encode.max_pool(x, dim=1, split_ties=True)).view(-1, self.k, self.k)
        return t + torch.eye(self.k, device=x.device, dtype=x.dtype)


class PointNet(PointBackbone):
    """Shared MLPs on [xyz, features], global max-pool, per-point + global concat -> (B, N, C_l + C_g).

    With `feature_transform`, `orthogonality_loss` holds ``||I − A Aᵀ||²`` of the last forward pass,
    the regulariser PointNet adds to its loss (weight 0.001 in the original).
    """

    def __init__(self, cfg: PointNetConfig = PointNetConfig()):
        super().__init__()
        self.cfg = cfg
        self.in_features = cfg.in_features
        self.out_channels = cfg.local_channels[-1] + cfg.global_channels[-1]
        self.input_tnet = TNet(3) if cfg.input_transform else None
        self.feature_tnet = TNet(cfg.local_channels[-1]) if cfg.feature_transform else None
        self.local = MLP([3 + cfg.in_features, *cfg.local_channels])
        self.glob = MLP([cfg.local_channels[-1], *cfg.global_channels])
        self.orthogonality_loss: torch.Tensor | None = None

    def forward_features(self, pos: torch.Tensor, feat: torch.Tensor) -> torch.Tensor:
        if self.input_tnet is not None:
            pos = pos @ self.input_tnet(pos)
        local = self.local(torch.cat([pos, feat], dim=-1))
        if self.feature_tnet is not None:
            t = self.feature_tnet(local)
            local = local @ t
            eye = torch.eye(t.shape[-1], device=t.device, dtype=t.dtype)
            self.orthogonality_loss = (eye - t @ t.transpose(1, 2)).square().sum((1, 2)).mean()
        g = self.glob.max_pool(local, dim=1, split_ties=True).unsqueeze(1)
        return torch.cat([local, g.expand(-1, local.shape[1], -1)], dim=-1)


@register_backbone(PointNetConfig, head=ContactHeadConfig(hidden=(512, 256, 128)))
def pointnet(cfg: PointNetConfig) -> PointNet:
    """Vanilla PointNet segmentation network (shared MLPs + global max-pool), T-Nets optional."""
    return PointNet(cfg)
