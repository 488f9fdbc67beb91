"""Speed of every backbone: eval forward and train forward + backward at batch 8 and 64.

Run with ``pytest --benchmark`` (JSON in results/benchmarks/). Inputs are the cost workload of
`bench.counting` (N = 778 + 2048, 25 features). Batch 64 uses few rounds: one DGCNN training step
takes tens of seconds on 2 cores.
"""

from __future__ import annotations

import pytest
import torch

from backbones import build_contact_model, list_backbones
from bench.counting import Workload, contact_loss

ROUNDS = {8: 5, 64: 2}
WARMUP = {8: 1, 64: 0}  # at batch 64 one step is seconds: first-call overhead is noise


@pytest.mark.parametrize("batch", sorted(ROUNDS))
@pytest.mark.parametrize("name", list_backbones())
@pytest.mark.parametrize("step", ["forward", "train"])
def test_backbone_speed(benchmark, name: str, batch: int, step: str) -> None:
    torch.manual_seed(0)
    model = build_contact_model(name)
    pos, feat = Workload(batch=batch).inputs()
    benchmark.group = f"{step} B={batch}"
    benchmark.extra_info.update(backbone=name, batch=batch, points=pos.shape[1], step=step)

    def forward() -> torch.Tensor:
        with torch.no_grad():
            return model.eval()(pos, feat)

    def train() -> torch.Tensor:
        model.train().zero_grad(set_to_none=True)
        loss = contact_loss(model(pos, feat))
        loss.backward()
        return loss

    out = benchmark.pedantic(forward if step == "forward" else train, rounds=ROUNDS[batch], warmup_rounds=WARMUP[batch])
    assert torch.isfinite(out).all()
