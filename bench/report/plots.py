"""Figures from the run records alone, written next to the tables: ``python -m bench.report.plots``.

Every figure is written twice, ``<name>.pdf`` (vector, for the paper) and ``<name>.png`` (300 dpi),
with print-sized type (8 pt), the paper's model names, one fixed colour per pseudo-label filter and
one shared legend, and its provenance in a footer and the file's metadata.

- ``figures/ablation_k.png`` / ``ablation_d.png`` / ``ablation_combined.png``: hand error against K
  or d (mean and sample-std error bars over seeds), the paper's values marked;
- ``figures/cost.png``: parameters, GMACs, memory access and peak training memory per backbone
  (from ``cost.csv`` of ``python -m bench.cost``);
- ``figures/training_<experiment>.png``: training and validation loss per epoch of every run;
- ``figures/pseudo_labels_<experiment>.png``: per semi-supervised run, accepted pseudo labels and
  each filter's rejections over the epochs;
- ``figures/qualitative_<experiment>.png``: for a few evaluation frames, the object coloured by each
  model's predicted contact and by the truth, and the hand before and after each model's
  refinement beside the true hand (in the spirit of the paper's Figure 4); the models are the
  runs' own checkpoints.
"""

from __future__ import annotations

import argparse
import io
import logging
import re
import textwrap
from pathlib import Path

import matplotlib

from bench.core.cli import report_store, shared_parser

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import matplotlib.ticker
import numpy as np

from bench.core.experiments import EXPERIMENTS, SWEEP_PROFILES, SweepProfile, Variant, get_experiment
from bench.core.store import RunRecord, RunStore
from bench.report.experiment import commits
from bench.report.names import BACKBONE_NAMES, DATASETS, model_colors
from bench.report.published import PUBLISHED_TABLES, published
from s2contact.util.cli import parse_with_plugins, refuses
from s2contact.util.io import read_csv_checked, write_bytes_atomic

DPI = 300
PRINT_STYLE = {"font.size": 8, "axes.titlesize": 9, "axes.labelsize": 8, "legend.fontsize": 7, "xtick.labelsize": 7, "ytick.labelsize": 7}
# one colour per pseudo-label filter in every panel and figure (accepted labels are black)
FILTER_COLORS = {"chamfer": "#0072B2", "penetration": "#E69F00", "ssim": "#009E73"}  # Okabe-Ito
FILTER_LOSSES = {"chamfer": "L_Cham", "penetration": "L_SDF", "ssim": "L_SSIM"}  # Table 5's name of each filter
SEED_STYLES = ("-", "--", ":", "-.")  # seed s draws with SEED_STYLES[s % 4]; the colour says the model
PANELS_PER_ROW = 4
FULL_WIDTH, COLUMN_WIDTH = 6.9, 3.3  # inches: a two-column paper's text and column widths, so 8 pt prints as 8 pt
FOOTER_PT = 6
matplotlib.rcParams.update(PRINT_STYLE)


log = logging.getLogger(__name__)


def save_figure(fig: plt.Figure, path: Path, provenance: str) -> Path:
    """Write `fig` as ``path`` (PNG, `DPI`) and beside it as PDF, with its provenance (command,
    profile, seeds, commits) in a footer and in each file's metadata; returns the PNG's path."""
    if fig.get_layout_engine() is not None:  # a constrained layout places its axes and legends at draw time
        fig.draw_without_rendering()
    lowest = fig.get_tightbbox(fig.canvas.get_renderer()).y0 / fig.get_figheight()  # below every legend and label
    gap = 1.5 * FOOTER_PT / 72 / fig.get_figheight()  # a line and a half of the footer's type below the lowest artist
    fig.text(0.0, min(lowest, 0.0) - gap, provenance, fontsize=FOOTER_PT, color="grey", ha="left", va="top")
    for suffix, meta in (
        (".pdf", {"Creator": "s2contact-bench", "Subject": provenance}),
        (".png", {"Software": "s2contact-bench", "Description": provenance}),
    ):
        buf = io.BytesIO()
        fig.savefig(buf, format=suffix[1:], dpi=DPI, bbox_inches="tight", pad_inches=0.02, metadata=meta)
        write_bytes_atomic(path.with_suffix(suffix), buf.getvalue())
    plt.close(fig)
    return path


