"""The Perturbed ContactPose protocol: counts, layout, noise statistics, determinism."""

from __future__ import annotations

import pytest
import torch

from s2contact.data import PerturbConfig, perturb_hand


def _grasps(G: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    return torch.randn(G, 3, generator=g), torch.randn(G, 15, generator=g), torch.randn(G, 3, generator=g)


def test_counts_match_the_protocol() -> None:
    """1,414 training and 354 test grasps give ContactOpt's 22,624 and 1,416 perturbed grasps."""
    rot, pose, t = _grasps(1414)
    assert perturb_hand(rot, pose, t, "train")[0].shape[0] == 22_624
    rot, pose, t = _grasps(354)
    assert perturb_hand(rot, pose, t, "test")[1].shape == (1_416, 15)
    with pytest.raises(ValueError, match="split must be"):
        perturb_hand(rot, pose, t, "val")  # type: ignore[arg-type]


def test_noise_statistics_and_layout() -> None:
    cfg = PerturbConfig(per_train=4000)
    rot, pose, t = _grasps(2)
    r, p, tr = perturb_hand(rot, pose, t, "train", cfg, torch.Generator().manual_seed(1))
    for out, src, std in ((r, rot, 0.1), (p, pose, 0.5), (tr, t, 0.05)):
        noise = out.view(2, 4000, -1) - src.unsqueeze(1)  # rows g*n + i belong to grasp g
        assert abs(noise.std().item() - std) < 0.03 * std
        assert noise.mean().abs().item() < 0.05 * std


def test_same_seed_same_perturbations() -> None:
    rot, pose, t = _grasps(3)
    a = perturb_hand(rot, pose, t, "test", generator=torch.Generator().manual_seed(5))
    b = perturb_hand(rot, pose, t, "test", generator=torch.Generator().manual_seed(5))
    c = perturb_hand(rot, pose, t, "test", generator=torch.Generator().manual_seed(6))
    assert all(torch.equal(x, y) for x, y in zip(a, b))
    assert not torch.equal(a[2], c[2])
