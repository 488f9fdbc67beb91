"""Household objects: a procedural library at real scale, and validated loading of users' meshes.

Every object is a watertight triangle mesh in metres, centred at its centre of mass, with its
diameter (largest vertex-to-vertex distance, for ADD-0.1D). Names follow the ContactPose and YCB
classes they stand in for. The ``contactpose`` split trains; ``held_out`` objects are unseen
(out-of-domain) objects; the mustard bottle, potted meat can and bleach cleanser are ``shared``
by the HO-3D-like and DexYCB-like worlds, as in the paper's Table 3.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import trimesh
from scipy.spatial.distance import pdist
from shapely.geometry import Point

from backbones.registry import Registry
from s2contact.util.safe_pickle import LoaderError, MissingFile

Split = Literal["contactpose", "held_out"]
MESH_SUFFIXES = (".ply", ".obj", ".stl")
MAX_EXTENT_M = 2.0  # a household object larger than this is almost surely in millimetres
MIN_EXTENT_M = 0.005  # nor smaller than 5 mm (a file in metres read with scale=0.001?): a hand cannot grasp it
MAX_EDGE_M = 0.01  # procedural meshes are subdivided to this edge length: per-vertex labels need density


@dataclass(frozen=True)
class ObjectMesh:
    """One object: its mesh (metres, centred at the centre of mass unless loaded uncentred) and diameter (m)."""

    name: str
    mesh: trimesh.Trimesh
    diameter: float
    split: Split | None = None
    shared: bool = False


@dataclass(frozen=True)
class _Entry:
    build: Callable[[], trimesh.Trimesh]
    split: Split
    shared: bool


_OBJECTS: Registry[_Entry] = Registry("object")


def _register(split: Split, shared: bool = False) -> Callable[[Callable[[], trimesh.Trimesh]], Callable[[], trimesh.Trimesh]]:
    def decorate(fn: Callable[[], trimesh.Trimesh]) -> Callable[[], trimesh.Trimesh]:
        _OBJECTS.register(fn.__name__, _Entry(fn, split, shared))
        return fn

    return decorate


def diameter(mesh: trimesh.Trimesh) -> float:
    """Largest distance between two vertices (exact: it is attained on the convex hull)."""
    hull = mesh.convex_hull.vertices
    return float(pdist(hull).max())


def _finish(name: str, mesh: trimesh.Trimesh, entry: _Entry | None = None, centre: bool = True) -> ObjectMesh:
    """Subdivide `mesh` to edges of at most `MAX_EDGE_M` and (`centre`) centre it at its centre of mass."""
    vertices, faces = trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, max_edge=MAX_EDGE_M)
    mesh = trimesh.Trimesh(vertices, faces)
    if centre:
        mesh.apply_translation(-mesh.center_mass)
    return ObjectMesh(name, mesh, diameter(mesh), entry.split if entry else None, entry.shared if entry else False)


def list_objects(split: Split | None = None, shared: bool | None = None) -> list[str]:
    """Names of the procedural objects, optionally of one split or only the shared ones."""
    return [n for n, e in _OBJECTS.items() if (split is None or e.split == split) and (shared is None or e.shared == shared)]


def make_object(name: str) -> ObjectMesh:
    """Build procedural object `name` (deterministic), subdivided to edges of at most 1 cm."""
    entry = _OBJECTS[name]
    return _finish(name, entry.build(), entry)


# ------------------------------------------------------------------ procedural shapes (metres)
def _revolve(profile: list[tuple[float, float]], sections: int = 48) -> trimesh.Trimesh:
    """Solid of revolution about z of a (radius, z) profile running from the axis back to the axis."""
    return trimesh.creation.revolve(np.asarray(profile, dtype=np.float64), sections=sections)


def _union(*meshes: trimesh.Trimesh) -> trimesh.Trimesh:
    return trimesh.boolean.union(list(meshes), engine="manifold")


def _scaled(mesh: trimesh.Trimesh, sx: float = 1.0, sy: float = 1.0, sz: float = 1.0) -> trimesh.Trimesh:
    mesh.apply_scale([sx, sy, sz])
    return mesh


def _moved(mesh: trimesh.Trimesh, xyz: tuple[float, float, float]) -> trimesh.Trimesh:
    mesh.apply_translation(xyz)
    return mesh


@_register("held_out", shared=True)
def mustard_bottle() -> trimesh.Trimesh:
    """YCB 006: oval bottle with a shoulder and a cap, about 9.5 x 6 x 19 cm."""
    body = _revolve([(0, 0), (0.047, 0), (0.048, 0.12), (0.04, 0.15), (0.016, 0.165), (0.014, 0.19), (0, 0.19)])
    return _scaled(body, sy=0.62)


@_register("held_out", shared=True)
def potted_meat_can() -> trimesh.Trimesh:
    """YCB 010: rectangular can, 10 x 5 x 8.3 cm."""
    return trimesh.creation.box(extents=(0.10, 0.05, 0.083))


@_register("held_out", shared=True)
def bleach_cleanser() -> trimesh.Trimesh:
    """YCB 021: tall oval bottle with a narrow neck, about 10 x 6.5 x 25 cm."""
    body = _revolve([(0, 0), (0.05, 0), (0.051, 0.17), (0.042, 0.2), (0.015, 0.22), (0.015, 0.25), (0, 0.25)])
    return _scaled(body, sy=0.65)


@_register("held_out")
def cracker_box() -> trimesh.Trimesh:
    """YCB 003: box, 16 x 6 x 21 cm."""
    return trimesh.creation.box(extents=(0.16, 0.06, 0.21))


@_register("contactpose")
def mug() -> trimesh.Trimesh:
    """Mug with a handle: 8 cm wide, 9 cm tall, 4 mm walls, torus handle on the side."""
    outer = trimesh.creation.cylinder(radius=0.04, height=0.09, sections=48)
    handle = trimesh.creation.torus(major_radius=0.022, minor_radius=0.006, major_sections=48, minor_sections=16)
    handle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    handle.apply_translation([0.045, 0, 0])
    cavity = _moved(trimesh.creation.cylinder(radius=0.036, height=0.09, sections=48), (0, 0, 0.004))
    return trimesh.boolean.difference([_union(outer, handle), cavity], engine="manifold")


@_register("contactpose")
def bowl() -> trimesh.Trimesh:
    """Bowl: 16 cm rim, 5.5 cm deep, 4 mm wall, flat foot."""
    t = np.linspace(0, np.pi / 2, 12)
    outer = [(0.03 + 0.05 * np.sin(a), 0.055 * (1 - np.cos(a))) for a in t]
    inner = [(0.026 + 0.05 * np.sin(a), 0.004 + 0.051 * (1 - np.cos(a))) for a in t[::-1]]
    return _revolve([(0, 0), *outer, *inner, (0, 0.004)])


@_register("contactpose")
def banana() -> trimesh.Trimesh:
    """Banana: an 18 mm thick tube along a 100 degree arc of 11 cm radius."""
    a = np.linspace(-np.radians(50), np.radians(50), 24)
    path = np.stack([0.11 * np.sin(a), np.zeros_like(a), 0.11 * (1 - np.cos(a))], axis=1)
    return trimesh.creation.sweep_polygon(Point(0, 0).buffer(0.018, quad_segs=8), path, cap=True)


@_register("contactpose")
def apple() -> trimesh.Trimesh:
    """Apple: a slightly flattened sphere, 7.5 cm across."""
    return _scaled(trimesh.creation.icosphere(subdivisions=3, radius=0.0375), sz=0.9)


@_register("contactpose")
def water_bottle() -> trimesh.Trimesh:
    """Water bottle: 6.8 cm wide, 21 cm tall, shoulder and neck."""
    return _revolve([(0, 0), (0.034, 0), (0.034, 0.15), (0.013, 0.185), (0.013, 0.21), (0, 0.21)])


@_register("contactpose")
def camera() -> trimesh.Trimesh:
    """Camera: 12 x 7 x 8 cm body with a 6 cm lens barrel."""
    body = trimesh.creation.box(extents=(0.12, 0.07, 0.08))
    lens = trimesh.creation.cylinder(radius=0.03, height=0.05, sections=48)
    lens.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    lens.apply_translation([0.0, -0.055, 0.0])
    return _union(body, lens)


@_register("contactpose")
def flashlight() -> trimesh.Trimesh:
    """Flashlight: 3.6 cm body, 5 cm head, 19 cm long."""
    return _revolve([(0, 0), (0.018, 0), (0.018, 0.13), (0.025, 0.15), (0.025, 0.19), (0, 0.19)])


@_register("contactpose")
def hammer() -> trimesh.Trimesh:
    """Hammer: 28 cm handle of 2.8 cm, 11 cm head."""
    handle = trimesh.creation.cylinder(radius=0.014, height=0.28, sections=32)
    head = _moved(trimesh.creation.box(extents=(0.11, 0.03, 0.035)), (0.015, 0, 0.14))
    return _union(handle, head)


def load_object(name_or_path: str | Path) -> ObjectMesh:
    """A procedural object by name, or a user's mesh file (.ply, .obj, .stl) by path."""
    if isinstance(name_or_path, str) and name_or_path in _OBJECTS:
        return make_object(name_or_path)
    path = Path(name_or_path)
    if path.suffix.lower() in MESH_SUFFIXES:
        return load_mesh(path)
    raise KeyError(
        f"unknown object {str(name_or_path)!r}: neither a procedural object ({', '.join(_OBJECTS)}) "
        f"nor a mesh file ({', '.join(MESH_SUFFIXES)})"
    )


