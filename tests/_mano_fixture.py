"""Writes a file with MANO_RIGHT.pkl's structure (chumpy `Ch` arrays, a SciPy CSC J_regressor,
778 vertices, 1538 faces with one 16-vertex wrist loop) so the loader is tested without MANO."""

from __future__ import annotations

import pickle
import sys
import types
from pathlib import Path

import numpy as np
import scipy.sparse
from scipy.spatial import Delaunay

PARENTS = [-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14]
RINGS, LOOP = 48, 16


def _topology() -> tuple[np.ndarray, np.ndarray]:
    """A tube of 48 rings of 16 vertices, open at ring 0 (the wrist), closed by a 10-point cap."""
    t = np.linspace(0, 2 * np.pi, LOOP, endpoint=False)
    rings = [np.stack([0.04 * np.cos(t), 0.03 * np.sin(t), np.full(LOOP, 0.003 * r)], 1) for r in range(RINGS)]
    rng = np.random.default_rng(0)
    a, rad = rng.uniform(0, 2 * np.pi, 10), 0.7 * np.sqrt(rng.uniform(0, 1, 10))
    disk = np.concatenate([np.stack([np.cos(t), np.sin(t)], 1), np.stack([rad * np.cos(a), rad * np.sin(a)], 1)])
    cap_pts = np.stack([0.04 * disk[LOOP:, 0], 0.03 * disk[LOOP:, 1], 0.003 * (RINGS - 1) + 0.01 * (1 - rad**2)], 1)
    verts = np.concatenate([*rings, cap_pts])
    faces = []
    for r in range(RINGS - 1):
        for i in range(LOOP):
            a0, a1 = r * LOOP + i, r * LOOP + (i + 1) % LOOP
            b0, b1 = a0 + LOOP, a1 + LOOP
            faces += [(a0, a1, b0), (a1, b1, b0)]
    last = (RINGS - 1) * LOOP
    index = np.concatenate([last + np.arange(LOOP), RINGS * LOOP + np.arange(10)])
    tube, cap = np.array(faces), index[Delaunay(disk).simplices]
    directed = {tuple(e) for e in np.concatenate([tube[:, [0, 1]], tube[:, [1, 2]], tube[:, [2, 0]]]).tolist()}
    cap = np.array([c if _winds_like(c, directed) else c[::-1] for c in cap])
    return verts, np.concatenate([tube, cap])


def _winds_like(face: np.ndarray, directed: set[tuple[int, int]]) -> bool:
    """False if the face repeats the direction of an edge the tube already has (shared edges of a
    consistently wound surface run opposite ways); interior cap faces keep Delaunay's winding."""
    a, b, c = (int(v) for v in face)
    return not ({(a, b), (b, c), (c, a)} & directed)


def write_mano_fixture(path: Path, protocol: int = 2) -> dict[str, np.ndarray]:
    """Write the fixture; returns its arrays (plain NumPy) for the tests to compare against."""
    rng = np.random.default_rng(1)
    v, f = _topology()
    owner = np.minimum(np.arange(len(v)) * 16 // len(v), 15)  # each vertex skinned to one joint
    weights = np.eye(16)[owner]
    reg = np.zeros((16, len(v)))
    reg[owner, np.arange(len(v))] = 1.0
    reg /= reg.sum(1, keepdims=True)
    arrays = {
        "v_template": v,
        "f": f.astype(np.uint32),
        "weights": weights,
        "kintree_table": np.array([[4294967295, *PARENTS[1:]], list(range(16))], dtype=np.int64),
        "J_regressor": reg,
        "posedirs": rng.normal(0, 1e-3, (778, 3, 135)),
        "shapedirs": rng.normal(0, 1e-3, (778, 3, 10)),
        "hands_components": np.linalg.qr(rng.normal(size=(45, 45)))[0],
        "hands_mean": rng.normal(0, 0.1, 45),
    }
    chumpy, ch = types.ModuleType("chumpy"), types.ModuleType("chumpy.ch")
    Ch = type("Ch", (), {"__module__": "chumpy.ch"})
    ch.Ch, chumpy.ch = Ch, ch
    sys.modules.update({"chumpy": chumpy, "chumpy.ch": ch})
    try:

        def wrap(a: np.ndarray) -> object:
            obj = Ch()
            obj.__dict__.update(x=a, _dirty_vars=set())
            return obj

        payload = {k: wrap(a) for k, a in arrays.items() if k not in ("f", "kintree_table", "J_regressor")}
        payload |= {
            "f": arrays["f"],
            "kintree_table": arrays["kintree_table"],
            "J_regressor": scipy.sparse.csc_matrix(reg),
            "bs_style": "lbs",
            "bs_type": "lrotmin",
        }
        path.write_bytes(pickle.dumps(payload, protocol=protocol))
    finally:
        del sys.modules["chumpy"], sys.modules["chumpy.ch"]
    return arrays
