"""bench.speedup: a past revision's backbones imported beside this checkout's, same weights, one run."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from bench import speedup


def test_speedup_against_head(tmp_path: Path) -> None:
    argv = ["--before", "HEAD", "--backbones", "pointnet,gcn_contact", "--batch", "2", "--hand-points", "30", "--object-points", "50"]
    assert speedup.main([*argv, "--repeats", "1", "--out", str(tmp_path)]) == 0
    df = pd.read_csv(tmp_path / "speedup_b2.csv")
    assert list(df["model"]) == ["pointnet", "gcn_contact"] and set(df["before"]) == {"HEAD"}
    assert (df["forward_gap"] < 1e-5).all()  # HEAD's layers and this checkout's compute the same function
    assert (df[["forward_x", "train_x", "before_train_ms", "after_train_ms"]] > 0).all().all()