def _provenance(profile: SweepProfile, seeds: int, records: list[RunRecord]) -> str:
    return f"python -m bench.report.plots --profile {profile.name} --seeds {seeds}; runs from commit(s) {commits(records) or 'none'}"


def _records(store: RunStore, experiment: str, profile: SweepProfile, seeds: int) -> list[tuple[Variant, RunRecord]]:
    """(variant, record) of the experiment's grid that are recorded."""
    exp = get_experiment(experiment)
    variants = {v.name: v for v in exp.variants}
    return [(variants[s.name], store.read(s)) for s in exp.specs(profile, seeds) if store.has(s)]


def plot_ablation(store: RunStore, experiment: str, profile: SweepProfile, seeds: int, out: Path) -> Path | None:
    """Hand joint / mesh error against the ablated parameter, one panel per evaluation set, in the
    table's convention (the headline column: ContactPose unaligned, HO-3D Procrustes-aligned)."""
    exp = get_experiment(experiment)
    if exp.swept is None:
        raise ValueError(f"{experiment} is not an ablation: it sweeps no model parameter")
    param, axis = exp.swept
    pairs = [(v, r) for v, r in _records(store, experiment, profile, seeds) if v.trained]
    if not pairs:
        return None
    paper = published(exp.published_table)
    sets = list(dict.fromkeys(c.metric.split("_", 1)[0] for c in exp.columns if "_joint" in c.metric))
    fig, axes = plt.subplots(1, len(sets), figsize=(min(FULL_WIDTH, COLUMN_WIDTH * len(sets)), 2.6), squeeze=False)
    for ax, name in zip(axes[0], sets):
        for kind, marker, above in (("joint", "o", True), ("mesh", "s", False)):
            col = next(c for c in exp.columns if c.metric.startswith(f"{name}_{kind}") and c.published and not c.beside)
            metric = col.metric
            by_x: dict[float, list[float]] = {}
            marks: dict[float, float] = {}
            for v, r in pairs:
                x = float(r.config.model[param])
                by_x.setdefault(x, []).append(r.metrics.get(metric, np.nan))
                if v.published_row in paper.index and col.published in paper.columns:
                    marks[x] = float(paper.loc[v.published_row, col.published])
            xs = sorted(by_x)
            mean = [np.nanmean(by_x[x]) for x in xs]
            std = [np.nanstd(by_x[x], ddof=1) if len(by_x[x]) > 1 else 0.0 for x in xs]
            line = ax.errorbar(xs, mean, yerr=std, marker=marker, capsize=3, label=f"{kind} (measured)")
            for x, y in zip(xs, mean):  # each marker labelled with its value, as the table prints it (mm); joint above, mesh below
                offset, va = ((4, 3), "bottom") if above else ((4, -3), "top")
                ax.annotate(f"{y:.1f}", (x, y), xytext=offset, textcoords="offset points", fontsize=6, va=va, color=line[0].get_color())
            if marks:
                mx = sorted(marks)
                ax.plot(mx, [marks[x] for x in mx], marker=marker, ls="--", mfc="none", color=line[0].get_color(), label=f"{kind} (paper)")
        aligned = "unaligned" if "unaligned" in metric else "Procrustes-aligned"
        ax.set(xlabel=axis, ylabel=f"hand error (mm, {aligned})", title=f"{DATASETS.get(name, name)}-like test set")
        ax.set_xticks(xs)
        ax.grid(alpha=0.3)
        handles, labels = ax.get_legend_handles_labels()
        order = sorted(range(len(labels)), key=lambda i: "(paper)" in labels[i])  # measured first, then the paper's
        ax.legend([handles[i] for i in order], [labels[i] for i in order], fontsize=6)
    number = PUBLISHED_TABLES[exp.published_table].number
    fig.suptitle(f"Table {number}: profile {profile.name}, mean and std over {seeds} seed(s), the paper dashed", fontsize=8)
    fig.tight_layout()
    return save_figure(fig, out / "figures" / f"{experiment}.png", _provenance(profile, seeds, [r for _, r in pairs]))


