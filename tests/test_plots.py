"""Figures from constructed run records (`bench.plots`): written, PNG, non-empty; absent data skipped."""

from __future__ import annotations

from pathlib import Path

from bench.experiments import SWEEP_PROFILES, get_experiment
from bench.plots import plot_ablation, plot_pseudo_labels, plot_training, write_figures
from bench.store import RunStore

PNG = b"\x89PNG\r\n\x1a\n"


def _epoch(i: int, stage: dict | None = None) -> dict:
    return {"epoch": i, "train": {"loss": 3.0 - i}, "val": {"loss": 3.5 - i}, "seconds": 1.0, "stage": stage or {}}


def test_figures_from_constructed_records(tmp_path: Path) -> None:
    profile = SWEEP_PROFILES["smoke"]
    store = RunStore(tmp_path / "runs")
    assert write_figures(tmp_path, profile, 2) == []  # nothing recorded: nothing drawn
    for spec in get_experiment("ablation_d").specs(profile, 2):
        d = spec.config["model"]["d"]
        metrics = {f"{s}_{k}_mm": 5.0 + d / 10 + spec.seed for s in ("contactpose", "ho3d") for k in ("joint", "mesh")}
        store.write(spec, metrics, {"total_s": 1.0}, {"history": [_epoch(0), _epoch(1)]})
    semi = [{"pseudo_candidates": 48, "pseudo_accepted": a, "acceptance_rate": a / 48, "rejected_ssim": 48 - a} for a in (3, 9)]
    for spec in get_experiment("ablation_ssl").specs(profile, 1):
        extra = {"history": [_epoch(0)]} | ({"semi_history": [_epoch(0, semi[0]), _epoch(1, semi[1])]} if spec.config.get("semi") else {})
        store.write(spec, {"ho3d_joint_mm": 9.0}, {"total_s": 1.0}, extra)
    paths = [
        plot_ablation(store, "ablation_d", profile, 2, tmp_path),
        plot_training(store, "ablation_ssl", profile, 1, tmp_path),
        plot_pseudo_labels(store, "ablation_ssl", profile, 1, tmp_path),
    ]
    for p in paths:
        data = p.read_bytes()
        assert data[:8] == PNG and len(data) > 10_000, p
    assert plot_ablation(store, "ablation_k", profile, 2, tmp_path) is None  # no records of that grid
    assert {p.name for p in write_figures(tmp_path, profile, 2)} >= {"ablation_d.png", "training_ablation_d.png"}
