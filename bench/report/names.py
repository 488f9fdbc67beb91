"""The paper's names of the registered backbones, for tables and figures (a plug-in backbone keeps its
registry id)."""

from __future__ import annotations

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
