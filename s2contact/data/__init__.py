"""Data: one sample type, one way to get a dataset (`build_dataset`), the 25-d network input.

Registered datasets (`list_datasets()`): the embedded synthetic world (`synth_*`, sized by profile,
cached on disk) and readers of the real datasets and of grasp folders (`root=` required).
"""

from s2contact.data import grasp_folder, pseudo_folder, real, synthetic, video  # noqa: F401  (register datasets)
from s2contact.data.features import NUM_FEATURES, FeatureConfig, build_features, contact_frame, vertex_normals
from s2contact.data.perturb import PerturbConfig, perturb_hand
from s2contact.data.registry import (
    DATA_PROFILES,
    FirstSamples,
    SampleDataset,
    SpreadSamples,
    build_dataset,
    get_dataset_spec,
    list_datasets,
    register_dataset,
)
from s2contact.data.sample import BACKGROUND, HAND, OBJECT, Camera, HandParams, Sample

__all__ = [
    "BACKGROUND",
    "HAND",
    "FirstSamples",
    "NUM_FEATURES",
    "OBJECT",
    "DATA_PROFILES",
    "Camera",
    "FeatureConfig",
    "HandParams",
    "PerturbConfig",
    "Sample",
    "SampleDataset",
    "SpreadSamples",
    "build_dataset",
    "build_features",
    "contact_frame",
    "get_dataset_spec",
    "list_datasets",
    "perturb_hand",
    "register_dataset",
    "vertex_normals",
]
