"""MANO (Romero et al. 2017) from the user's own right-hand file, without chumpy.

MANO cannot ship with this project (licence): download ``MANO_RIGHT.pkl`` from
https://mano.is.tue.mpg.de (the "Models & Code" archive, ``mano_v1_2/models/``) and pass its path,
or put it in the folder named by ``$S2CONTACT_MANO_DIR``. The file is a Python 2 pickle whose arrays
are partly chumpy objects; `s2contact.util.safe_pickle` reads it, allowing only NumPy arrays (rebuilt
from checked buffers), SciPy's CSC matrix (rebuilt and fully checked before it is densified) and a
stand-in for chumpy's ``Ch`` that keeps its array, so nothing in the file runs or corrupts memory.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from s2contact.hand.base import HAND_FACES, HAND_VERTICES, cap_boundary
from s2contact.hand.lbs import SkinnedHand
from s2contact.util.safe_pickle import CSCState, LoaderError, dense, safe_load

MANO_ENV = "S2CONTACT_MANO_DIR"
MANO_URL = "https://mano.is.tue.mpg.de"
# Vertices a dataset takes as the five fingertip joints (thumb, index, middle, ring, little): MANO
# has no fingertip joints. manopth's (HO-3D, DexYCB, ContactOpt) and ContactPose's own
# (`mano_joints_with_fingertips`: [333, 444, 672, 555, 745] in MANO's index, middle, little, ring,
# thumb order); evaluating against a dataset's joints with another convention offsets the tips 1-2 mm.
FINGERTIP_CONVENTIONS: dict[str, tuple[int, ...]] = {
    "manopth": (745, 317, 444, 556, 673),
    "contactpose": (745, 333, 444, 555, 672),
}
_SHAPES = {
    "v_template": (HAND_VERTICES, 3),
    "f": (HAND_FACES, 3),
    "weights": (HAND_VERTICES, 16),
    "kintree_table": (2, 16),
    "J_regressor": (16, HAND_VERTICES),
    "posedirs": (HAND_VERTICES, 3, 135),
    "shapedirs": (HAND_VERTICES, 3, 10),
    "hands_components": (45, 45),
    "hands_mean": (45,),
}
_INDEX_FIELDS = ("f", "kintree_table")


class _Ch:
    """Stand-in for ``chumpy.ch.Ch``: unpickling fills its ``__dict__``; the array is under ``x``."""


def _array(value: Any, key: str, path: Path) -> np.ndarray:
    if isinstance(value, _Ch):
        value = getattr(value, "x", None)
    if isinstance(value, CSCState):
        return dense(value, f"{path}: field {key!r}")
    if not isinstance(value, np.ndarray):
        raise LoaderError(f"{path}: field {key!r} is a {type(value).__name__}, not an array")
    return value


def resolve_mano_path(path: str | Path | None = None) -> Path:
    """`path`, or ``$S2CONTACT_MANO_DIR/MANO_RIGHT.pkl``; a clear error when neither exists."""
    if path is None:
        folder = os.environ.get(MANO_ENV)
        if not folder:
            raise FileNotFoundError(
                f"MANO is not bundled (licence). Download MANO_RIGHT.pkl from {MANO_URL} and pass its "
                f"path, or set ${MANO_ENV} to the folder that holds it."
            )
        path = Path(folder) / "MANO_RIGHT.pkl"
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(
            f"{path}: no MANO file here. Download MANO_RIGHT.pkl from {MANO_URL} (mano_v1_2/models/) "
            f"and pass its path or put it in ${MANO_ENV}."
        )
    return path


def load_mano_file(path: str | Path | None = None) -> dict[str, np.ndarray]:
    """The arrays of a MANO right-hand pickle, checked against MANO's shapes and values (finite real
    numbers; faces, and a kinematic tree, that index what exists); a `LoaderError` (ValueError)
    naming the file and the field otherwise."""
    path = resolve_mano_path(path)
    try:
        with path.open("rb") as f:
            raw = safe_load(f, path, {("chumpy.ch", "Ch"): _Ch}, sparse=True)
    except LoaderError as err:
        raise LoaderError(f"{err}; get MANO_RIGHT.pkl from {MANO_URL}") from err
    if not isinstance(raw, dict):
        raise LoaderError(f"{path}: expected a dict of MANO arrays, got {type(raw).__name__}")
    missing = sorted(set(_SHAPES) - set(raw))
    if missing:
        raise LoaderError(f"{path}: missing MANO field(s) {', '.join(missing)}; is this MANO_RIGHT.pkl from {MANO_URL}?")
    out = {k: _array(raw[k], k, path) for k in _SHAPES}
    for key, shape in _SHAPES.items():
        if out[key].shape != shape:
            raise LoaderError(f"{path}: field {key!r} has shape {out[key].shape}, MANO's is {shape}")
        _check_values(out[key], key, path)
    _check_faces(out["f"], path)
    _check_tree(out["kintree_table"], path)
    return out


def _check_values(a: np.ndarray, key: str, path: Path) -> None:
    """Whole numbers for the indices, finite real numbers for the rest (no text, booleans or
    complex values, which a conversion to float would silently change)."""
    indices = key in _INDEX_FIELDS
    if a.dtype.kind not in ("iu" if indices else "iuf"):
        expected = "whole numbers (indices)" if indices else "real numbers"
        raise LoaderError(f"{path}: field {key!r} holds {a.dtype} values, MANO's are {expected}")
    bad = int(np.count_nonzero(~np.isfinite(a))) if a.dtype.kind == "f" else 0
    if bad:
        raise LoaderError(f"{path}: field {key!r} has {bad} NaN or infinite values, MANO's are finite")


def _check_faces(f: np.ndarray, path: Path) -> None:
    """Vertex indices in range, and one surface open at the wrist (the loop the model caps)."""
    if f.min() < 0 or f.max() >= HAND_VERTICES:
        raise LoaderError(f"{path}: field 'f' has vertex indices {f.min()}..{f.max()}, MANO's are 0..{HAND_VERTICES - 1}")
    try:
        cap_boundary(f.astype(np.int64))
    except ValueError as err:
        raise LoaderError(f"{path}: field 'f' is not MANO's surface, open at the wrist only ({err})") from None


def _check_tree(table: np.ndarray, path: Path) -> None:
    """Row 1 the joints 0..15 in order, row 0 their parents: each before its child (the root's is ignored)."""
    if not np.array_equal(table[1], np.arange(len(table[1]))):
        raise LoaderError(f"{path}: field 'kintree_table' row 1 is {table[1].tolist()}, MANO's is the joints 0..15 in order")
    for joint, parent in enumerate(table[0].tolist()[1:], 1):
        if not 0 <= parent < joint:
            raise LoaderError(
                f"{path}: field 'kintree_table' gives joint {joint} the parent {parent}, expected one of the joints 0..{joint - 1}"
            )


class MANO(SkinnedHand):
    """Differentiable MANO layer: linear blend skinning with shape and pose blend shapes.

    `ncomps` PCA coefficients (15, as ContactOpt) or None for 45 axis-angle values;
    `flat_hand_mean=False` adds MANO's mean pose as ContactPose and DexYCB do; `fingertips` names
    the dataset convention of the fingertip joints (`FINGERTIP_CONVENTIONS`).
    """

    def __init__(self, path: str | Path | None = None, ncomps: int | None = 15, flat_hand_mean: bool = False, fingertips: str = "manopth"):
        if fingertips not in FINGERTIP_CONVENTIONS:
            raise ValueError(f"unknown fingertip convention {fingertips!r}; known: {', '.join(FINGERTIP_CONVENTIONS)}")
        data = load_mano_file(path)
        v, S, Jreg = data["v_template"], data["shapedirs"], data["J_regressor"]
        parents = data["kintree_table"][0].astype(np.int64)
        parents[0] = -1  # stored as 4294967295
        super().__init__(
            v_template=v,
            shapedirs=S,
            joint_template=Jreg @ v,
            joint_shapedirs=np.einsum("jv,vck->jck", Jreg, S),
            weights=data["weights"],
            parents=parents.tolist(),
            faces=data["f"],
            tips=FINGERTIP_CONVENTIONS[fingertips],
            components=data["hands_components"],
            pose_mean=np.zeros(45) if flat_hand_mean else data["hands_mean"],
            ncomps=ncomps,
            posedirs=data["posedirs"].reshape(HAND_VERTICES * 3, 135).T,
        )