def backbone_label(model: str, config: object = None) -> str:
    """The paper's name of a backbone (a plug-in's registry id), with its config variant below."""
    return BACKBONE_NAMES.get(model, model).replace(" (", "\n(") + (f"\n{config}" if isinstance(config, str) and config else "")


def plot_cost(cost_csv: Path, out: Path) -> Path | None:
    """Bars of parameters (M), GMACs, memory access (GB) and peak training memory (GiB) per backbone,
    one colour per backbone, labels slanted so that none collide; the memory panel names its device
    (on a CPU run it is counted live-tensor memory, not a GPU's)."""
    if not cost_csv.is_file():
        return None
    columns = [
        ("params", "parameters (millions)", 1e-6),
        ("gmacs", "multiply-adds (G)", 1.0),
        ("mac_gb", "memory access (GB)", 1.0),
        ("peak_train_mib", "peak training memory (GiB)", 1 / 1024),
    ]
    df = read_csv_checked(cost_csv, ("model", "config", "batch", "points", "device", *(c for c, _, _ in columns)))
    device = str(df["device"].iloc[0])
    columns[-1] = ("peak_train_mib", f"peak training memory (GiB, {'counted on CPU' if device == 'cpu' else device})", 1 / 1024)
    fig, axes = plt.subplots(2, 2, figsize=(7.0, 5.4))
    labels = [backbone_label(m, c).replace("\n", " ") for m, c in zip(df["model"], df["config"])]
    colors = model_colors(list(zip(labels, df["model"], strict=True)))
    for ax, (col, title, scale) in zip(axes.ravel(), columns):
        ax.bar(range(len(df)), df[col] * scale, color=[colors[name] for name in labels])
        ax.set_xticks(range(len(df)), labels, rotation=30, ha="right", rotation_mode="anchor")
        ax.set_title(title)
        ax.ticklabel_format(axis="y", style="plain", useOffset=False)
        ax.grid(axis="y", alpha=0.3)
    fig.suptitle(f"batch {df['batch'].iloc[0]}, {df['points'].iloc[0]} points per cloud, measured on {device}")
    fig.tight_layout()
    made = " ".join(sorted(set(df["commit"].astype(str)))) if "commit" in df else "not recorded"
    return save_figure(fig, out / "figures" / "cost.png", f"python -m bench.cost (read from {cost_csv.name}, commit {made})")


def mathtext(name: str) -> str:
    """A row name with its loss terms as the paper typesets them: ``w/o L_Cham`` -> w/o $\\mathcal{L}_{Cham}$."""
    return re.sub(r"L_(\w+)", r"$\\mathcal{L}_{\1}$", name)


