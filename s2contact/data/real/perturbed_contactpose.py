"""Perturbed ContactPose as ContactOpt wrote it: ``perturbed_contactpose_{train,test}.pkl``.

ContactOpt's ``create_dataset_contactpose.py`` pickles one list with an entry per perturbation:
``{"ho_gt", "ho_aug": contactopt.hand_object.HandObject, "obj_sampled_idx" (2048,),
"hand_feats_aug" (778, 25), "obj_feats_aug" (2048, 25)}``. A HandObject's state holds ``hand_pose``
(18: 3 axis-angle + 15 PCA, mean pose added), ``hand_beta`` (10), ``hand_mTc`` (4, 4: the MANO
output, computed with zero translation, is moved by it), ``hand_verts`` (778, 3), ``hand_joints``
(21, 3, OpenPose order), ``hand_contact`` (778, 1), ``obj_verts``, ``obj_faces``, ``obj_contact``
(V, 1; ContactOpt maps the red channel with a sigmoid through 0.05 and 0.95, not linearly) and, for
the perturbed copy, ``obj_normals``. The ground truth maps to ``hand_*``, the perturbed hand to
``init_hand_*``; the object is untouched. Right hands only: an entry whose ``is_left`` is true is
refused, naming the file and the entry (the right-hand MANO would read it as a right hand). The
pickle stores vertices, so no MANO file is needed; `hand_params` are re-expressed in the sample
frame (the object frame, `obj_pose` the identity).
The object's name is not stored: it is read off the vertex count as ContactOpt does
(``unknown_<V>_verts`` for a count that is none of ContactPose's objects).

Memory: the train file is about 40 GB and ContactOpt needs about 64 GB of RAM to load it. The
format forces a single load: it is one pickled list, so unpickling must build all of it at once
(there is no record boundary to stream on). This loader reads the file as a stream (no second copy
of its bytes), through a restricted unpickler (NumPy arrays and a stand-in for HandObject only),
then keeps one object mesh per grasp (the pickle shares ``ho_gt`` among a grasp's perturbations) and
two hands per entry, drops the precomputed features, sampled indices and per-entry object normals,
and releases the raw list: the peak is that of the whole file, what stays is a fraction of it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from s2contact.data.real.common import as_array, check_mesh, get_field, load_pickle, require_dir
from s2contact.data.registry import SampleDataset, register_dataset
from s2contact.data.sample import HAND_JOINTS, HAND_VERTICES, HandParams, Sample
from s2contact.data.transforms import reframe_hand, transform_points
from s2contact.geometry.objects import diameter
from s2contact.util.safe_pickle import LoaderError

PERTURBED_SPLITS = ("train", "test")
FILES = {"train": "perturbed_contactpose_train.pkl", "test": "perturbed_contactpose_test.pkl"}
HAND_OBJECT = ("contactopt.hand_object", "HandObject")
NCOMPS = 15
# ContactOpt identifies ContactPose objects by their vertex count (util.verts_to_name)
OBJECT_BY_VERTEX_COUNT = {
    100597: "mouse",
    29537: "binoculars",
    100150: "bowl",
    120611: "camera",
    64874: "cell_phone",
    177582: "cup",
    22316: "eyeglasses",
    46334: "flashlight",
    35949: "hammer",
    93324: "headphones",
    19962: "knife",
    169964: "mug",
    57938: "pan",
    95822: "ps_controller",
    57824: "scissors",
    144605: "stapler",
    19708: "toothbrush",
    42394: "toothpaste",
    126627: "utah_teapot",
    90926: "water_bottle",
    104201: "wine_glass",
    108248: "door_knob",
    71188: "light_bulb",
    42232: "banana",
    93361: "apple",
}


class HandObjectState:
    """Stand-in for ContactOpt's HandObject: unpickling fills its ``__dict__`` and runs nothing."""


@dataclass(frozen=True)
class PerturbedContactPoseConfig:
    """`file`: another pickle of the same layout in `root` (e.g. ContactOpt's unperturbed
    ``contactpose_test.pkl``) instead of the split's ``perturbed_contactpose_<split>.pkl``."""

    file: str | None = None


@dataclass(frozen=True)
class _Hand:
    verts: np.ndarray
    joints: np.ndarray
    params: HandParams


@dataclass(frozen=True)
class _Grasp:
    name: str
    verts: np.ndarray
    faces: np.ndarray
    contact: np.ndarray
    hand: _Hand
    hand_contact: np.ndarray


def _state(record: Any, key: str, source: str) -> dict[str, Any]:
    value = get_field(record, key, source)
    if not isinstance(value, HandObjectState):
        raise LoaderError(f"{source}: field {key!r} must be a {'.'.join(HAND_OBJECT)}, got {type(value).__name__}")
    return vars(value)


