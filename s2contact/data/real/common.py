"""What the real-dataset loaders share: checked file reading, restricted unpickling, poses, MANO.

Every reader raises an error that names the file (and the field) it could not use, so a broken
copy of a dataset is found by path rather than by a stack trace deep inside NumPy or trimesh.
"""

from __future__ import annotations

import json
import zipfile
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
import yaml

from s2contact.data.sample import HandParams
from s2contact.data.transforms import reframe_hand, rt_matrix, transform_points
from s2contact.geometry.objects import MAX_EXTENT_M, diameter, read_trimesh
from s2contact.hand.mano import MANO, resolve_mano_path
from s2contact.util.safe_pickle import LoaderError, MissingFile, safe_load

OPENGL_TO_OPENCV = np.diag([1.0, -1.0, -1.0, 1.0])
"""Flips y and z: OpenGL camera coordinates (z < 0 in front) -> OpenCV (z > 0 in front)."""


# ------------------------------------------------------------------ files
def require_dir(path: Path, what: str) -> Path:
    if not path.is_dir():
        raise MissingFile(f"{path}: no such folder ({what})")
    return path


def require_file(path: Path, what: str) -> Path:
    if not path.is_file():
        raise MissingFile(f"{path}: no such file ({what})")
    return path


def read_json(path: Path, what: str) -> Any:
    require_file(path, what)
    try:
        return json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise LoaderError(f"{path}: not valid JSON, truncated or corrupt? ({err})") from err


def read_yaml(path: Path, what: str) -> Any:
    require_file(path, what)
    try:
        return yaml.safe_load(path.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as err:
        raise LoaderError(f"{path}: not valid YAML, truncated or corrupt? ({err})") from err


def read_npz(path: Path, keys: Sequence[str], what: str) -> dict[str, np.ndarray]:
    """The arrays `keys` of an ``.npz`` (no pickled objects allowed)."""
    require_file(path, what)
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in keys if k in data.files}
    except (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError) as err:
        raise LoaderError(f"{path}: not a readable .npz, truncated or corrupt? ({err})") from err
    missing = [k for k in keys if k not in arrays]
    if missing:
        raise LoaderError(f"{path}: field(s) {', '.join(map(repr, missing))} missing ({what})")
    return arrays


def read_image(path: Path, what: str, flags: int = cv2.IMREAD_COLOR) -> np.ndarray:
    """`cv2.imread` with an error naming the file; colour images come back in OpenCV's BGR order."""
    require_file(path, what)
    image = cv2.imread(str(path), flags)
    if image is None:
        raise LoaderError(f"{path}: could not be decoded as an image ({what})")
    return image


def read_rgb(path: Path, what: str) -> np.ndarray:
    return np.ascontiguousarray(read_image(path, what)[:, :, ::-1])


# ------------------------------------------------------------------ restricted unpickling
def load_pickle(path: Path, what: str, classes: Mapping[tuple[str, str], type] | None = None) -> Any:
    """Unpickle `path` memory-safely (`s2contact.util.safe_pickle`): NumPy arrays rebuilt from checked
    buffers and the stand-in `classes` ((module, name) -> class) only, nothing allocated beyond what
    the file could hold. Every error is a `LoaderError` (a ValueError) naming the file:
    `DisallowedGlobal` for anything else it refers to, `PickleTooLarge` for a size it asks for.
    Read as a stream."""
    require_file(path, what)
    with path.open("rb") as f:
        return safe_load(f, path, classes)


# ------------------------------------------------------------------ fields
def get_field(record: Any, key: str, source: str | Path) -> Any:
    """`record[key]` with an error naming the file and field when `record` is not a mapping or
    lacks the field (or holds None there)."""
    if not isinstance(record, Mapping):
        raise LoaderError(f"{source}: expected a mapping with field {key!r}, got {type(record).__name__}")
    if key not in record:
        raise LoaderError(f"{source}: field {key!r} is missing")
    if record[key] is None:
        raise LoaderError(f"{source}: field {key!r} is None (not annotated)")
    return record[key]


def as_array(value: Any, source: str | Path, name: str, shape: tuple[int | None, ...]) -> np.ndarray:
    """`value` as float64 of `shape` (None: any length), finite. Singleton axes are squeezed or added
    when the values fit (HO-3D stores some vectors as (3, 1))."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise LoaderError(f"{source}: field {name!r} is not numeric ({err})") from err
    core = tuple(s for s in shape if s != 1)
    if not _fits(arr.shape, shape) and _fits(np.squeeze(arr).shape, core) and None not in shape:
        arr = arr.reshape(shape)
    if not _fits(arr.shape, shape):
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise LoaderError(f"{source}: field {name!r} must have shape {want}, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise LoaderError(f"{source}: field {name!r} has NaN or infinite values")
    return arr


def array_field(record: Any, key: str, source: str | Path, shape: tuple[int | None, ...]) -> np.ndarray:
    """`record`'s field `key` as a finite float64 array of `shape` (`as_array`); errors name `source` and `key`."""
    return as_array(get_field(record, key, source), source, key, shape)


def _fits(got: tuple[int, ...], want: tuple[int | None, ...]) -> bool:
    return len(got) == len(want) and all(w is None or g == w for g, w in zip(got, want))


