"""DexYCB (Chao et al. 2021) frames as `Sample`s in the OpenCV camera frame, with the s0 split.

Layout: ``root/<subject>/<sequence>/meta.yml`` (serials, num_frames, ycb_ids, ycb_grasp_ind,
mano_sides, mano_calib), ``<sequence>/<serial>/color_%06d.jpg``, ``aligned_depth_to_color_%06d.png``
(uint16 mm), ``labels_%06d.npz`` (seg: 0 background, 1–21 YCB ids, 255 hand; pose_y (n_obj, 3, 4);
pose_m (1, 51) = 3 global orient + 45 PCA + 3 translation; joint_3d (1, 21, 3), −1 when the hand is
missing), ``root/calibration/intrinsics/<serial>_640x480.yml`` (color fx, fy, ppx, ppy),
``root/calibration/mano_<calib>/mano.yml`` (betas), ``<models_dir>/<ycb>/textured_simple.obj``.

Split: dex-ycb-toolkit's default setup s0 ("seen subjects, views and objects"): with the subject's
position in the toolkit's list of ten and the sequence's position in its sorted folder (100 per
subject), sequences with position % 5 != 4 train; the others are ``s0_val`` for the first two
subjects and ``s0_test`` for the rest. Every camera of a sequence is used.

Samples: one per (sequence, camera, frame); the object is the grasped one,
``ycb_ids[ycb_grasp_ind]`` (the mask marks it OBJECT, the hand HAND, all else BACKGROUND). The hand
is MANO with 45 PCA components and the mean pose, already in the camera frame. Frames whose
joint_3d is all −1 have no hand and are skipped (counted in `skipped_frames`, logged once), as are
left-hand sequences (`skipped_left_sequences`): the MANO loader reads the right-hand model only.
Building the index reads joint_3d of every label file of the split (a long scan on the full set).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from s2contact.data.real.common import (
    LazyMano,
    ObjectModel,
    array_field,
    as_array,
    get_field,
    load_object_model,
    read_image,
    read_npz,
    read_rgb,
    read_yaml,
    require_dir,
)
from s2contact.data.registry import SampleDataset, register_dataset
from s2contact.data.sample import BACKGROUND, HAND, OBJECT, Camera, Sample
from s2contact.data.transforms import rt_matrix, transform_points
from s2contact.util.logs import progress
from s2contact.util.safe_pickle import LoaderError, MissingFile

log = logging.getLogger(__name__)

DEXYCB_SPLITS = ("s0_train", "s0_val", "s0_test")
# the released dataset's subject folders (dex-ycb-toolkit's names), in the toolkit's order
SUBJECTS = tuple(
    f"{date}-subject-{i:02d}"
    for i, date in enumerate(
        ("20200709", "20200813", "20200820", "20200903", "20200908", "20200918", "20200928", "20201002", "20201015", "20201022"), 1
    )
)
# the same subjects under their pre-release names, still accepted
PRE_RELEASE_SUBJECTS = (
    "20200709-weiy",
    "20200813-ceppner",
    "20200820-amousavian",
    "20200903-ynarang",
    "20200908-yux",
    "20200918-ftozetoramos",
    "20200928-ahanda",
    "20201002-dieterf",
    "20201015-ychao",
    "20201022-lmanuelli",
)
YCB_CLASSES = {
    1: "002_master_chef_can",
    2: "003_cracker_box",
    3: "004_sugar_box",
    4: "005_tomato_soup_can",
    5: "006_mustard_bottle",
    6: "007_tuna_fish_can",
    7: "008_pudding_box",
    8: "009_gelatin_box",
    9: "010_potted_meat_can",
    10: "011_banana",
    11: "019_pitcher_base",
    12: "021_bleach_cleanser",
    13: "024_bowl",
    14: "025_mug",
    15: "035_power_drill",
    16: "036_wood_block",
    17: "037_scissors",
    18: "040_large_marker",
    19: "051_large_clamp",
    20: "052_extra_large_clamp",
    21: "061_foam_brick",
}
SEG_HAND = 255
NCOMPS = 45
SEQUENCES_PER_SUBJECT = 100


def _whole(meta: object, key: str, path: Path, many: bool = False) -> Any:
    """Field `key` of a meta.yml: a whole number (`many`: a non-empty list of them); ValueError
    naming the file and the field otherwise."""
    value = get_field(meta, key, path)
    items = value if many and isinstance(value, list) and value else [value]
    if (many and not isinstance(value, list)) or not all(isinstance(v, int) and not isinstance(v, bool) for v in items):
        want = "a non-empty list of whole numbers" if many else "a whole number"
        raise LoaderError(f"{path}: field {key!r} is {value!r}, expected {want}")
    return value


@dataclass(frozen=True)
class DexYCBConfig:
    """`mano_path`: MANO_RIGHT.pkl (default ``$S2CONTACT_MANO_DIR``); `models_dir`: the YCB models
    (default ``root/models``)."""

    mano_path: str | Path | None = None
    models_dir: str | Path | None = None


def s0_split(subject_index: int, sequence_index: int) -> str:
    """dex-ycb-toolkit's s0: sequence position % 5 == 4 is held out, as val for subjects 0–1 and as
    test for subjects 2–9; the rest train."""
    if sequence_index % 5 != 4:
        return "s0_train"
    return "s0_val" if subject_index < 2 else "s0_test"


@dataclass(frozen=True)
class _Sequence:
    folder: Path
    object_id: int  # YCB class id of the grasped object
    grasp_index: int  # its row in pose_y
    n_objects: int
    betas: np.ndarray


@dataclass(frozen=True)
class _Frame:
    sequence: int
    serial: str
    frame: int


class DexYCBDataset(SampleDataset):
    """DexYCB frames of one s0 split that have a hand; the index is built at construction."""

    name = "dexycb"

    def __init__(self, root: Path, split: str, cfg: DexYCBConfig = DexYCBConfig()):
        if split not in DEXYCB_SPLITS:
            raise ValueError(f"DexYCB has no split {split!r}; its splits are {', '.join(DEXYCB_SPLITS)}")
        self.split = split
        self.root = require_dir(root, "DexYCB root")
        self.models_dir = Path(cfg.models_dir) if cfg.models_dir is not None else root / "models"
        self.mano = LazyMano(self.name, cfg.mano_path, NCOMPS, flat_hand_mean=False)
        self.sequences: list[_Sequence] = []
        self.frames: list[_Frame] = []
        self.skipped_frames = 0
        self.skipped_left_sequences = 0
        self._cameras: dict[str, np.ndarray] = {}
        self._models: dict[int, ObjectModel] = {}
        self._index()
        if self.skipped_frames or self.skipped_left_sequences:
            log.warning(
                "dexycb %s: skipped %d frames without a hand (joint_3d all -1) and %d left-hand sequences",
                split,
                self.skipped_frames,
                self.skipped_left_sequences,
            )

    def _index(self) -> None:
        subjects = []
        for i, names in enumerate(zip(SUBJECTS, PRE_RELEASE_SUBJECTS)):
            found = [self.root / n for n in names if (self.root / n).is_dir()]
            if len(found) == 2:
                raise LoaderError(f"{self.root}: subject {i + 1} is there twice, as {names[0]}/ and {names[1]}/; keep one")
            subjects += [(i, found[0])] if found else []
        if not subjects:
            raise MissingFile(
                f"{self.root}: no DexYCB subject folders; looked for the released names {', '.join(SUBJECTS)} "
                f"and the pre-release names {', '.join(PRE_RELEASE_SUBJECTS)}"
            )
        todo = []
        for s_index, subject in subjects:
            folders = sorted(d for d in subject.iterdir() if d.is_dir())
            if len(folders) != SEQUENCES_PER_SUBJECT:
                log.warning(
                    "dexycb: %s has %d sequences, not %d: the s0 split uses their sorted positions",
                    subject,
                    len(folders),
                    SEQUENCES_PER_SUBJECT,
                )
            todo += [f for q, f in enumerate(folders) if s0_split(s_index, q) == self.split]
        for folder in progress(todo, desc=f"DexYCB {self.split} labels", leave=False):
            self._index_sequence(folder)

    def _index_sequence(self, folder: Path) -> None:
        meta_path = folder / "meta.yml"
        meta = read_yaml(meta_path, "DexYCB sequence meta")
        sides = get_field(meta, "mano_sides", meta_path)
        if not isinstance(sides, list) or not sides:
            raise LoaderError(f"{meta_path}: field 'mano_sides' must be a non-empty list such as [right]")
        if sides[0] != "right":
            self.skipped_left_sequences += 1
            return
        ycb_ids = _whole(meta, "ycb_ids", meta_path, many=True)
        grasp = _whole(meta, "ycb_grasp_ind", meta_path)
        if not 0 <= grasp < len(ycb_ids):
            raise LoaderError(f"{meta_path}: field 'ycb_grasp_ind' {grasp} is outside ycb_ids {ycb_ids}")
        if ycb_ids[grasp] not in YCB_CLASSES:
            raise LoaderError(f"{meta_path}: field 'ycb_ids' holds unknown YCB object id {ycb_ids[grasp]} (known: 1-21)")
        calib = get_field(meta, "mano_calib", meta_path)
        if not isinstance(calib, list) or not calib or not isinstance(calib[0], str):
            raise LoaderError(f"{meta_path}: field 'mano_calib' must be a non-empty list of calibration names, got {calib!r}")
        calib = calib[0]
        mano_path = self.root / "calibration" / f"mano_{calib}" / "mano.yml"
        betas = array_field(read_yaml(mano_path, "DexYCB MANO calibration"), "betas", mano_path, (10,))
        seq = len(self.sequences)
        self.sequences.append(_Sequence(folder, ycb_ids[grasp], grasp, len(ycb_ids), betas))
        serials = get_field(meta, "serials", meta_path)
        if not isinstance(serials, list) or not serials or not all(isinstance(s, (str, int)) and not isinstance(s, bool) for s in serials):
            raise LoaderError(f"{meta_path}: field 'serials' must be a non-empty list of camera serials, got {serials!r}")
        frames = _whole(meta, "num_frames", meta_path)
        if frames < 1:
            raise LoaderError(f"{meta_path}: field 'num_frames' is {frames}, expected a whole number >= 1")
        for serial in (str(s) for s in serials):
            camera = require_dir(folder / serial, "DexYCB camera folder")
            self._intrinsics(serial)
            for f in range(frames):
                label_path = camera / f"labels_{f:06d}.npz"
                joints = read_npz(label_path, ("joint_3d",), "DexYCB labels")["joint_3d"]
                if np.all(joints == -1):
                    self.skipped_frames += 1
                else:
                    self.frames.append(_Frame(seq, serial, f))

    def _intrinsics(self, serial: str) -> np.ndarray:
        if serial not in self._cameras:
            path = self.root / "calibration" / "intrinsics" / f"{serial}_640x480.yml"
            color = get_field(read_yaml(path, "DexYCB camera intrinsics"), "color", path)
            fx, fy, cx, cy = (float(get_field(color, k, f"{path} (color)")) for k in ("fx", "fy", "ppx", "ppy"))
            self._cameras[serial] = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]])
        return self._cameras[serial]

    def _model(self, object_id: int) -> ObjectModel:
        if object_id not in self._models:
            name = YCB_CLASSES[object_id]
            self._models[object_id] = load_object_model(self.models_dir / name / "textured_simple.obj", name)
        return self._models[object_id]

    def __len__(self) -> int:
        return len(self.frames)

    def __getitem__(self, index: int) -> Sample:
        fr = self.frames[index]
        seq = self.sequences[fr.sequence]
        camera = seq.folder / fr.serial
        label_path = camera / f"labels_{fr.frame:06d}.npz"
        labels = read_npz(label_path, ("seg", "pose_y", "pose_m"), "DexYCB labels")
        pose_y = as_array(labels["pose_y"], label_path, "pose_y", (seq.n_objects, 3, 4))
        pose_m = as_array(labels["pose_m"], label_path, "pose_m", (1, 51))[0]
        image = read_rgb(camera / f"color_{fr.frame:06d}.jpg", "DexYCB colour image")
        height, width = image.shape[:2]
        depth_path = camera / f"aligned_depth_to_color_{fr.frame:06d}.png"
        depth = read_image(depth_path, "DexYCB depth", cv2.IMREAD_ANYDEPTH).astype(np.float32) / 1000.0
        seg = labels["seg"]
        for path, array, what in ((depth_path, depth, "depth"), (label_path, seg, "field 'seg'")):
            if array.shape != (height, width):
                raise LoaderError(f"{path}: {what} has shape {array.shape}, the colour image ({height}, {width})")
        mask = np.full((height, width), BACKGROUND, np.uint8)
        mask[seg == seq.object_id], mask[seg == SEG_HAND] = OBJECT, HAND

        model = self._model(seq.object_id)
        obj_pose = rt_matrix(pose_y[seq.grasp_index, :, :3], pose_y[seq.grasp_index, :, 3])
        params = self.mano.params(pose_m[:3], pose_m[3:48], seq.betas, pose_m[48:])
        hand_verts, hand_joints = self.mano(params)
        return Sample(
            object_name=model.name,
            obj_verts=transform_points(obj_pose, model.verts),
            obj_faces=model.faces,
            obj_diameter=model.diameter,
            obj_pose=obj_pose,
            hand_verts=hand_verts,
            hand_joints=hand_joints,
            hand_params=params,
            camera=Camera(self._intrinsics(fr.serial), width, height),
            image=image,
            mask=mask,
            depth=depth,
            meta={
                "id": f"{seq.folder.parent.name}/{seq.folder.name}/{fr.serial}/{fr.frame:06d}",
                "subject": seq.folder.parent.name,
                "sequence": seq.folder.name,
                "serial": fr.serial,
                "frame": fr.frame,
                "obj_watertight": int(model.watertight),
            },
        )


@register_dataset(
    "dexycb",
    splits=DEXYCB_SPLITS,
    kind="real",
    summary="DexYCB s0 frames with a right hand, OpenCV camera frame: RGB-D, masks, MANO hands, YCB objects",
)
def build_dexycb(split: str, profile: str, root: Path, **cfg: object) -> DexYCBDataset:
    """`profile` is ignored (real data); `cfg` fills `DexYCBConfig`."""
    return DexYCBDataset(root, split, DexYCBConfig(**cfg))
