"""s2contact.geometry.metrics on analytic cases: sphere lens volume, known transforms, constructed coverage."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from s2contact.geometry.metrics import (
    add_01d,
    contact_coverage,
    contact_prf,
    intersection_volume,
    joint_error_mm,
    mesh_error_mm,
    procrustes_align,
)
from s2contact.geometry.sdf import surface_distance


def _rot(a: float) -> np.ndarray:
    return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])


def test_procrustes_recovers_a_similarity_transform() -> None:
    rng = np.random.default_rng(0)
    target = rng.normal(size=(2, 21, 3)) * 0.05
    pred = 1.3 * target @ _rot(0.8).T + np.array([0.1, -0.2, 0.3])
    np.testing.assert_allclose(procrustes_align(pred, target), target, atol=1e-12)
    np.testing.assert_allclose(procrustes_align(pred[0], target[0]), target[0], atol=1e-12)
    assert joint_error_mm(pred, target).max() < 1e-9
    assert joint_error_mm(pred, target, aligned=False).min() > 100
    mirrored = target * np.array([1, 1, -1])  # a reflection is not a rotation: not undone
    assert mesh_error_mm(mirrored, target).min() > 1.0


def test_unaligned_error_is_the_mean_distance_in_mm() -> None:
    target = np.zeros((1, 4, 3))
    pred = target + np.array([0.003, 0.004, 0.0])  # 5 mm everywhere
    np.testing.assert_allclose(joint_error_mm(pred, target, aligned=False), [5.0])


def test_add_01d() -> None:
    verts = np.random.default_rng(1).normal(size=(3, 100, 3)) * 0.05
    moved = verts + np.array([[[0.005, 0, 0]], [[0.015, 0, 0]], [[0.0, 0.0099, 0]]])
    assert add_01d(moved, verts, diameter=0.1) == pytest.approx(100 * 2 / 3)


@pytest.mark.parametrize(("pitch", "tol"), [(0.005, 0.06), (0.002, 0.02)])
def test_intersection_volume_of_two_spheres(pitch: float, tol: float) -> None:
    R, d = 0.05, 0.05
    a = trimesh.creation.icosphere(subdivisions=4, radius=R)
    b = trimesh.creation.icosphere(subdivisions=4, radius=R)
    b.apply_translation([d, 0, 0])
    lens = math.pi * (4 * R + d) * (2 * R - d) ** 2 / 12 * 1e6  # cm³
    assert intersection_volume(a, b, pitch) == pytest.approx(lens, rel=tol)
    far = b.copy()
    far.apply_translation([1.0, 0, 0])
    assert intersection_volume(a, far, pitch) == 0.0


def test_intersection_volume_refuses_open_meshes() -> None:
    box = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    open_box = trimesh.Trimesh(box.vertices, box.faces[2:], process=False)
    with pytest.raises(ValueError, match="mesh_a is not watertight"):
        intersection_volume(open_box, box)


def test_contact_coverage_counts_within_2mm_either_side() -> None:
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.05)
    direction = np.array([0.0, 0.0, 1.0])
    radii = [0.05, 0.051, 0.0519, 0.053, 0.049, 0.0481, 0.047, 0.06]  # on, +1, +1.9, +3, −1, −1.9, −3, +10 mm
    verts = np.array([r * direction for r in radii])
    assert contact_coverage(verts, sphere) == pytest.approx(100 * 5 / 8)


def test_surface_distance_is_the_brute_force_minimum_over_every_face() -> None:
    """Against the closest point on each of a lumpy mesh's triangles, taken one by one, for points
    inside, outside and far; a single point gets its own answer."""
    rng = np.random.default_rng(3)
    mesh = trimesh.creation.icosphere(subdivisions=2, radius=0.04)
    mesh.vertices *= rng.uniform(0.8, 1.2, (len(mesh.vertices), 1))  # not a sphere: the closest face is not the radial one
    points = rng.normal(0.0, 0.04, (60, 3))
    tris = mesh.triangles[None].repeat(len(points), 0).reshape(-1, 3, 3)
    closest = trimesh.triangles.closest_point(tris, points.repeat(len(mesh.faces), 0))
    brute = np.linalg.norm(closest - points.repeat(len(mesh.faces), 0), axis=1).reshape(len(points), -1).min(1)
    np.testing.assert_allclose(surface_distance(points, mesh), brute, atol=1e-12)
    assert surface_distance(points[:1], mesh) == pytest.approx(brute[:1], abs=1e-12)
    assert surface_distance(np.zeros((0, 3)), mesh).shape == (0,)


def test_contact_prf() -> None:
    pred = np.array([0.9, 0.8, 0.1, 0.6, 0.0])
    gt = np.array([1.0, 0.0, 0.9, 0.7, 0.0])
    p, r, f = contact_prf(pred, gt)
    assert (p, r) == pytest.approx((2 / 3, 2 / 3)) and f == pytest.approx(2 / 3)
    assert contact_prf(np.zeros(3), np.zeros(3)) == (1.0, 1.0, 1.0)