def grid(panels: int) -> tuple[int, int]:
    """(rows, columns) of a figure of `panels` panels, at most `PANELS_PER_ROW` a row."""
    cols = min(panels, PANELS_PER_ROW)
    return -(-panels // cols), cols


def plot_training(store: RunStore, experiment: str, profile: SweepProfile, seeds: int, out: Path) -> Path | None:
    """Training and test-split loss per epoch of every trained run (semi-supervised epochs after the
    labelled line): one colour per model, one line style per seed, both named in the legends."""
    pairs = [(v, r) for v, r in _records(store, experiment, profile, seeds) if r.extra.history]
    if not pairs:
        return None
    colors = model_colors(list(dict.fromkeys((v.name, v.backbone) for v, _ in pairs)))
    fig, (ax_t, ax_v) = plt.subplots(1, 2, figsize=(FULL_WIDTH, 3.2), layout="constrained")
    for v, r in pairs:
        hist = r.extra.history + (r.extra.semi_history or ())
        epochs = np.arange(1, len(hist) + 1)
        # a run without a semi-supervised stage on top: the semi runs share its supervised epochs and would hide it
        style = {"color": colors[v.name], "ls": SEED_STYLES[r.seed % len(SEED_STYLES)], "marker": ".", "lw": 1}
        style["zorder"] = 2 if r.extra.semi_history else 3
        ax_t.plot(epochs, [h.train["loss"] for h in hist], **style)
        ax_v.plot(epochs, [h.val.get("loss", np.nan) for h in hist], **style)
    starts = sorted({len(r.extra.history) for _, r in pairs if r.extra.semi_history})
    for i, start in enumerate(starts):
        for ax in (ax_t, ax_v):
            ax.axvline(start + 0.5, color="grey", lw=0.6, label="semi-supervised stage starts" if i == 0 and ax is ax_t else None)
    ax_t.set(xlabel="epoch", ylabel="training loss (sum of terms)", title=f"{experiment}: training split")
    # log scale: one run whose mean is carried by an exploding sample (Trainer.validate's loss_median) hides the rest
    ax_v.set(xlabel="epoch", ylabel="test-split loss (mean, log scale)", title=f"{experiment}: labelled test split", yscale="log")
    plain = matplotlib.ticker.FuncFormatter(lambda y, _: f"{y:g}")  # 4, not 4×10⁰, on a range within one decade
    ax_v.yaxis.set_major_formatter(plain)
    ax_v.yaxis.set_minor_formatter(plain)
    for ax in (ax_t, ax_v):
        ax.grid(alpha=0.3)
        ax.xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(integer=True))
    models = [plt.Line2D([], [], color=c, marker=".", label=mathtext(n)) for n, c in colors.items()]
    seeds_shown = sorted({r.seed for _, r in pairs})
    seed_lines = [plt.Line2D([], [], color="black", ls=SEED_STYLES[s % len(SEED_STYLES)], label=f"seed {s}") for s in seeds_shown]
    handles = models + seed_lines + ax_t.get_legend_handles_labels()[0]
    fig.legend(handles=handles, loc="outside lower center", ncol=min(4, len(handles)), fontsize=7, frameon=False)
    return save_figure(fig, out / "figures" / f"training_{experiment}.png", _provenance(profile, seeds, [r for _, r in pairs]))


def plot_pseudo_labels(store: RunStore, experiment: str, profile: SweepProfile, seeds: int, out: Path) -> Path | None:
    """Accepted pseudo labels and each filter's rejections per epoch, one panel per semi run; one
    colour per filter everywhere and one legend for all panels."""
    pairs = [(v, r) for v, r in _records(store, experiment, profile, seeds) if r.extra.semi_history]
    if not pairs:
        return None
    rows, cols = grid(len(pairs))
    fig, axes = plt.subplots(rows, cols, figsize=(FULL_WIDTH, 1.9 * rows + 0.5), squeeze=False, sharey=True, layout="constrained")
    for ax in axes.ravel()[len(pairs) :]:
        ax.set_visible(False)
    for ax, (v, r) in zip(axes.ravel(), pairs):
        stages = [h.stage for h in r.extra.semi_history]
        epochs = np.arange(1, len(stages) + 1)
        ax.plot(epochs, [s["pseudo_accepted"] for s in stages], marker="o", color="black", label="accepted")
        for name, color in FILTER_COLORS.items():
            if any(f"rejected_{name}" in s for s in stages):
                ax.plot(
                    epochs,
                    [s.get(f"rejected_{name}", np.nan) for s in stages],
                    marker=".",
                    ls="--",
                    color=color,
                    label=f"rejected by {name} ({mathtext(FILTER_LOSSES[name])})",
                )
        name = mathtext("\n".join(textwrap.wrap(v.name, 22)))
        ax.set(xlabel="semi-supervised epoch", title=f"{name}\nseed {r.seed}, {stages[0]['pseudo_candidates']:.0f} frames")
        ax.set_xticks(epochs)
        ax.grid(alpha=0.3)
    for row in axes:
        row[0].set_ylabel("pseudo labels")
    handles = [plt.Line2D([], [], color="black", marker="o", label="accepted")]
    handles += [
        plt.Line2D([], [], color=c, marker=".", ls="--", label=f"rejected by {n} ({mathtext(FILTER_LOSSES[n])})")
        for n, c in FILTER_COLORS.items()
    ]
    fig.legend(
        handles=handles, loc="outside lower center", ncol=len(handles), frameon=False, title="a frame may be rejected by several filters"
    )
    return save_figure(fig, out / "figures" / f"pseudo_labels_{experiment}.png", _provenance(profile, seeds, [r for _, r in pairs]))


