"""Figures from constructed run records (`bench.report.plots`): written as PDF and 300-dpi PNG, one colour
per filter, print-sized; absent data skipped."""

from __future__ import annotations

from pathlib import Path

import pytest
from PIL import Image

from bench.core.experiments import SWEEP_PROFILES, get_experiment
from bench.core.store import RunStore
from bench.report.plots import (
    DPI,
    FILTER_COLORS,
    FULL_WIDTH,
    SEED_STYLES,
    backbone_label,
    grid,
    model_colors,
    plot_ablation,
    plot_cost,
    plot_pseudo_labels,
    plot_training,
    save_figure,
    write_figures,
)
from s2contact.train.filters import FILTERS
from s2contact.train.stages import RunExtra
from s2contact.train.trainer import EpochLog

PNG = b"\x89PNG\r\n\x1a\n"


def _epoch(i: int, stage: dict | None = None) -> EpochLog:
    return EpochLog(i, {"loss": 3.0 - i}, {"loss": 3.5 - i}, 1.0, stage or {})


def test_figures_from_constructed_records(tmp_path: Path) -> None:
    profile = SWEEP_PROFILES["smoke"]
    store = RunStore(tmp_path / "runs")
    assert write_figures(tmp_path, profile, 2) == []  # nothing recorded: nothing drawn
    for spec in get_experiment("ablation_d").specs(profile, 2):
        if spec.config.backbone is None:  # the oracle row
            continue
        d = spec.config.model["d"]
        metrics = {f"{s}_{k}_mm": 5.0 + d / 10 + spec.seed for s in ("contactpose", "ho3d") for k in ("joint", "mesh")}
        metrics |= {f"contactpose_{k}_unaligned_mm": 9.0 + d / 10 for k in ("joint", "mesh")}  # the table's ContactPose headline
        store.write(spec, metrics, {"total_s": 1.0}, RunExtra(history=(_epoch(0), _epoch(1))))
    semi = [{"pseudo_candidates": 48, "pseudo_accepted": a, "acceptance_rate": a / 48, "rejected_ssim": 48 - a} for a in (3, 9)]
    for spec in get_experiment("ablation_ssl").specs(profile, 1):
        semi_history = (_epoch(0, semi[0]), _epoch(1, semi[1])) if spec.config.semi else None
        extra = RunExtra(history=(_epoch(0),), semi_history=semi_history)
        store.write(spec, {"ho3d_joint_mm": 9.0}, {"total_s": 1.0}, extra)
    paths = [
        plot_ablation(store, "ablation_d", profile, 2, tmp_path),
        plot_training(store, "ablation_ssl", profile, 1, tmp_path),
        plot_pseudo_labels(store, "ablation_ssl", profile, 1, tmp_path),
    ]
    for p in paths:
        data = p.read_bytes()
        assert data[:8] == PNG and len(data) > 10_000, p
        assert p.with_suffix(".pdf").read_bytes()[:5] == b"%PDF-", p  # the vector copy beside it
        assert round(Image.open(p).info["dpi"][0]) == DPI
        assert Image.open(p).size[0] <= FULL_WIDTH * DPI * 1.02, p  # print-sized: within the text width (tight bbox: 2 % slack)
    assert plot_ablation(store, "ablation_k", profile, 2, tmp_path) is None  # no records of that grid
    with pytest.raises(ValueError, match="contactpose is not an ablation"):
        plot_ablation(store, "contactpose", profile, 2, tmp_path)
    assert {p.name for p in write_figures(tmp_path, profile, 2)} >= {"ablation_d.png", "training_ablation_d.png"}


