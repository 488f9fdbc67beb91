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
