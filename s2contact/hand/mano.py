"""MANO (Romero et al. 2017) from the user's own right-hand file, without chumpy.

MANO cannot ship with this project (licence): download ``MANO_RIGHT.pkl`` from
https://mano.is.tue.mpg.de (the "Models & Code" archive, ``mano_v1_2/models/``) and pass its path,
or put it in the folder named by ``$S2CONTACT_MANO_DIR``. The file is a Python 2 pickle whose arrays
are partly chumpy objects; a restricted unpickler reads it, allowing only NumPy arrays, SciPy's CSC
matrix and a stand-in for chumpy's ``Ch`` that keeps its array, so nothing else in the file runs.
"""

from __future__ import annotations

import io
import os
import pickle
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse

try:  # NumPy 2 moved the pickled array constructors to numpy._core
    from numpy._core import multiarray as _multiarray
except ImportError:  # pragma: no cover - NumPy 1
    from numpy.core import multiarray as _multiarray
from .base import HAND_FACES, HAND_VERTICES
from .lbs import SkinnedHand

MANO_ENV = "S2CONTACT_MANO_DIR"
MANO_URL = "https://mano.is.tue.mpg.de"
FINGERTIPS = (745, 317, 444, 556, 673)  # thumb, index, middle, ring, little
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


class _Ch:
    """Stand-in for ``chumpy.ch.Ch``: unpickling keeps the wrapped array (state key ``x``)."""

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.x = np.asarray(state["x"])


_ALLOWED = {
    ("numpy.core.multiarray", "_reconstruct"): _multiarray._reconstruct,
    ("numpy._core.multiarray", "_reconstruct"): _multiarray._reconstruct,
    ("numpy.core.multiarray", "scalar"): _multiarray.scalar,
    ("numpy._core.multiarray", "scalar"): _multiarray.scalar,
    ("numpy", "ndarray"): np.ndarray,
    ("numpy", "dtype"): np.dtype,
    ("copyreg", "_reconstructor"): __import__("copyreg")._reconstructor,
    ("builtins", "object"): object,
    ("builtins", "set"): set,
    ("_codecs", "encode"): __import__("codecs").encode,  # bytes in protocol-2 pickles written by Python 3
    ("chumpy.ch", "Ch"): _Ch,
    ("scipy.sparse.csc", "csc_matrix"): scipy.sparse.csc_matrix,
    ("scipy.sparse._csc", "csc_matrix"): scipy.sparse.csc_matrix,
}


_PY2_MODULES = {"__builtin__": "builtins", "copy_reg": "copyreg"}


class _RestrictedUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        try:
            return _ALLOWED[(_PY2_MODULES.get(module, module), name)]
        except KeyError:
            raise pickle.UnpicklingError(f"MANO file refers to {module}.{name}, which is not allowed") from None


def _array(value: Any) -> np.ndarray:
    if isinstance(value, _Ch):
        return value.x
    if scipy.sparse.issparse(value):
        return np.asarray(value.todense())
    return np.asarray(value)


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
    """The arrays of a MANO right-hand pickle, checked against MANO's shapes."""
    path = resolve_mano_path(path)
    try:
        raw = _RestrictedUnpickler(io.BytesIO(path.read_bytes()), encoding="latin1").load()
    except (pickle.UnpicklingError, EOFError, ValueError, TypeError, AttributeError) as err:
        raise ValueError(f"{path}: not a readable MANO pickle ({err}); get MANO_RIGHT.pkl from {MANO_URL}") from err
    if not isinstance(raw, dict):
        raise ValueError(f"{path}: expected a dict of MANO arrays, got {type(raw).__name__}")
    missing = sorted(set(_SHAPES) - set(raw))
    if missing:
        raise ValueError(f"{path}: missing MANO field(s) {', '.join(missing)}; is this MANO_RIGHT.pkl from {MANO_URL}?")
    out = {k: _array(raw[k]) for k in _SHAPES}
    for key, shape in _SHAPES.items():
        if out[key].shape != shape:
            raise ValueError(f"{path}: field {key!r} has shape {out[key].shape}, MANO's is {shape}")
    return out


class MANO(SkinnedHand):
    """Differentiable MANO layer: linear blend skinning with shape and pose blend shapes.

    `ncomps` PCA coefficients (15, as ContactOpt) or None for 45 axis-angle values;
    `flat_hand_mean=False` adds MANO's mean pose as ContactPose and DexYCB do.
    """

    def __init__(self, path: str | Path | None = None, ncomps: int | None = 15, flat_hand_mean: bool = False):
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
            tips=FINGERTIPS,
            components=data["hands_components"],
            pose_mean=np.zeros(45) if flat_hand_mean else data["hands_mean"],
            ncomps=ncomps,
            posedirs=data["posedirs"].reshape(HAND_VERTICES * 3, 135).T,
        )
