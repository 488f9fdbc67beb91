"""The backbone contract: ``backbone(pos (B, N, 3), feat (B, N, F)) -> (B, N, out_channels)``."""

from __future__ import annotations

import torch
from torch import nn

from .ops import is_concrete


def check_points(pos: object, feat: object, in_features: int, min_points: int = 1) -> None:
    """Raise a clear error naming the argument and shape when (pos, feat) break the contract."""
    for name, t in (("pos", pos), ("feat", feat)):
        if not isinstance(t, torch.Tensor):
            raise TypeError(f"{name} must be a torch.Tensor, got {type(t).__name__}")
        if not t.is_floating_point():
            raise TypeError(f"{name} must be a floating-point tensor, got dtype {t.dtype}")
    assert isinstance(pos, torch.Tensor) and isinstance(feat, torch.Tensor)
    if pos.dim() != 3 or pos.shape[-1] != 3:
        raise ValueError(f"pos must have shape (B, N, 3), got {tuple(pos.shape)}")
    if feat.dim() != 3:
        raise ValueError(f"feat must have shape (B, N, F), got {tuple(feat.shape)}")
    if feat.shape[:2] != pos.shape[:2]:
        raise ValueError(f"feat (B, N) = {tuple(feat.shape[:2])} does not match pos (B, N) = {tuple(pos.shape[:2])}")
    if feat.shape[2] != in_features:
        raise ValueError(f"feat has F={feat.shape[2]} features per point, this backbone was built with in_features={in_features}")
    if pos.device != feat.device or pos.dtype != feat.dtype:
        raise ValueError(f"pos ({pos.dtype}, {pos.device}) and feat ({feat.dtype}, {feat.device}) must share dtype and device")
    if pos.shape[0] == 0:
        raise ValueError(f"empty batch: pos has shape {tuple(pos.shape)}")
    if pos.shape[1] < min_points:
        raise ValueError(f"pos has N={pos.shape[1]} points, this backbone needs at least {min_points} (its K-NN neighbourhood size)")
    for name, t in (("pos", pos), ("feat", feat)):
        if is_concrete(t) and not bool(torch.isfinite(t).all()):
            raise ValueError(f"{name} {tuple(t.shape)} contains NaN or inf values")


class PointBackbone(nn.Module):
    """Base of every backbone: validates inputs, then runs `forward_features`.

    Subclasses set `in_features` (F), `out_channels` (C) and `min_points` (smallest N they accept).
    """

    in_features: int
    out_channels: int
    min_points: int = 1

    def forward(self, pos: torch.Tensor, feat: torch.Tensor) -> torch.Tensor:
        check_points(pos, feat, self.in_features, self.min_points)
        param = next(self.parameters(), None)
        if param is not None and (pos.dtype != param.dtype or pos.device != param.device):
            raise TypeError(
                f"pos and feat are {pos.dtype} on {pos.device}, the model's parameters {param.dtype} on {param.device}: "
                f"convert the inputs (e.g. pos.to(torch.{str(param.dtype).split('.')[-1]})) or the model"
            )
        return self.forward_features(pos, feat)

    def forward_features(self, pos: torch.Tensor, feat: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError
