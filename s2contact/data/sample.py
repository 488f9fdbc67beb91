"""One sample type for every dataset: a hand–object pair with whatever labels and frames it has.

All geometry is in metres in one *sample frame*: the object frame for grasp datasets
(ContactPose-like), the camera frame in the OpenCV convention (x right, y down, z forward) for
video datasets (HO-3D-like, DexYCB-like). Arrays are NumPy (float32 geometry); a field a dataset
does not have is None (HO-3D's training split has no contact labels, ContactPose no images).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import torch

from s2contact.hand.base import HAND_JOINTS, HAND_VERTICES

HAND_PARAM_FIELDS = ("global_orient", "pose", "betas", "transl")  # a hand model's inputs, in call order


def split_params(params: np.ndarray, ncomps: int) -> tuple[np.ndarray, ...]:
    """(N, 3 + ncomps + 10 + 3) rows -> (global_orient, pose, betas, transl), each (N, ·)."""
    c = np.cumsum([3, ncomps, 10, 3])
    return params[:, : c[0]], params[:, c[0] : c[1]], params[:, c[1] : c[2]], params[:, c[2] : c[3]]


@dataclass(frozen=True)
class HandParams:
    """Parameters of a hand model, enough to rebuild the mesh with `s2contact.hand`.

    `model` names the hand model ("synthetic" or "mano"); `pose` holds `ncomps` PCA coefficients
    (or 45 axis-angle values when `ncomps` is None) on top of the mean pose unless `flat_hand_mean`;
    `fingertips` names the dataset's fingertip-joint convention (None: the model's own; MANO's are
    in `s2contact.hand.mano.FINGERTIP_CONVENTIONS`).
    """

    global_orient: np.ndarray  # (3,) axis-angle
    pose: np.ndarray  # (ncomps,) or (45,)
    betas: np.ndarray  # (10,)
    transl: np.ndarray  # (3,)
    model: str = "synthetic"
    ncomps: int | None = 15
    flat_hand_mean: bool = False
    fingertips: str | None = None

    def to_row(self) -> np.ndarray:
        """The row a folder stores, float32 (3 + pose width + 10 + 3,): orientation, pose, shape, translation."""
        return np.concatenate([self.global_orient, self.pose, self.betas, self.transl]).astype(np.float32)

    @classmethod
    def from_row(
        cls, row: np.ndarray, model: str = "synthetic", ncomps: int | None = 15, flat_hand_mean: bool = False, fingertips: str | None = None
    ) -> HandParams:
        """The hand of one stored row (`to_row`'s inverse), the model settings as the folder's header gives them."""
        go, pose, betas, transl = (a[0] for a in split_params(np.asarray(row)[None], ncomps or 45))
        return cls(go, pose, betas, transl, model, ncomps, flat_hand_mean, fingertips)

    def __post_init__(self) -> None:
        width = self.ncomps or 45
        for name, shape in (("global_orient", (3,)), ("pose", (width,)), ("betas", (10,)), ("transl", (3,))):
            value = np.asarray(getattr(self, name), dtype=np.float32)
            if value.shape != shape:
                raise ValueError(f"HandParams.{name} must have shape {shape}, got {value.shape}")
            if not np.isfinite(value).all():
                raise ValueError(f"HandParams.{name} has NaN or infinite values")
            object.__setattr__(self, name, value)

    def model_config(self) -> dict[str, object]:
        """What rebuilds this hand's model: ``build_hand_model(**cfg)`` after popping `model`, and
        the JSON that grasp and pseudo-label folders store (`fingertips` only when set)."""
        cfg: dict[str, object] = {"model": self.model, "ncomps": self.ncomps, "flat_hand_mean": self.flat_hand_mean}
        return cfg if self.fingertips is None else cfg | {"fingertips": self.fingertips}

    def moved(self, global_orient: np.ndarray, transl: np.ndarray, pose: np.ndarray | None = None) -> HandParams:
        """The same hand (shape, model) with another global orientation, translation and pose."""
        return replace(self, global_orient=global_orient, transl=transl, pose=self.pose if pose is None else pose)

    @staticmethod
    def stack(params: Sequence[HandParams], device: torch.device | str | None = None) -> list[torch.Tensor]:
        """(global_orient (B, 3), pose (B, P), betas (B, 10), transl (B, 3)) of `params`: a hand
        model's batched inputs."""
        return [torch.as_tensor(np.stack([getattr(p, k) for p in params]), device=device) for k in HAND_PARAM_FIELDS]


@dataclass(frozen=True)
class Camera:
    """Pinhole camera: intrinsics `K` (3, 3) for points in the OpenCV camera frame, image size."""

    K: np.ndarray
    width: int
    height: int

    def __post_init__(self) -> None:
        K = np.asarray(self.K, dtype=np.float32)
        if K.shape != (3, 3):
            raise ValueError(f"Camera.K must be (3, 3), got {K.shape}")
        object.__setattr__(self, "K", K)


# mask values of `Sample.mask`
BACKGROUND, HAND, OBJECT = 0, 1, 2


@dataclass(frozen=True)
class Sample:
    """One hand–object pair.

    The *ground truth* hand is `hand_verts`/`hand_joints`/`hand_params`; the network's input hand is
    `init_*` when the dataset gives a noisy estimate (Perturbed ContactPose, image-based estimates),
    otherwise the ground truth (see `input_hand`). `obj_pose` maps the object's canonical mesh
    (`obj_verts` are already posed) into the sample frame; `init_obj_pose` is the estimate.
    """

    object_name: str
    obj_verts: np.ndarray  # (V, 3) posed in the sample frame
    obj_faces: np.ndarray  # (F, 3) int64
    obj_diameter: float
    obj_pose: np.ndarray  # (4, 4) canonical object -> sample frame
    hand_verts: np.ndarray | None = None  # (778, 3)
    hand_joints: np.ndarray | None = None  # (21, 3) OpenPose order
    hand_params: HandParams | None = None
    obj_contact: np.ndarray | None = None  # (V,) in [0, 1]
    hand_contact: np.ndarray | None = None  # (778,) in [0, 1]
    init_hand_verts: np.ndarray | None = None
    init_hand_joints: np.ndarray | None = None
    init_hand_params: HandParams | None = None
    init_obj_pose: np.ndarray | None = None  # (4, 4)
    camera: Camera | None = None
    image: np.ndarray | None = None  # (H, W, 3) uint8 RGB
    mask: np.ndarray | None = None  # (H, W) uint8: BACKGROUND, HAND, OBJECT
    depth: np.ndarray | None = None  # (H, W) float32 metres, 0 where unknown
    meta: dict[str, str | int | float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        where = f"sample {self.meta.get('id', self.object_name)!r}"
        check = _Checker(where)
        check.array(self, "obj_verts", (None, 3), np.float32)
        check.array(self, "obj_faces", (None, 3), np.int64)
        check.array(self, "obj_pose", (4, 4), np.float32)
        n_obj = self.obj_verts.shape[0]
        if self.obj_faces.size and (self.obj_faces.min() < 0 or self.obj_faces.max() >= n_obj):
            raise ValueError(f"{where}: obj_faces index outside the {n_obj} object vertices")
        for name in ("hand_verts", "init_hand_verts"):
            check.array(self, name, (HAND_VERTICES, 3), np.float32, optional=True)
        for name in ("hand_joints", "init_hand_joints"):
            check.array(self, name, (HAND_JOINTS, 3), np.float32, optional=True)
        check.array(self, "obj_contact", (n_obj,), np.float32, optional=True, unit=True)
        check.array(self, "hand_contact", (HAND_VERTICES,), np.float32, optional=True, unit=True)
        check.array(self, "init_obj_pose", (4, 4), np.float32, optional=True)
        if self.image is not None:
            check.array(self, "image", (None, None, 3), np.uint8)
            h, w = self.image.shape[:2]
            check.array(self, "mask", (h, w), np.uint8, optional=True)
            check.array(self, "depth", (h, w), np.float32, optional=True)

    @property
    def input_hand(self) -> tuple[np.ndarray, np.ndarray]:
        """(vertices (778, 3), joints (21, 3)) the network sees: the estimate if any, else the truth."""
        if self.init_hand_verts is not None:
            return self.init_hand_verts, self.init_hand_joints
        if self.hand_verts is None:
            raise ValueError(f"sample {self.meta.get('id', self.object_name)!r} has no hand")
        return self.hand_verts, self.hand_joints

    @property
    def input_obj_verts(self) -> np.ndarray:
        """(V, 3) object vertices the network sees: moved to the estimated pose `init_obj_pose` when
        there is one (image-based estimates), else the true ones."""
        if self.init_obj_pose is None:
            return self.obj_verts
        move = self.init_obj_pose.astype(np.float64) @ np.linalg.inv(self.obj_pose.astype(np.float64))
        return (self.obj_verts @ move[:3, :3].T + move[:3, 3]).astype(np.float32)

    def replace(self, **changes: object) -> Sample:
        return replace(self, **changes)


class _Checker:
    """Converts fields in place (frozen dataclass) and raises errors naming sample and field."""

    def __init__(self, where: str):
        self.where = where

    def array(self, obj: Sample, name: str, shape: tuple[int | None, ...], dtype: type, optional: bool = False, unit: bool = False) -> None:
        value = getattr(obj, name)
        if value is None:
            if optional:
                return
            raise ValueError(f"{self.where}: field {name!r} is required")
        value = np.asarray(value)
        if value.ndim != len(shape) or any(s is not None and s != v for s, v in zip(shape, value.shape)):
            want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
            raise ValueError(f"{self.where}: field {name!r} must have shape {want}, got {value.shape}")
        value = np.array(value, dtype=dtype)  # an own, writable copy (datasets hand out memory-mapped views)
        if value.dtype.kind == "f" and not np.isfinite(value).all():
            raise ValueError(f"{self.where}: field {name!r} has NaN or infinite values")
        if unit and value.size and (value.min() < 0 or value.max() > 1):
            raise ValueError(f"{self.where}: field {name!r} must lie in [0, 1], got [{value.min():.3g}, {value.max():.3g}]")
        object.__setattr__(obj, name, value)
