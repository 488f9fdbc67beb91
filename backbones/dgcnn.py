"""DGCNN (Wang et al. 2019) in the segmentation form compared in S2Contact: dynamic EdgeConv."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from .base import PointBackbone
from .head import ContactHeadConfig
from .layers import MLP, EdgeConv, Impl, impl_knn
from .ops import KNN_METHODS, KNNMethod, knn_graph
from .registry import register_backbone


@dataclass(frozen=True)
class DGCNNConfig:
    """k = 15 and three EdgeConv layers of (64, 64), as compared in S2Contact (docs/reference.md).

    `impl="reference"` computes as the public code does (dense distances per layer, concatenated
    edge messages: `EdgeConv.concatenated`), with the same parameters, for cost comparisons.
    """

    in_features: int = 25
    k: int = 15
    edge_channels: tuple[tuple[int, ...], ...] = ((64, 64), (64, 64), (64, 64))
    embed_dim: int = 1024
    knn: KNNMethod = "auto"
    impl: Impl = "default"

    def __post_init__(self) -> None:
        if self.k < 1:
            raise ValueError(f"k must be >= 1, got {self.k}")
        if self.knn not in KNN_METHODS:
            raise ValueError(f"knn must be one of {KNN_METHODS}, got {self.knn!r}")
        impl_knn(self.impl, self.knn)

    @property
    def knn_method(self) -> KNNMethod:
        """The K-NN path each layer takes (`impl_knn`)."""
        return impl_knn(self.impl, self.knn)


class DGCNN(PointBackbone):
    """Input concat(features, xyz); each EdgeConv rebuilds its K-NN graph in its own input space."""

    def __init__(self, cfg: DGCNNConfig = DGCNNConfig()):
        super().__init__()
        self.cfg = cfg
        self.in_features = cfg.in_features
        self.out_channels = cfg.embed_dim
        self.min_points = cfg.k
        width = cfg.in_features + 3
        convs = []
        for channels in cfg.edge_channels:
            convs.append(EdgeConv(width, channels, cfg.impl))
            width = channels[-1]
        self.convs = nn.ModuleList(convs)
        self.embed = MLP([sum(c[-1] for c in cfg.edge_channels), cfg.embed_dim])

    def forward_features(self, pos: torch.Tensor, feat: torch.Tensor) -> torch.Tensor:
        x = torch.cat([feat, pos], dim=-1)
        outs = []
        for conv in self.convs:
            idx = knn_graph(x, self.cfg.k, self.cfg.knn_method)
            x = conv(x, idx)
            outs.append(x)
        return self.embed(torch.cat(outs, dim=-1))


@register_backbone(DGCNNConfig, head=ContactHeadConfig(hidden=(256, 128)))
def dgcnn(cfg: DGCNNConfig) -> DGCNN:
    """DGCNN: three dynamic-graph EdgeConv layers (k=15), graph rebuilt in each layer's space."""
    return DGCNN(cfg)