# ------------------------------------------------------------------ users' meshes
def read_trimesh(path: Path, what: str, **kwargs: object) -> trimesh.Trimesh:
    """`trimesh.load` of one mesh without processing (the file's vertex order kept); `MissingFile` or
    `LoaderError` naming the file and `what` it is (``**kwargs`` go to trimesh)."""
    if not path.is_file():
        raise MissingFile(f"{path}: no such {what}")
    try:
        mesh = trimesh.load(path, force="mesh", process=False, **kwargs)
    except Exception as err:  # trimesh raises many types for malformed files
        raise LoaderError(f"{path}: could not be read as a mesh ({err})") from err
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise LoaderError(f"{path}: the mesh is empty (no faces)")
    return mesh


def load_mesh(path: str | Path, scale: float = 1.0, name: str | None = None, centre: bool = True) -> ObjectMesh:
    """Load a user's object mesh (.ply, .obj, .stl) in metres, checked and repaired where possible,
    and subdivided to edges of at most 1 cm like the procedural objects (per-vertex contact labels
    need vertices where the hand touches: a CAD cylinder has none along its side). `centre=False`
    keeps the file's frame (a hand given in it stays where it is).

    Degenerate and duplicate faces are dropped and vertices merged; holes are filled and normals
    made consistent when trimesh can. A file that is missing, not a mesh, empty, still open after
    repair, or implausibly large (millimetres? pass ``scale=0.001``) raises ValueError naming it.
    """
    path = Path(path)
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise ValueError(f"{path}: unsupported mesh format {path.suffix!r}; use one of {', '.join(MESH_SUFFIXES)}")
    if not (isinstance(scale, (int, float)) and math.isfinite(scale) and scale > 0):
        raise ValueError(f"{path}: scale must be a positive number, got {scale!r}")
    mesh = read_trimesh(path, "mesh file")  # not processed yet: repair would hide NaN vertices
    bad = int((~np.isfinite(mesh.vertices)).any(axis=1).sum())
    if bad:
        raise ValueError(f"{path}: {bad} vertices have NaN or infinite coordinates")
    faces = np.asarray(mesh.faces)
    if faces.min() < 0 or faces.max() >= len(mesh.vertices):
        n = len(mesh.vertices)
        raise ValueError(f"{path}: faces index vertices {faces.min()}..{faces.max()}, the mesh has {n} (0..{n - 1})")
    scaled = np.ptp(np.asarray(mesh.vertices)[np.unique(faces)] * scale, axis=0).max()
    if not np.isfinite(scaled):
        raise ValueError(f"{path}: scale {scale!r} takes the coordinates beyond any float")
    if scaled > MAX_EXTENT_M:  # before repair: faces of an astronomically large mesh would look degenerate
        raise ValueError(
            f"{path}: largest extent {scaled:.3g} m{f' at scale {scale:g}' if scale != 1 else ''} is implausible for a hand-held object; "
            "if the file is in millimetres pass scale=0.001"
        )
    mesh.process()
    mesh.apply_scale(scale)
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.update_faces(mesh.unique_faces())
    mesh.remove_unreferenced_vertices()
    mesh.merge_vertices()
    if len(mesh.faces) == 0:
        raise ValueError(f"{path}: every face is degenerate (zero area)")
    if not mesh.is_watertight:
        trimesh.repair.fill_holes(mesh)
    if not mesh.is_watertight:
        open_edges = len(trimesh.grouping.group_rows(mesh.edges_sorted, require_count=1))
        raise ValueError(f"{path}: the mesh is not watertight ({open_edges} open edges remain after hole filling)")
    trimesh.repair.fix_normals(mesh)
    if mesh.extents.max() > MAX_EXTENT_M:
        raise ValueError(
            f"{path}: largest extent {mesh.extents.max():.3g} m is implausible for a hand-held object; "
            "if the file is in millimetres pass scale=0.001"
        )
    if mesh.extents.max() < MIN_EXTENT_M:
        raise ValueError(
            f"{path}: largest extent {mesh.extents.max() * 1000:.3g} mm is too small for a hand-held object "
            f"(at least {MIN_EXTENT_M * 1000:.0f} mm); check --scale (the file is read in metres, times scale)"
        )
    return _finish(name or path.stem, mesh, centre=centre)
