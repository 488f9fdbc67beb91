"""HO-3D v2 (Hampali et al. 2020) frames as `Sample`s in the OpenCV camera frame.

Layout: ``root/{train,evaluation}.txt`` list ``SEQ/id``; ``root/<split>/<SEQ>/`` holds
``rgb/<id>.png``, ``depth/<id>.png`` (metres = (R + 256·G) × 0.00012498664727900177),
``seg/<id>.jpg`` (train only, smaller than the RGB: red hand, blue object) and ``meta/<id>.pkl``
(a Python 2 pickle of a dict of NumPy arrays, read by a NumPy-only unpickler). Object models:
``<models_dir>/<objName>/textured_simple.obj`` (default ``root/models``), posed by ``objRot``
(Rodrigues) and ``objTrans``; they are not all watertight and are used as they are (see
`load_object_model`).

Sample frame: HO-3D's 3D annotations are OpenGL-style (z < 0 in front of the camera); everything
is flipped by diag(1, −1, −1) so the sample frame is the OpenCV camera frame and ``camMat``
projects it. Training frames have the hand from MANO (48 axis-angle values, flat mean; handTrans,
handBeta), their `hand_params` re-expressed in the OpenCV frame. Evaluation frames give only the
root joint and a 2D hand box: `hand_verts` is None and those values go to `meta`. No contact labels.
MANO is needed for the training split only.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from s2contact.data.real.common import (
    OPENGL_TO_OPENCV,
    LazyMano,
    ObjectModel,
    array_field,
    get_field,
    load_object_model,
    load_pickle,
    read_image,
    read_rgb,
    require_dir,
    require_file,
)
from s2contact.data.registry import SampleDataset, register_dataset
from s2contact.data.sample import BACKGROUND, HAND, OBJECT, Camera, Sample
from s2contact.data.transforms import rotation_matrix, rt_matrix, transform_points
from s2contact.util.safe_pickle import LoaderError, MissingFile

HO3D_SPLITS = ("train", "evaluation")
DEPTH_SCALE = 0.00012498664727900177  # metres per unit of R + 256·G
SEG_THRESHOLD = 128  # JPEG masks: a channel at or above this is set


@dataclass(frozen=True)
class HO3DConfig:
    """`mano_path`: MANO_RIGHT.pkl (default ``$S2CONTACT_MANO_DIR``; train split only);
    `models_dir`: the YCB models folder (default ``root/models``)."""

    mano_path: str | Path | None = None
    models_dir: str | Path | None = None


def read_frame_list(path: Path) -> list[tuple[str, str]]:
    """``SEQ/id`` lines -> (sequence, frame id) pairs."""
    require_file(path, "HO-3D frame list")
    frames = []
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as err:
        raise LoaderError(f"{path}: not a text file of SEQ/id lines ({err})") from None
    for number, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        parts = line.strip().split("/")
        if len(parts) != 2 or not all(parts) or {".", ".."} & set(parts):
            raise LoaderError(f"{path}: line {number} {line!r} is not SEQ/id")
        frames.append((parts[0], parts[1]))
    if not frames:
        raise LoaderError(f"{path}: lists no frames")
    return frames


def read_depth(path: Path) -> np.ndarray:
    """HO-3D's depth png -> metres (float32); OpenCV reads BGR, so R is channel 2, G channel 1."""
    bgr = read_image(path, "HO-3D depth")
    return ((bgr[:, :, 2].astype(np.float32) + 256.0 * bgr[:, :, 1]) * DEPTH_SCALE).astype(np.float32)


def read_mask(path: Path, height: int, width: int) -> np.ndarray:
    """HO-3D's seg jpg resized (nearest) to the RGB size -> HAND where red, OBJECT where blue."""
    bgr = cv2.resize(read_image(path, "HO-3D segmentation"), (width, height), interpolation=cv2.INTER_NEAREST)
    hand = bgr[:, :, 2] >= SEG_THRESHOLD
    obj = (bgr[:, :, 0] >= SEG_THRESHOLD) & ~hand
    mask = np.full((height, width), BACKGROUND, np.uint8)
    mask[obj], mask[hand] = OBJECT, HAND
    return mask


