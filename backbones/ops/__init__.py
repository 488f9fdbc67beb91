"""Point-cloud ops shared by the backbones: K-NN, dilation, FPS, ball query, gather, interpolation,
dropout."""

from ._checks import is_concrete
from .dilation import DilationRule, dilated_graphs, edge_slice, edge_sliced_graphs
from .dropout import dropout
from .gather import gather_points
from .interpolate import knn_interpolate
from .knn import (
    DEFAULT_TILE_BYTES,
    KNN_METHODS,
    KNNMethod,
    knn,
    knn_graph,
    resolve_knn_method,
)
from .sampling import ball_query, farthest_point_sample

__all__ = [
    "DEFAULT_TILE_BYTES",
    "KNN_METHODS",
    "KNNMethod",
    "ball_query",
    "DilationRule",
    "dilated_graphs",
    "dropout",
    "edge_slice",
    "edge_sliced_graphs",
    "farthest_point_sample",
    "gather_points",
    "is_concrete",
    "knn",
    "knn_graph",
    "knn_interpolate",
    "resolve_knn_method",
]