# ------------------------------------------------------------------ poses
def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) -> rotation matrix (3, 3); `q` is normalised first."""
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def pose_matrix(pose: Any, source: str | Path, name: str) -> np.ndarray:
    """A ``{rotation: quaternion (w, x, y, z), translation: [3]}`` dict -> 4x4 matrix."""
    if not isinstance(pose, Mapping):
        raise LoaderError(f"{source}: field {name!r} must be a dict {{rotation, translation}}, got {type(pose).__name__}")
    q = array_field(pose, "rotation", f"{source} ({name})", (4,))
    if np.linalg.norm(q) < 1e-8:
        raise LoaderError(f"{source}: field {name!r} has a zero rotation quaternion")
    return rt_matrix(quat_to_matrix(q), array_field(pose, "translation", f"{source} ({name})", (3,)))


# ------------------------------------------------------------------ hands
@dataclass
class LazyMano:
    """A dataset's MANO layer: the file is found (or a clear error raised) when the dataset is
    built; the layer itself is built once, on first use. `fingertips` is the dataset's own
    fingertip-joint convention (None: manopth's), carried into every `HandParams` it makes."""

    dataset: str
    path: str | Path | None
    ncomps: int | None
    flat_hand_mean: bool
    fingertips: str | None = None

    def __post_init__(self) -> None:
        try:
            self.path = resolve_mano_path(self.path)
        except FileNotFoundError as err:
            raise MissingFile(f"dataset {self.dataset!r} needs MANO to turn its hand parameters into vertices. {err}") from None
        self._layer: MANO | None = None

    def params(self, global_orient: np.ndarray, pose: np.ndarray, betas: np.ndarray, transl: np.ndarray) -> HandParams:
        return HandParams(global_orient, pose, betas, transl, "mano", self.ncomps, self.flat_hand_mean, self.fingertips)

    def __call__(self, params: HandParams) -> tuple[np.ndarray, np.ndarray]:
        """Vertices (778, 3) and joints (21, 3, OpenPose order) of `params`, float32 metres."""
        if self._layer is None:
            tips = {} if self.fingertips is None else {"fingertips": self.fingertips}
            self._layer = MANO(self.path, ncomps=self.ncomps, flat_hand_mean=self.flat_hand_mean, **tips)
        args = (params.global_orient, params.pose, params.betas, params.transl)
        with torch.no_grad():
            out = self._layer(*(torch.as_tensor(a).unsqueeze(0) for a in args))
        return out.vertices[0].numpy(), out.joints[0].numpy()

    def posed(self, params: HandParams, T: np.ndarray) -> tuple[np.ndarray, np.ndarray, HandParams]:
        """The hand of `params` moved by `T` (4, 4): vertices, joints, and the parameters that give
        that hand directly (so `Sample.hand_params` rebuilds the sample's hand)."""
        verts, joints = self(params)
        moved = reframe_hand(params, T, joints[0].astype(np.float64))
        return transform_points(T, verts).astype(np.float32), transform_points(T, joints).astype(np.float32), moved


# ------------------------------------------------------------------ object models
@dataclass(frozen=True)
class ObjectModel:
    """A canonical object mesh as the dataset gives it (vertices in file order, not re-centred)."""

    name: str
    verts: np.ndarray  # (V, 3) float32 metres
    faces: np.ndarray  # (F, 3) int64
    diameter: float
    watertight: bool


def check_mesh(verts: Any, faces: Any, source: str | Path, names: tuple[str, str] = ("vertices", "faces")) -> tuple[np.ndarray, np.ndarray]:
    """Float32 vertices (V, 3), finite, and int64 faces (F ≥ 1, 3) that index them; `names` are the
    fields as the file calls them, for the errors."""
    v = as_array(verts, source, names[0], (None, 3)).astype(np.float32)
    f = np.asarray(faces)
    if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0 or f.dtype.kind not in "iu":
        raise LoaderError(f"{source}: field {names[1]!r} must be a non-empty (F, 3) integer array, got {f.shape} {f.dtype}")
    f = f.astype(np.int64)
    if f.min() < 0 or f.max() >= len(v):
        raise LoaderError(f"{source}: field {names[1]!r} indexes outside the {len(v)} {names[0]}")
    return v, f


def load_object_model(path: Path, name: str) -> ObjectModel:
    """A YCB ``textured_simple.obj`` (metres) with the file's vertices, textures skipped.

    Some YCB models are not watertight; they are kept as they are (not repaired, not re-centred,
    since the datasets' object poses refer to the file's coordinates) and `watertight` says so:
    the intersection-volume metric then uses the mesh as is.
    """
    mesh = read_trimesh(path, f"file (model of object {name!r})", skip_materials=True, maintain_order=True)
    verts, faces = check_mesh(mesh.vertices, mesh.faces, path)
    if np.ptp(verts, axis=0).max() > MAX_EXTENT_M:
        raise LoaderError(f"{path}: largest extent {np.ptp(verts, axis=0).max():.3g} m is implausible; is it in millimetres?")
    return ObjectModel(name, verts, faces, diameter(mesh), bool(mesh.is_watertight))