class HO3DDataset(SampleDataset):
    """HO-3D v2 frames of one split; frames are listed at construction, read per item."""

    name = "ho3d"

    def __init__(self, root: Path, split: str, cfg: HO3DConfig = HO3DConfig()):
        if split not in HO3D_SPLITS:
            raise ValueError(f"HO-3D has no split {split!r}; its splits are {', '.join(HO3D_SPLITS)}")
        self.split = split
        require_dir(root, "HO-3D root")
        self.split_dir = require_dir(root / split, f"HO-3D {split} split")
        self.frames = read_frame_list(root / f"{split}.txt")
        for seq, fid in self.frames:  # every listed frame is there (one stat each), so a sweep does not fail mid-way
            if not (self.split_dir / seq / "meta" / f"{fid}.pkl").is_file():
                raise MissingFile(
                    f"{root / f'{split}.txt'} lists {seq}/{fid}, but {self.split_dir / seq / 'meta' / f'{fid}.pkl'} is missing"
                )
        self.models_dir = Path(cfg.models_dir) if cfg.models_dir is not None else root / "models"
        self.mano = LazyMano(self.name, cfg.mano_path, None, flat_hand_mean=True) if split == "train" else None
        self._models: dict[str, ObjectModel] = {}

    def __len__(self) -> int:
        return len(self.frames)

    def _model(self, name: object, meta_path: Path) -> ObjectModel:
        if not isinstance(name, str):
            raise LoaderError(f"{meta_path}: field 'objName' must be a string, got {type(name).__name__}")
        if name not in self._models:
            path = self.models_dir / name / "textured_simple.obj"
            if not path.is_file():
                raise LoaderError(f"{meta_path}: field 'objName' names an unknown object {name!r} (no model at {path})")
            self._models[name] = load_object_model(path, name)
        return self._models[name]

    def __getitem__(self, index: int) -> Sample:
        seq, fid = self.frames[index]
        folder = self.split_dir / seq
        meta_path = folder / "meta" / f"{fid}.pkl"
        meta = load_pickle(meta_path, "HO-3D frame annotation")
        model = self._model(get_field(meta, "objName", meta_path), meta_path)
        gl_pose = rt_matrix(rotation_matrix(array_field(meta, "objRot", meta_path, (3,))), array_field(meta, "objTrans", meta_path, (3,)))
        obj_pose = OPENGL_TO_OPENCV @ gl_pose
        K = array_field(meta, "camMat", meta_path, (3, 3))
        image = read_rgb(folder / "rgb" / f"{fid}.png", "HO-3D RGB")
        height, width = image.shape[:2]
        depth_path = folder / "depth" / f"{fid}.png"
        depth = read_depth(depth_path)
        if depth.shape != (height, width):
            raise LoaderError(f"{depth_path}: depth is {depth.shape[1]}x{depth.shape[0]}, the RGB {width}x{height}")
        info: dict[str, str | int | float] = {
            "id": f"{self.split}/{seq}/{fid}",
            "sequence": seq,
            "frame": fid,
            "obj_watertight": int(model.watertight),
        }
        hand: dict[str, object] = {}
        if self.mano is not None:  # the training split
            hand_pose = array_field(meta, "handPose", meta_path, (48,))
            params = self.mano.params(
                hand_pose[:3],
                hand_pose[3:],
                array_field(meta, "handBeta", meta_path, (10,)),
                array_field(meta, "handTrans", meta_path, (3,)),
            )
            verts, joints, params = self.mano.posed(params, OPENGL_TO_OPENCV)
            hand = {
                "hand_verts": verts,
                "hand_joints": joints,
                "hand_params": params,
                "mask": read_mask(folder / "seg" / f"{fid}.jpg", height, width),
            }
        else:  # evaluation: the root joint and a 2D box are all there is of the hand
            root_joint = transform_points(OPENGL_TO_OPENCV, array_field(meta, "handJoints3D", meta_path, (3,)))
            box = array_field(meta, "handBoundingBox", meta_path, (4,))
            info |= {f"hand_root_{a}": float(v) for a, v in zip("xyz", root_joint)}
            info |= {f"hand_box_{k}": float(v) for k, v in zip(("x0", "y0", "x1", "y1"), box)}
        return Sample(
            object_name=model.name,
            obj_verts=transform_points(obj_pose, model.verts),
            obj_faces=model.faces,
            obj_diameter=model.diameter,
            obj_pose=obj_pose,
            camera=Camera(K, width, height),
            image=image,
            depth=depth,
            meta=info,
            **hand,
        )


@register_dataset(
    "ho3d",
    splits=HO3D_SPLITS,
    kind="real",
    summary="HO-3D v2 frames in the OpenCV camera frame: RGB-D, masks, MANO hands (train), YCB objects",
)
def build_ho3d(split: str, profile: str, root: Path, **cfg: object) -> HO3DDataset:
    """`profile` is ignored (real data); `cfg` fills `HO3DConfig`."""
    return HO3DDataset(root, split, HO3DConfig(**cfg))
