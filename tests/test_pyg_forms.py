"""bench.cost.pyg: DGCNN and GCN-Contact written with PyG's EdgeConv compute this project's function
(same weights, float64, eval and train, forward and gradients). Skipped without torch_geometric
(the optional ``pyg`` extra)."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest
import torch
from _helpers import random_cloud, refusal

from backbones import build_contact_model
from bench.cost import pyg

pytest.importorskip("torch_geometric")


@pytest.mark.parametrize("name", ["dgcnn", "gcn_contact", "gcn_contact_combined"])
def test_pyg_form_matches(name: str) -> None:
    pos, feat = random_cloud(2, 90, seed=41, dtype=torch.float64)
    torch.manual_seed(0)
    model = build_contact_model(name).double()
    form = pyg.pyg_form(model)
    assert any(isinstance(m, pyg.PyGEdgeConv) for m in form.modules())
    for p_form, p_model in zip(form.parameters(), model.parameters()):  # a copy: PyG's re-initialisation undone
        assert p_form is not p_model and torch.equal(p_form, p_model)
    with torch.no_grad():
        torch.testing.assert_close(form.eval()(pos, feat), model.eval()(pos, feat), rtol=1e-9, atol=1e-11)
    outs = []
    for m in (model, form):
        m.train().zero_grad()
        torch.manual_seed(5)  # same dropout masks
        out = m(pos, feat)
        out.square().sum().backward()
        outs.append((out.detach(), [p.grad for p in m.parameters()]))
    torch.testing.assert_close(outs[1][0], outs[0][0], rtol=1e-9, atol=1e-10)
    for g_form, g_model in zip(outs[1][1], outs[0][1]):
        torch.testing.assert_close(g_form, g_model, rtol=1e-8, atol=1e-9)


def test_edge_index_flow() -> None:
    """Row 0 holds the neighbours j offset into the flattened batch, row 1 their centre i."""
    idx = torch.tensor([[[0, 1], [1, 0]], [[1, 1], [0, 1]]])
    assert pyg.edge_index(idx).tolist() == [[0, 1, 1, 0, 3, 3, 2, 3], [0, 0, 1, 1, 2, 2, 3, 3]]


def test_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["--backbones", "gcn_contact", "--batch", "2", "--hand-points", "30", "--object-points", "50", "--repeats", "1"]
    assert pyg.main([*argv, "--out", str(tmp_path)]) == 0
    df = pd.read_csv(tmp_path / "pyg_b2.csv")
    assert list(df["form"]) == ["pyg", "reference", "default"]
    assert (df["forward_gap"] < 1e-5).all() and (df[["forward_ms", "train_ms", "pyg_over_train"]] > 0).all().all()
    assert pyg.KNN_NOTE in capsys.readouterr().out
    assert "pointnet2 has no EdgeConv reference form" in refusal(pyg.main, ["--backbones", "pointnet2", "--out", str(tmp_path)])
