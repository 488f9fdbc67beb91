"""A contact model: a registered backbone followed by the contact head."""

from __future__ import annotations

import dataclasses
from typing import Any

import torch
from torch import nn

from .base import PointBackbone
from .head import ContactHead, ContactHeadConfig
from .registry import build_backbone, check_values, get_backbone_spec


class ContactModel(nn.Module):
    """``model(pos (B, N, 3), feat (B, N, F)) -> logits (B, N, bins)``."""

    def __init__(self, backbone: PointBackbone, head: ContactHead):
        super().__init__()
        self.backbone = backbone
        self.head = head

    def forward(self, pos: torch.Tensor, feat: torch.Tensor) -> torch.Tensor:
        return self.head(self.backbone(pos, feat))


def build_contact_model(name: str, head: dict[str, Any] | None = None, **cfg: Any) -> ContactModel:
    """Backbone `name` (config `cfg`) + its registered head, with `head` overriding head fields.

    With every default, the parameter count equals the reference network's (docs/reference.md).
    """
    spec = get_backbone_spec(name)
    head_fields = {f.name for f in dataclasses.fields(spec.head)}
    unknown = sorted(set(head or {}) - head_fields)
    if unknown:
        raise TypeError(f"unknown head key(s) {', '.join(map(repr, unknown))}; valid keys: {', '.join(sorted(head_fields))}")
    check_values(ContactHeadConfig, head or {}, f"head of {name!r}")
    backbone = build_backbone(name, **cfg)
    head_cfg = dataclasses.replace(spec.head, **(head or {}))
    return ContactModel(backbone, ContactHead(backbone.out_channels, head_cfg))