def test_one_colour_per_model_a_style_per_seed_and_at_most_four_panels_a_row() -> None:
    plugins = [(f"model {i}", None) for i in range(12)]  # more models than the palette's eight colours
    assert len(set(model_colors(plugins).values())) == 12 and len(set(model_colors(plugins[:3]).values())) == 3
    # a backbone keeps its colour from figure to figure (Table 1's Baseline is Table 2's ContactOpt); a
    # second model of one backbone takes a free colour
    table1 = model_colors([("Baseline", "pointnet2"), ("DGCNN", "dgcnn"), ("GCN-Contact", "gcn_contact")])
    table2 = model_colors([("ContactOpt", "pointnet2"), ("GCN-Contact w/o semi", "gcn_contact"), ("S2Contact", "gcn_contact")])
    assert table1["Baseline"] == table2["ContactOpt"] and table1["GCN-Contact"] == table2["GCN-Contact w/o semi"]
    assert len(set(table2.values())) == 3
    assert len(set(SEED_STYLES)) == len(SEED_STYLES) >= 3
    assert grid(15) == (4, 4) and grid(3) == (1, 3) and grid(4) == (1, 4) and grid(5) == (2, 4)


def test_one_colour_per_filter_and_readable_cost_labels(tmp_path: Path) -> None:
    assert set(FILTER_COLORS) == set(FILTERS) and len(set(FILTER_COLORS.values())) == len(FILTERS)  # its own colour, in every panel
    cost = tmp_path / "cost.csv"
    cost.write_text(
        "model,backbone,config,batch,points,params,gmacs,mac_gb,peak_train_mib,device\n"
        "pointnet2,pointnet2,,64,2826,1424138,92.2,43.1,6763.7,cpu\n"
        "gcn_contact,gcn_contact,,64,2826,587600,60.0,12.0,3000.0,cpu\n"
    )
    png = plot_cost(cost, tmp_path)
    assert png.is_file() and png.with_suffix(".pdf").is_file()
    assert backbone_label("pointnet2") == "PointNet++" and backbone_label("gcn_contact", "d=2") == "GCN-Contact\nd=2"
    assert backbone_label("my_mlp") == "my_mlp"  # a plug-in keeps its registry id


def test_the_provenance_footer_sits_below_a_bottom_legend(tmp_path: Path) -> None:
    """The footer goes under the lowest artist, so a figure-level legend below the axes (the
    pseudo-label and qualitative figures put theirs there) does not cover it."""
    import matplotlib.pyplot as plt
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig, ax = plt.subplots(figsize=(3, 2))
    ax.plot([0, 1], [0, 1], label="a line")
    legend = fig.legend(loc="lower center", bbox_to_anchor=(0.5, -0.12), frameon=False)
    save_figure(fig, tmp_path / "f.png", "python -m bench.report.plots --profile smoke")
    renderer = FigureCanvasAgg(fig).get_renderer()  # the figure is closed: measure on a fresh canvas
    footer = fig.texts[-1]
    assert footer.get_text().startswith("python -m bench.report.plots")
    assert footer.get_window_extent(renderer).y1 <= legend.get_window_extent(renderer).y0
    assert (tmp_path / "f.png").is_file() and (tmp_path / "f.pdf").is_file()


def test_the_ablation_markers_are_labelled_with_their_values(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Each measured marker carries its mean as the table prints it: d = 2, 4, 6 at 9.2, 9.4, 9.6 mm
    (ContactPose, unaligned) and, on HO-3D, the seeds' mean 5.7, 5.9, 6.1 mm."""
    from bench.report import plots

    profile, store, figures = SWEEP_PROFILES["smoke"], RunStore(tmp_path / "runs"), []
    for spec in get_experiment("ablation_d").specs(profile, 2):
        if spec.config.backbone is not None:
            d = spec.config.model["d"]
            metrics = {f"{s}_{k}_mm": 5.0 + d / 10 + spec.seed for s in ("contactpose", "ho3d") for k in ("joint", "mesh")}
            metrics |= {f"contactpose_{k}_unaligned_mm": 9.0 + d / 10 for k in ("joint", "mesh")}
            store.write(spec, metrics, {"total_s": 1.0}, RunExtra(history=(_epoch(0),)))
    monkeypatch.setattr(plots, "save_figure", lambda fig, path, provenance: figures.append(fig) or path)
    plot_ablation(store, "ablation_d", profile, 2, tmp_path)
    cp, ho3d = ([t.get_text() for t in ax.texts] for ax in figures[0].axes[:2])
    assert cp == ["9.2", "9.4", "9.6"] * 2 and ho3d == ["5.7", "5.9", "6.1"] * 2  # joint, then mesh
