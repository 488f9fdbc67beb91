"""The paper's names of the registered backbones, datasets and metrics, for tables and figures (a
plug-in backbone keeps its registry id, an unknown metric its key)."""

from __future__ import annotations

DATASETS = {"perturbed": "Perturbed ContactPose", "contactpose": "ContactPose", "ho3d": "HO-3D", "dexycb": "DexYCB"}

BACKBONE_NAMES = {
    "pointnet": "PointNet",
    "pointnet2": "PointNet++",
    "dgcnn": "DGCNN",
    "gcn_contact": "GCN-Contact",
    "gcn_contact_combined": "GCN-Contact (combined K-NN)",
}


def model_name(label: str) -> str:
    """A cost or figure label, ``<backbone>[ <variant>]`` (``gcn_contact (reference)``, ``gcn_contact d=2``),
    with the backbone's paper name."""
    backbone, sep, variant = label.partition(" ")
    return BACKBONE_NAMES.get(backbone, backbone) + sep + variant


# a run metric's key after its set prefix (``<set>_[before_]<key>``, `s2contact.refine.evaluate`) -> its name
SET_METRICS = {
    "joint_unaligned_mm": "joint error, unaligned (mm)",
    "mesh_unaligned_mm": "mesh error, unaligned (mm)",
    "joint_mm": "joint error, PA (mm)",
    "mesh_mm": "mesh error, PA (mm)",
    "add_avg": "ADD-0.1D, mean over objects (%)",
    "coverage": "contact coverage (%)",
    "intersection_cm3": "intersection (cm³)",
    "contact_f1": "contact F1",
}
# the cost table's columns (`bench.cost`)
COST_METRICS = {
    "params": "parameters",
    "gmacs": "multiply-adds (G)",
    "mac_gb": "memory access (GB)",
    "forward_ms": "forward pass (ms)",
    "train_ms": "training step (ms)",
    "peak_forward_mib": "peak memory, forward (MiB)",
    "peak_train_mib": "peak memory, training (MiB)",
}


def metric_label(metric: str) -> str:
    """A run metric's name as a reader reads it: ``perturbed_joint_unaligned_mm`` -> "Perturbed
    ContactPose joint error, unaligned (mm)", ``ho3d_add_mustard_bottle`` -> "HO-3D ADD-0.1D, mustard
    bottle (%)", a ``_before_`` metric "... before refinement", a cost column its name; a key it does
    not know, spaced."""
    if metric in COST_METRICS:
        return COST_METRICS[metric]
    prefix, _, key = metric.partition("_")
    if prefix not in DATASETS:
        return metric.replace("_", " ")
    before = key.startswith("before_")
    key = key.removeprefix("before_")
    if key in SET_METRICS:
        what = SET_METRICS[key]
    elif key.startswith("add_"):
        what = f"ADD-0.1D, {key.removeprefix('add_').replace('_', ' ')} (%)"
    else:
        what = key.replace("_", " ")
    return f"{DATASETS[prefix]} {what}" + (", before refinement" if before else "")


# each registered backbone's colour in every figure, from Okabe and Ito's colour-blind-safe palette
# (its black is the accepted pseudo labels'); then its remaining colours and distinct others
BACKBONE_COLORS = {
    "pointnet2": "#0072B2",
    "dgcnn": "#E69F00",
    "gcn_contact": "#D55E00",
    "pointnet": "#009E73",
    "gcn_contact_combined": "#CC79A7",
}
PALETTE = (*BACKBONE_COLORS.values(), "#56B4E9", "#F0E442", "#999999", "#6A3D9A", "#B15928", "#1B9E77", "#444444")


def model_colors(models: list[tuple[str, str | None]]) -> dict[str, str]:
    """One colour per model of a figure, given as (name, backbone) in the figure's order: the first
    model of each registered backbone takes that backbone's colour, the same in every figure; the
    others (a second model of one backbone, a plug-in) take the first colours of `PALETTE` left free."""
    out: dict[str, str] = {}
    for name, backbone in models:
        if backbone in BACKBONE_COLORS and BACKBONE_COLORS[backbone] not in out.values():
            out[name] = BACKBONE_COLORS[backbone]
    free = iter(c for c in PALETTE if c not in out.values())
    return {name: out.get(name) or next(free) for name, _ in models}