def plot_qualitative(out: Path, experiment: str, profile: SweepProfile, frames: int = 2) -> Path | None:
    """Predicted vs true contact and refined vs true hands of the experiment's seed-0 trained runs."""
    import torch

    from backbones.ops import knn
    from bench.core.runner import trained_checkpoint, trained_model
    from s2contact.data.batch import hand_faces
    from s2contact.data.show import HAND_COLOR, INPUT_COLOR, OBJECT_COLOR, contact_colormap, draw_contact, draw_mesh, frame_axes
    from s2contact.refine.pipeline import predict_and_refine
    from s2contact.train.pseudo import weights_digest
    from s2contact.util.seeding import seed_for

    exp, store = get_experiment(experiment), RunStore(out / "runs")
    specs = [s for s in exp.specs(profile, 1) if s.config.train is not None and store.has(s)]
    # a record outlives its git-ignored network (made on another machine): draw the others and say so
    missing = [s for s in specs if not trained_checkpoint(out, s).is_file()]
    models = {s.run_id: trained_model(out, s) for s in specs if s not in missing}
    # a network trained again must be the one evaluated (its digest is in the record)
    differ = [s for s in specs if s.run_id in models and store.read(s).extra.weights not in (None, weights_digest(models[s.run_id]))]
    for left, why in ((missing, f"no network under {out / 'models'}"), (differ, "its network is not the one its record evaluated")):
        if left:
            log.warning("qualitative_%s: left out %s: %s", experiment, ", ".join(s.name for s in left), why)
    left_out = missing + differ
    specs = [s for s in specs if s not in left_out]
    if not specs:
        return None
    first = specs[0].config
    set_name, (dataset, split) = next(iter(first.eval_sets.items()))
    ds = first.dataset(dataset, split)
    samples = [ds[i * (len(ds) // frames)] for i in range(frames)]
    cfg = first.eval_config(set_name)
    faces = hand_faces((samples[0].init_hand_params or samples[0].hand_params).model).numpy()
    cols = 2 * len(specs) + 2
    side = FULL_WIDTH * 0.9 / cols  # the colour bar takes the last tenth
    fig = plt.figure(figsize=(FULL_WIDTH, side * 1.15 * frames + 0.6))
    results = []
    for spec in specs:
        g = torch.Generator().manual_seed(seed_for("qualitative", spec.seed))
        results.append(
            predict_and_refine(
                models[spec.run_id],
                samples,
                cfg.batch_config(),
                cfg.refine,
                torch.device("cpu"),
                g,
                seed_for("qualitative-network", spec.seed),
            )
        )
    for row, s in enumerate(samples):
        obj = s.input_obj_verts
        panels = []
        for spec, r in zip(specs, results):  # predicted contact on the object mesh: each vertex takes its nearest drawn point's
            nearest = knn(torch.as_tensor(obj)[None], r.batch.obj_points[row : row + 1], 1)[1][0, :, 0]
            panels.append(("contact", obj, r.target_obj[row, nearest].numpy(), f"{spec.name}:\ncontact"))
        # a frame without true contact keeps its column empty, so that every column stays under its title
        panels.append(
            ("contact", obj, s.obj_contact, "true contact") if s.obj_contact is not None else ("empty", obj, None, "true contact")
        )
        for spec, r in zip(specs, results):
            panels.append(("hands", r.result.vertices[row].numpy(), s.input_hand[0], f"{spec.name}:\nrefined hand"))
        panels.append(("hands", s.hand_verts, s.input_hand[0], "true hand"))
        for col, (kind, a, b, title) in enumerate(panels):
            ax = fig.add_subplot(frames, cols, row * cols + col + 1, projection="3d")
            if kind == "empty":
                ax.set_axis_off()
                ax.set_title(title if row == 0 else "")
            elif kind == "contact":
                draw_contact(ax, a, s.obj_faces, b)
                frame_axes(ax, obj, title if row == 0 else "")
            else:
                draw_mesh(ax, obj, s.obj_faces, OBJECT_COLOR)
                draw_mesh(ax, b, faces, INPUT_COLOR)
                draw_mesh(ax, a, faces, HAND_COLOR)
                frame_axes(ax, np.concatenate([a, b, obj]), title if row == 0 else "")  # everything the panel draws
            ax.title.set_fontsize(6)
    fig.subplots_adjust(left=0, right=0.9, bottom=0.04, top=0.86, wspace=0.0, hspace=0.0)
    bar = fig.add_axes((0.915, 0.2, 0.012, 0.55))
    fig.colorbar(plt.cm.ScalarMappable(norm=matplotlib.colors.Normalize(0, 1), cmap=contact_colormap()), cax=bar, label="contact")
    handles = [
        matplotlib.patches.Patch(color=c, label=n)
        for n, c in (("refined / true hand", HAND_COLOR), ("input hand", INPUT_COLOR), ("object", OBJECT_COLOR))
    ]
    fig.legend(handles=handles, loc="lower center", ncol=3, frameon=False, bbox_to_anchor=(0.45, -0.04))
    absent = f" (left out: {', '.join(s.name for s in left_out)})" if left_out else ""
    fig.suptitle(f"{experiment}: {dataset} {split}, profile {profile.name}{absent}", y=1.03, fontsize=8)
    return save_figure(fig, out / "figures" / f"qualitative_{experiment}.png", _provenance(profile, 1, [store.read(s) for s in specs]))


def write_figures(out: Path, profile: SweepProfile, seeds: int) -> list[Path]:
    """Every figure the records (and cost table) under `out` allow; those without data are skipped."""
    store = RunStore(out / "runs")
    paths = [plot_ablation(store, e.name, profile, seeds, out) for e in EXPERIMENTS.values() if e.swept is not None]
    paths.append(plot_cost(out / "cost.csv", out))
    for e in EXPERIMENTS.values():
        paths.append(plot_training(store, e.name, profile, seeds, out))
    for e in EXPERIMENTS.values():
        if any(v.semi is not None for v in e.variants):
            paths.append(plot_pseudo_labels(store, e.name, profile, seeds, out))
    for e in ("contactpose", "ho3d"):
        paths.append(plot_qualitative(out, e, profile))
    return [p for p in paths if p is not None]


@refuses
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m bench.report.plots", description="Figures from the run records.", parents=[shared_parser("out", "profile", "seeds")]
    )
    args = parse_with_plugins(ap, argv)
    report_store(ap, args)
    for path in write_figures(args.out, SWEEP_PROFILES[args.profile], args.seeds):
        log.info("wrote %s", path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
