"""Point-cloud backbones for contact estimation behind one registry and one contact head.

>>> from backbones import list_backbones, build_contact_model
>>> model = build_contact_model("gcn_contact", k=10, d=4)   # logits = model(pos, feat)
"""

from . import _openmp  # noqa: F401, I001  (first: sets OpenMP's idle spin before anything loads torch)
from . import _kernels  # noqa: F401  (and torch's kernel level: the same numbers on every x86-64 CPU)

# registration order is listing order: the baselines first, then the graph networks
from . import pointnet, pointnet2, dgcnn, gcn_contact  # noqa: F401
from .base import PointBackbone, check_points
from .head import CONTACT_BINS, ContactHead, ContactHeadConfig
from .model import ContactModel, build_contact_model
from .registry import BackboneSpec, build_backbone, get_backbone_spec, list_backbones, register_backbone

__all__ = [
    "CONTACT_BINS",
    "BackboneSpec",
    "ContactHead",
    "ContactHeadConfig",
    "ContactModel",
    "PointBackbone",
    "build_backbone",
    "build_contact_model",
    "check_points",
    "get_backbone_spec",
    "list_backbones",
    "register_backbone",
]
