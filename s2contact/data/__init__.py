"""Data: the 25-d network input, the Perturbed ContactPose protocol; datasets to come."""
from .features import NUM_FEATURES, FeatureConfig, build_features, contact_frame, vertex_normals
from .perturb import PerturbConfig, perturb_hand

__all__ = [
    "NUM_FEATURES",
    "FeatureConfig",
    "PerturbConfig",
    "build_features",
    "contact_frame",
    "perturb_hand",
    "vertex_normals",
]
