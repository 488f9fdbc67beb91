"""ContactPose (Brahmbhatt et al. 2020) grasps as `Sample`s, split as ContactOpt splits them.

Layout: ``root/full{p}_{intent}/{object}/`` holds ``{object}.ply`` (the object mesh; thermal contact
in the red channel of its vertex colours), ``annotations.json`` and ``mano_fits_15.json``.

Kept grasps: those whose one valid hand (``annotations.json`` ``hands[i].valid``) is the right hand,
as ContactOpt keeps them. Order: participant 1–50, intent handoff then use (ContactOpt's loop
order), objects sorted by name; the first 80 % are ``train``, the rest ``test`` (1,768 grasps ->
1,414 / 354). ContactOpt lists objects in file-system order, so on the participant that straddles
the 80 % mark the exact grasps may differ from its split; the counts do not.

Sample frame: the object frame of the ``.ply`` (metres), so `obj_pose` is the identity. The hand is
ContactPose's: MANO (15 PCA components, mean pose added) with zero translation, moved by
``hTm = inv(pose_matrix(mTc))``, its joints with ContactPose's own fingertip vertices
(`mano_joints_with_fingertips`; `HandParams.fingertips = "contactpose"`, which refinement keeps).
ContactPose composes ``oTm = oTh · hTm`` with ``oTh`` the identity
unless the hand is flagged ``moving``; ContactOpt uses ``hTm`` alone for every grasp and so does this
loader (`meta["hand_moving"]` says where that differs). Object contact: red channel through
`normalize_thermal`; hand contact: the capsule model at the true pose against the object vertices
and their (trimesh) vertex normals, since ContactPose has no thermal hand contact.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from s2contact.data.grasp import INTENTS
from s2contact.data.real.common import LazyMano, array_field, check_mesh, get_field, pose_matrix, read_json, require_dir
from s2contact.data.registry import SampleDataset, register_dataset
from s2contact.data.sample import Sample
from s2contact.geometry.contact import capsule_contact, normalize_thermal
from s2contact.geometry.objects import diameter, read_trimesh
from s2contact.util.logs import progress
from s2contact.util.safe_pickle import LoaderError, MissingFile

CONTACTPOSE_SPLITS = ("train", "test")
PARTICIPANTS = tuple(range(1, 51))
OBJECTS = (
    "apple",
    "banana",
    "binoculars",
    "bowl",
    "camera",
    "cell_phone",
    "cup",
    "door_knob",
    "eyeglasses",
    "flashlight",
    "hammer",
    "headphones",
    "knife",
    "light_bulb",
    "mouse",
    "mug",
    "pan",
    "ps_controller",
    "scissors",
    "stapler",
    "toothbrush",
    "toothpaste",
    "utah_teapot",
    "water_bottle",
    "wine_glass",
)
NOT_GRASPS = ("hands", "palm_print")  # ContactPose folders of hand-only captures, no object grasp
RIGHT = 1  # hands are listed [left, right]
NCOMPS = 15
MANO_FITS = f"mano_fits_{NCOMPS}.json"


@dataclass(frozen=True)
class ContactPoseConfig:
    """`mano_path`: MANO_RIGHT.pkl (default ``$S2CONTACT_MANO_DIR``); `train_fraction` of the kept
    grasps, in order, train; `participants` scanned."""

    mano_path: str | Path | None = None
    train_fraction: float = 0.8
    participants: tuple[int, ...] = PARTICIPANTS


@dataclass(frozen=True)
class ContactPoseGrasp:
    participant: int
    intent: str
    object: str
    folder: Path
    hand_moving: bool

    @property
    def id(self) -> str:
        return f"full{self.participant}_{self.intent}/{self.object}"


MAX_BETA = 10.0  # MANO shape coefficients are standard deviations: beyond, not a hand


def _hands(path: Path) -> list[dict]:
    hands = get_field(read_json(path, "ContactPose grasp annotations"), "hands", path)
    if not isinstance(hands, list) or len(hands) != 2 or not all(isinstance(h, dict) and isinstance(h.get("valid"), bool) for h in hands):
        raise LoaderError(f"{path}: field 'hands' must be a [left, right] list of dicts with 'valid' true or false")
    return hands


def scan_grasps(root: Path, participants: tuple[int, ...] = PARTICIPANTS) -> list[ContactPoseGrasp]:
    """The right-hand-only grasps under `root`, in (participant, intent, object) order."""
    require_dir(root, "ContactPose data root")
    sessions = [(p, i, root / f"full{p}_{i}") for p in participants for i in sorted(INTENTS)]
    sessions = [s for s in sessions if s[2].is_dir()]
    if not sessions:
        raise MissingFile(f"{root}: no ContactPose grasp folders (full<participant>_<use|handoff>/<object>/)")
    grasps = []
    for p, intent, folder in progress(sessions, desc="ContactPose grasps", leave=False):
        for obj_dir in sorted(d for d in folder.iterdir() if d.is_dir() and d.name not in NOT_GRASPS):
            if obj_dir.name not in OBJECTS:
                raise LoaderError(f"{obj_dir}: unknown ContactPose object {obj_dir.name!r}; known: {', '.join(OBJECTS)}")
            hands = _hands(obj_dir / "annotations.json")
            if [k for k, h in enumerate(hands) if h["valid"]] == [RIGHT]:
                grasps.append(ContactPoseGrasp(p, intent, obj_dir.name, obj_dir, bool(hands[RIGHT].get("moving", False))))
    return grasps


def split_grasps(grasps: list[ContactPoseGrasp], split: str, train_fraction: float) -> list[ContactPoseGrasp]:
    """ContactOpt's rule: the first ``int(n · train_fraction)`` grasps train, the rest test."""
    cut = int(len(grasps) * train_fraction)
    return grasps[:cut] if split == "train" else grasps[cut:]


