"""Data: the per-point network input (25-d features in the ContactOpt frame); datasets to come."""
from .features import NUM_FEATURES, FeatureConfig, build_features, contact_frame, vertex_normals

__all__ = ["NUM_FEATURES", "FeatureConfig", "build_features", "contact_frame", "vertex_normals"]