def _hand(state: dict[str, Any], source: str) -> _Hand:
    is_left = state.get("is_left")  # ContactOpt's HandObject: None or False for its right hands
    if not (is_left is None or (isinstance(is_left, (bool, np.bool_)) and not is_left)):
        raise LoaderError(
            f"{source}: field 'is_left' is {is_left!r}, expected False: a left hand, which this loader would read as a right one "
            "(ContactOpt's Perturbed ContactPose holds right hands only)"
        )
    verts = as_array(get_field(state, "hand_verts", source), source, "hand_verts", (HAND_VERTICES, 3))
    joints = as_array(get_field(state, "hand_joints", source), source, "hand_joints", (HAND_JOINTS, 3))
    pose = as_array(get_field(state, "hand_pose", source), source, "hand_pose", (3 + NCOMPS,))
    betas = as_array(get_field(state, "hand_beta", source), source, "hand_beta", (10,))
    mTc = as_array(get_field(state, "hand_mTc", source), source, "hand_mTc", (4, 4))
    native = HandParams(pose[:3], pose[3:], betas, np.zeros(3), "mano", NCOMPS, flat_hand_mean=False)
    params = reframe_hand(native, mTc, transform_points(np.linalg.inv(mTc), joints[0]))
    return _Hand(verts.astype(np.float32), joints.astype(np.float32), params)


def _grasp(state: dict[str, Any], source: str) -> _Grasp:
    verts, faces = check_mesh(
        get_field(state, "obj_verts", source), get_field(state, "obj_faces", source), source, names=("obj_verts", "obj_faces")
    )
    contact = as_array(get_field(state, "obj_contact", source), source, "obj_contact", (len(verts),))
    hand_contact = as_array(get_field(state, "hand_contact", source), source, "hand_contact", (HAND_VERTICES,))
    name = OBJECT_BY_VERTEX_COUNT.get(len(verts), f"unknown_{len(verts)}_verts")
    return _Grasp(name, verts, faces, contact.astype(np.float32), _hand(state, source), hand_contact.astype(np.float32))


def read_perturbed(path: Path) -> tuple[list[_Grasp], list[tuple[int, _Hand]]]:
    """The grasps (deduplicated) and, per entry, (grasp index, perturbed hand) of one pickle."""
    data = load_pickle(path, "ContactOpt Perturbed ContactPose pickle", {HAND_OBJECT: HandObjectState})
    if not isinstance(data, list) or not data:
        raise LoaderError(f"{path}: expected a non-empty list of samples, got {type(data).__name__}")
    grasps: list[_Grasp] = []
    by_id: dict[int, int] = {}
    entries = []
    for i, record in enumerate(data):
        source = f"{path} entry {i}"
        gt, aug = _state(record, "ho_gt", source), _state(record, "ho_aug", source)
        if id(gt) not in by_id:  # the same HandObject (hence __dict__) for all perturbations of a grasp
            by_id[id(gt)] = len(grasps)
            grasps.append(_grasp(gt, f"{source} ho_gt"))
        entries.append((by_id[id(gt)], _hand(aug, f"{source} ho_aug")))
    return grasps, entries


class PerturbedContactPoseDataset(SampleDataset):
    """One entry per perturbation (16 per training grasp, 4 per test grasp in ContactOpt's files)."""

    name = "perturbed_contactpose"

    def __init__(self, root: Path, split: str, cfg: PerturbedContactPoseConfig = PerturbedContactPoseConfig()):
        if split not in PERTURBED_SPLITS:
            raise ValueError(f"Perturbed ContactPose has no split {split!r}; its splits are {', '.join(PERTURBED_SPLITS)}")
        self.split = split
        self.path = require_dir(root, "Perturbed ContactPose root") / (cfg.file or FILES[split])
        self.grasps, self.entries = read_perturbed(self.path)
        self._diameters: dict[int, float] = {}

    def __len__(self) -> int:
        return len(self.entries)

    def __getitem__(self, index: int) -> Sample:
        g_index, aug = self.entries[index]
        g = self.grasps[g_index]
        if g_index not in self._diameters:
            self._diameters[g_index] = diameter(trimesh.Trimesh(g.verts, g.faces, process=False))
        return Sample(
            object_name=g.name,
            obj_verts=g.verts,
            obj_faces=g.faces,
            obj_diameter=self._diameters[g_index],
            obj_pose=np.eye(4),
            hand_verts=g.hand.verts,
            hand_joints=g.hand.joints,
            hand_params=g.hand.params,
            obj_contact=g.contact,
            hand_contact=g.hand_contact,
            init_hand_verts=aug.verts,
            init_hand_joints=aug.joints,
            init_hand_params=aug.params,
            meta={"id": f"{self.path.stem}/{index}", "grasp": g_index, "entry": index, "object": g.name},
        )


@register_dataset(
    "perturbed_contactpose",
    splits=PERTURBED_SPLITS,
    kind="real",
    summary="ContactOpt's Perturbed ContactPose pickles: true and perturbed MANO hands per grasp",
)
def build_perturbed_contactpose(split: str, profile: str, root: Path, **cfg: object) -> PerturbedContactPoseDataset:
    """`profile` is ignored (real data); `cfg` fills `PerturbedContactPoseConfig`."""
    return PerturbedContactPoseDataset(root, split, PerturbedContactPoseConfig(**cfg))
