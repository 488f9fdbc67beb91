"""Point-cloud ops shared by the backbones: K-NN, dilation, FPS, ball query, gather, interpolation."""
from ._checks import is_concrete
from .gather import gather_points
from .interpolate import knn_interpolate
from .knn import (
    DEFAULT_TILE_BYTES,
    DILATION_MODES,
    KNN_METHODS,
    KNNMethod,
    dilated_knn,
    edge_slice,
    knn,
    knn_graph,
    resolve_knn_method,
)
from .sampling import ball_query, farthest_point_sample

__all__ = [
    "DEFAULT_TILE_BYTES",
    "DILATION_MODES",
    "KNN_METHODS",
    "KNNMethod",
    "ball_query",
    "dilated_knn",
    "edge_slice",
    "farthest_point_sample",
    "gather_points",
    "is_concrete",
    "knn",
    "knn_graph",
    "knn_interpolate",
    "resolve_knn_method",
]