def load_grasp(grasp: ContactPoseGrasp, mano: LazyMano) -> Sample:
    """One grasp: object mesh with thermal contact, the right hand from its MANO fit, capsule contact."""
    ply = grasp.folder / f"{grasp.object}.ply"
    mesh = read_trimesh(ply, "file (ContactPose contact map)")
    verts, faces = check_mesh(mesh.vertices, mesh.faces, ply)
    if mesh.visual.kind != "vertex":
        raise LoaderError(f"{ply}: no per-vertex colours; ContactPose keeps the contact map in their red channel")
    red = np.asarray(mesh.visual.vertex_colors)[:, 0].astype(np.float32)
    obj_contact = normalize_thermal(torch.from_numpy(red)).numpy()

    fits_path = grasp.folder / MANO_FITS
    fits = read_json(fits_path, "ContactPose MANO fits")
    if not isinstance(fits, list) or len(fits) != 2:
        raise LoaderError(f"{fits_path}: expected a [left, right] list of MANO fits")
    fit = fits[RIGHT]
    if not isinstance(fit, dict) or not fit.get("valid"):
        raise LoaderError(f"{fits_path}: field 'valid' of the right hand's fit is false, but annotations.json marks that hand valid")
    pose = array_field(fit, "pose", fits_path, (3 + NCOMPS,))
    betas = array_field(fit, "betas", fits_path, (10,))
    if np.abs(betas).max() > MAX_BETA:
        raise LoaderError(f"{fits_path}: field 'betas' holds {np.abs(betas).max():.3g}, expected within ±{MAX_BETA:g} standard deviations")
    hTm = np.linalg.inv(pose_matrix(get_field(fit, "mTc", fits_path), fits_path, "mTc"))
    params = mano.params(pose[:3], pose[3:], betas, np.zeros(3))
    hand_verts, hand_joints, hand_params = mano.posed(params, hTm)

    normals = np.asarray(mesh.vertex_normals, dtype=np.float32)
    anchor = np.linalg.norm(normals, axis=1) > 0.5  # unreferenced vertices have no normal, hence no capsule
    hand_contact = capsule_contact(
        torch.from_numpy(hand_verts)[None], torch.from_numpy(verts[anchor])[None], torch.from_numpy(normals[anchor])[None]
    )[0].numpy()
    return Sample(
        object_name=grasp.object,
        obj_verts=verts,
        obj_faces=faces,
        obj_diameter=diameter(mesh),
        obj_pose=np.eye(4),
        hand_verts=hand_verts,
        hand_joints=hand_joints,
        hand_params=hand_params,
        obj_contact=obj_contact,
        hand_contact=hand_contact,
        meta={
            "participant": grasp.participant,
            "intent": grasp.intent,
            "object": grasp.object,
            "id": grasp.id,
            "hand_moving": int(grasp.hand_moving),
        },
    )


class ContactPoseDataset(SampleDataset):
    """ContactPose's right-hand grasps of one split; grasps are listed at construction, read per item."""

    name = "contactpose"

    def __init__(self, root: Path, split: str, cfg: ContactPoseConfig = ContactPoseConfig()):
        if split not in CONTACTPOSE_SPLITS:
            raise ValueError(f"ContactPose has no split {split!r}; its splits are {', '.join(CONTACTPOSE_SPLITS)}")
        self.split = split
        require_dir(root, "ContactPose data root")
        self.mano = LazyMano(self.name, cfg.mano_path, NCOMPS, flat_hand_mean=False, fingertips="contactpose")
        self.grasps = split_grasps(scan_grasps(root, tuple(cfg.participants)), split, cfg.train_fraction)

    def __len__(self) -> int:
        return len(self.grasps)

    def __getitem__(self, index: int) -> Sample:
        return load_grasp(self.grasps[index], self.mano)


@register_dataset(
    "contactpose",
    splits=CONTACTPOSE_SPLITS,
    kind="real",
    summary="ContactPose right-hand grasps: thermal object contact, MANO hands, ContactOpt's 80/20 split",
)
def build_contactpose(split: str, profile: str, root: Path, **cfg: object) -> ContactPoseDataset:
    """`profile` is ignored (real data); `cfg` fills `ContactPoseConfig`."""
    return ContactPoseDataset(root, split, ContactPoseConfig(**cfg))
