"""The contact head shared by every backbone: per-point features -> logits over the contact bins."""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from .layers import Dropout, LinearBlock, folded_blocks

CONTACT_BINS = 10


@dataclass(frozen=True)
class ContactHeadConfig:
    """Widths and form of the head; each backbone registers the defaults of its reference network.

    `hidden` layers are Linear -> ReLU -> BatchNorm (`norm`), each followed by dropout; a final
    Linear gives `bins` logits. `last_hidden_act=False` drops the ReLU of the last hidden layer, as
    ContactOpt's DeepContact head does (its lin2 has no activation).
    """

    hidden: tuple[int, ...] = (256, 128)
    bins: int = CONTACT_BINS
    dropout: float = 0.5
    norm: bool = True
    last_hidden_act: bool = True

    def __post_init__(self) -> None:
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"head dropout must be in [0, 1), got {self.dropout}")


class ContactHead(nn.Module):
    """(B, N, C) backbone features -> (B, N, bins) contact logits."""

    def __init__(self, in_channels: int, cfg: ContactHeadConfig = ContactHeadConfig()):
        super().__init__()
        widths = (in_channels, *cfg.hidden)
        layers: list[nn.Module] = []
        for i, (a, b) in enumerate(zip(widths[:-1], widths[1:])):
            act = cfg.last_hidden_act or i < len(cfg.hidden) - 1
            layers += [LinearBlock(a, b, act=act, norm=cfg.norm), Dropout(cfg.dropout)]
        layers.append(nn.Linear(widths[-1], cfg.bins))
        self.layers = nn.Sequential(*layers)
        self.cfg = cfg

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.training or torch.is_grad_enabled():
            return self.layers(x)
        # inference: dropout is the identity, each BatchNorm folds into the next Linear
        *hidden, last = (m for m in self.layers if not isinstance(m, nn.Dropout))
        a, pending = folded_blocks(hidden, x)
        if pending is None:
            return last(a)
        return F.linear(a, last.weight * pending[0], torch.addmv(last.bias, last.weight, pending[1]))
