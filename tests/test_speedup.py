"""bench.cost.speedup: a past revision's backbones imported beside this checkout's, same weights, one run."""

from __future__ import annotations

import logging
import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
import torch

from bench.cost import speedup


def test_speedup_against_head(tmp_path: Path) -> None:
    argv = ["--before", "HEAD", "--backbones", "pointnet,gcn_contact", "--batch", "2", "--hand-points", "30", "--object-points", "50"]
    assert speedup.main([*argv, "--repeats", "1", "--out", str(tmp_path)]) == 0
    df = pd.read_csv(tmp_path / "speedup_b2.csv")
    assert list(df["model"]) == ["pointnet", "gcn_contact"] and set(df["before"]) == {"HEAD"}
    assert (df["forward_gap"] < 1e-5).all()  # HEAD's layers and this checkout's compute the same function
    assert (df[["forward_x", "train_x", "before_train_ms", "after_train_ms"]] > 0).all().all()


def test_dropout_off_zeroes_and_restores_every_dropout_layer() -> None:
    """`dropout_off` sets every dropout layer of both models to p = 0 inside, and back after."""
    from backbones import build_contact_model

    a, b = build_contact_model("pointnet"), build_contact_model("dgcnn")
    layers = [m for model in (a, b) for m in model.modules() if isinstance(m, torch.nn.Dropout)]
    assert len(layers) == 5  # PointNet's head has three hidden layers, DGCNN's two
    with speedup.dropout_off(a, b):
        assert all(m.p == 0.0 for m in layers)
    assert all(m.p == 0.5 for m in layers)


def test_a_backbone_the_revision_lacks_is_named_or_left_out(caplog: pytest.LogCaptureFixture) -> None:
    """A backbone registered here but not at --before (a plug-in): refused by name when asked for,
    left out with a warning from the default list, an error when nothing is left."""
    import types

    before = types.SimpleNamespace(list_backbones=lambda: ["pointnet", "dgcnn"])
    with pytest.raises(ValueError, match=r"--backbones: point_mlp not registered at --before HEAD~3 \(it has dgcnn, pointnet\)"):
        speedup.in_revision(["pointnet", "point_mlp"], before, "HEAD~3", asked=True)
    with caplog.at_level(logging.WARNING, logger=speedup.log.name):
        assert speedup.in_revision(["pointnet", "point_mlp", "dgcnn"], before, "HEAD~3", asked=False) == ["pointnet", "dgcnn"]
    assert "left out point_mlp: not registered at HEAD~3" in caplog.text
    with pytest.raises(ValueError, match=r"--before HEAD~3: none of point_mlp is registered there"):
        speedup.in_revision(["point_mlp"], before, "HEAD~3", asked=False)


def test_a_plugin_backbone_is_refused_by_name_before_any_work(tmp_path: Path) -> None:
    """``--import`` registers the worked example's point_mlp here; HEAD's backbones/ has no such
    backbone, so asking for it ends with one line and no output."""
    examples = Path(__file__).resolve().parents[1] / "examples"
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    argv = ["--before", "HEAD", "--import", "my_backbone", "--backbones", "point_mlp", "--out", str(tmp_path / "out")]
    done = subprocess.run(
        [sys.executable, "-m", "bench.cost.speedup", *argv], cwd=examples, env=env, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 2, done.stderr[-2000:]
    assert "--backbones: point_mlp not registered at --before HEAD" in done.stderr and "Traceback" not in done.stderr
    assert not (tmp_path / "out" / "speedup_b8.csv").exists()
