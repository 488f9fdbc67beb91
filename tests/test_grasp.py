"""s2contact.data.grasp and labels: synthesised grasps re-checked with exact signed distances,
determinism, the acceptance bounds, and the contact labels / SDF grid on constructed geometry."""

from __future__ import annotations

import copy
import math
import zlib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

from s2contact.data import generate, labels
from s2contact.data.grasp import INTENTS, GraspConfig, GraspSynthesizer
from s2contact.data.grasp.__main__ import main as grasp_main
from s2contact.data.grasp_folder import GraspFolder
from s2contact.geometry.objects import make_object
from s2contact.geometry.sdf import SDFGrid, signed_distance
from s2contact.hand.synthetic import PARTS, SyntheticHand
from s2contact.util.seeding import seed_for

CFG = GraspConfig(candidates=8, max_rounds=4)
BETAS = np.linspace(-1.0, 1.0, 10).astype(np.float32)


@pytest.fixture(scope="module", params=["apple", "mug"])
def synthesizer(request: pytest.FixtureRequest) -> GraspSynthesizer:
    return GraspSynthesizer(make_object(request.param), CFG)


@pytest.fixture(scope="module")
def flat_hand() -> SyntheticHand:
    return SyntheticHand(ncomps=None, flat_hand_mean=True)


def _as_arrays(grasps) -> dict[str, np.ndarray]:
    keys = ("global_orient", "pose", "transl", "hand_verts", "hand_joints")
    return {k: np.stack([getattr(g, k) for g in grasps]) for k in keys}


@pytest.mark.parametrize("intent", INTENTS)
def test_grasps_respect_the_bounds(synthesizer: GraspSynthesizer, flat_hand: SyntheticHand, intent: str) -> None:
    grasps, stats = synthesizer.sample(3, BETAS, intent, seed=11)
    assert len(grasps) == 3 and stats.failed == [] and stats.accepted >= 3 and stats.tried % CFG.candidates == 0
    mesh = synthesizer.obj.mesh
    parts = flat_hand.parts.numpy()
    for g in grasps:
        assert g.object_name == synthesizer.obj.name and g.intent == intent
        assert g.hand_verts.shape == (778, 3) and g.hand_joints.shape == (21, 3) and g.pose.shape == (45,)
        np.testing.assert_array_equal(g.betas, BETAS)
        sd = signed_distance(g.hand_verts, mesh)  # exact, recomputed independently of the search
        penetration = max(0.0, float(-sd.min()))
        assert penetration <= CFG.max_penetration
        assert g.penetration == pytest.approx(penetration, abs=1e-9)
        touching = {PARTS[p] for p in range(len(PARTS)) if sd[parts == p].min() <= CFG.contact_distance}
        assert touching == set(g.touching) and "thumb" in touching and len(touching) >= CFG.min_parts
        # the stored parameters rebuild the stored mesh (global rotation about the wrist, then transl)
        t = lambda a: torch.as_tensor(np.asarray(a, dtype=np.float32))[None]  # noqa: E731
        with torch.no_grad():
            out = flat_hand(t(g.global_orient), t(g.pose), t(g.betas), t(g.transl))
        np.testing.assert_allclose(out.vertices[0].numpy(), g.hand_verts, atol=1e-5)
        np.testing.assert_allclose(out.joints[0].numpy(), g.hand_joints, atol=1e-5)
    assert stats.penetration == pytest.approx([g.penetration for g in grasps])


def test_grasps_are_deterministic_in_the_seed(synthesizer: GraspSynthesizer) -> None:
    a, _ = synthesizer.sample(2, BETAS, "use", seed=5)
    b, _ = synthesizer.sample(2, BETAS, "use", seed=5)
    c, _ = synthesizer.sample(2, BETAS, "use", seed=6)
    for key, value in _as_arrays(a).items():
        np.testing.assert_array_equal(value, _as_arrays(b)[key], err_msg=key)
    assert [g.touching for g in a] == [g.touching for g in b]
    assert not np.allclose(_as_arrays(a)["hand_verts"], _as_arrays(c)["hand_verts"], atol=1e-3)


def test_impossible_bounds_accept_nothing_and_report(synthesizer: GraspSynthesizer) -> None:
    strict = copy.copy(synthesizer)  # shares the SDF grid; only the acceptance bounds change
    strict.cfg = replace(CFG, max_penetration=0.0, min_parts=len(PARTS) + 1, max_rounds=2)
    grasps, stats = strict.sample(2, BETAS, "handoff", seed=0)
    name = synthesizer.obj.name
    assert grasps == [] and stats.accepted == 0 and stats.tried == 2 * CFG.candidates
    assert stats.failed == [f"{name}/handoff: 0 of 2 grasps after {2 * CFG.candidates} candidates"]
    summary = stats.summary()
    assert summary["failed"] == 1 and summary["grasps"] == 0 and math.isnan(summary["penetration_mean_mm"])
    with pytest.raises(ValueError, match=r"intent must be one of \('use', 'handoff'\), got 'pour'"):
        synthesizer.sample(1, BETAS, "pour", seed=0)


def test_seed_for_is_stable_and_distinguishes_inputs() -> None:
    assert seed_for(0, "mug", 3) == zlib.crc32(b"0/mug/3") & 0x7FFFFFFF  # process independent
    assert seed_for(0, "mug", 3) != seed_for(0, "mug", 4) and 0 <= seed_for("x") < 2**31


# ------------------------------------------------------------------ labels on constructed geometry
TRIANGLE = (np.array([[0.0, 0.0, 0.0], [-0.01, -0.01, 0.0], [0.01, -0.01, 0.0]]), np.array([[0, 1, 2]]))


def test_object_contact_falls_off_with_distance() -> None:
    """World v1's labels on object points straight above the hand's vertex 0 (a tiny triangle
    "hand" in z = 0, its other points farther): the distance is their height d, heat exp(−d²/2σ²)
    in 255 levels (the default world's readings: tests/test_world.py)."""
    verts, faces = TRIANGLE
    d = np.array([0.0, 0.002, 0.005, 0.008, 0.010, 0.0115, 0.0125, 0.03, 1.0])
    obj = np.stack([np.zeros_like(d), np.zeros_like(d), d], 1)  # the foot of each is the apex
    cfg = labels.V1_THERMAL
    c = labels.object_contact(obj, verts, faces, cfg)
    assert c.shape == (len(d),) and c.dtype == np.float32 and (c >= 0).all() and (c <= 1).all()
    assert c[0] == pytest.approx(0.95, abs=1e-6)  # closest vertex: the largest level
    assert (np.diff(c) <= 0).all() and (np.diff(c[:6]) < 0).all()  # strictly decreasing inside the cutoff
    assert (c[d > cfg.cutoff] == 0).all() and (c[d < cfg.cutoff] > 0).all()
    # analytic: red levels r = round(255 exp(−d²/2σ²)); the logistic maps min → 0.05, max → 0.95
    red = np.round(255 * np.exp(-0.5 * (d[d < cfg.cutoff] / cfg.length) ** 2))
    lo, hi = red.min(), red.max()
    k = 2 * math.log(19) / (hi - lo)
    expected = 1 / (1 + np.exp(-k * (red - (lo + hi) / 2)))
    np.testing.assert_allclose(c[d < cfg.cutoff], expected, atol=1e-5)
    assert c[5] == pytest.approx(0.05, abs=1e-6)
    # far from the hand: nothing at all
    assert labels.object_contact(obj + 1.0, verts, faces, cfg).max() == 0


def test_object_contact_uses_the_hand_surface_not_only_its_vertices() -> None:
    """A point above the centre of a large triangle is ~0 from its surface, far from its vertices."""
    verts = np.array([[-0.05, -0.05, 0.0], [0.05, -0.05, 0.0], [0.0, 0.05, 0.0]])
    obj = np.array([[0.0, -0.01, 0.0005], [0.2, 0.2, 0.0]])
    cfg = replace(labels.V1_THERMAL, samples_per_face=64)  # v1's labels: untouched vertices read 0
    c = labels.object_contact(obj, verts, np.array([[0, 1, 2]]), cfg)
    assert c[0] == pytest.approx(0.95, abs=1e-6) and c[1] == 0
    dense = labels.surface_points(torch.as_tensor(verts[None], dtype=torch.float32), torch.tensor([[0, 1, 2]]), 64)
    assert dense.shape == (1, 3 + 64, 3)
    bary = dense[0, 3:]  # samples lie inside the triangle: z = 0 and within its bounding box
    assert bary[:, 2].abs().max() == 0 and (bary[:, 1] >= -0.05 - 1e-7).all() and (bary[:, 1] <= 0.05 + 1e-7).all()


def _plate(n: int = 21, size: float = 0.04) -> tuple[np.ndarray, np.ndarray]:
    xs = np.linspace(-size / 2, size / 2, n)
    pts = np.stack(np.meshgrid(xs, xs, indexing="ij"), -1).reshape(-1, 2)
    pts = np.concatenate([pts, np.zeros((len(pts), 1))], 1).astype(np.float32)
    return pts, np.tile(np.array([[0.0, 0.0, 1.0]], np.float32), (len(pts), 1))


def test_hand_contact_is_one_on_the_surface_and_follows_the_capsule() -> None:
    pts, nrm = _plate()
    hand = np.zeros((778, 3), np.float32)
    hand[:100] = pts[:100]  # on surface points
    hand[100:200] = pts[:100] + [0, 0, 0.0025]  # 2.5 mm above: 2 mm beyond the capsule top
    hand[200:] = pts[0] + [0, 0, 0.05]  # 5 cm above
    c = labels.hand_contact(hand, (pts, nrm))
    assert c.shape == (778,) and (c >= 0).all() and (c <= 1).all()
    np.testing.assert_allclose(c[:100], 1.0)
    cap = labels.Capsule()
    np.testing.assert_allclose(c[100:200], 1 / ((0.0025 - cap.top) / cap.radius + 1e-4), rtol=1e-4)
    assert c[200:].max() < 0.03


def test_contact_area_of_a_unit_plate() -> None:
    plate = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], [[0, 1, 2], [0, 2, 3]], process=False)
    assert labels.contact_area(plate, np.ones(4, bool)) == pytest.approx(1e4)  # 1 m² = 10⁴ cm²
    assert labels.contact_area(plate, np.zeros(4, bool)) == 0
    # each vertex owns a third of its faces: diagonal corners 2 faces, the others 1
    assert labels.contact_area(plate, np.array([True, False, False, False])) == pytest.approx(1e4 / 3)
    assert labels.contact_area(plate, np.array([False, True, False, False])) == pytest.approx(1e4 / 6)
    fine = trimesh.creation.box(extents=(0.1, 0.1, 0.1)).subdivide().subdivide()
    assert labels.contact_area(fine, np.ones(len(fine.vertices), bool)) == pytest.approx(600.0)  # 6 × 10 cm × 10 cm


def test_sdf_grid_matches_exact_distances_near_a_sphere() -> None:
    r, pitch = 0.04, 0.004
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=r)
    grid = SDFGrid.from_mesh(sphere, pitch=pitch, margin=0.02)
    rng = np.random.default_rng(0)
    dirs = rng.standard_normal((500, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    radius = r + rng.uniform(-0.006, 0.006, 500)
    pts = dirs * radius[:, None]
    exact = signed_distance(pts, sphere)
    # the mesh is within its chord sagitta (< 0.1 mm here) of the sphere: |p| − r, negative inside
    np.testing.assert_allclose(exact, radius - r, atol=1e-4)
    approx = grid(torch.as_tensor(pts, dtype=torch.float32)).numpy()
    assert np.abs(approx - exact).max() < pitch  # trilinear interpolation of a 1-Lipschitz field
    assert np.abs(approx - exact).mean() < 0.1 * pitch
    assert (np.sign(approx) == np.sign(exact))[np.abs(exact) > pitch].all()
    # far outside the grid: the border value, here the node (r + margin, 0, 0) facing the sphere's
    # vertex (r, 0, 0): margin, up to the grid's trilinear error
    assert grid(torch.tensor([[1.0, 0.0, 0.0]])).item() == pytest.approx(0.02, abs=1e-4)
    with pytest.raises(ValueError, match=r"points must be \(N, 3\)"):
        signed_distance(pts[:, :2], sphere)


# ------------------------------------------------------------------ exactness of signed_distance
# point-cloud-utils 0.34's `signed_distance_to_mesh` (the backend of `s2contact.geometry.sdf.signed_distance`)
# returns approximate magnitudes, and a 0-d, wrong answer for a single query point; its
# `closest_points_on_mesh` is exact for N >= 2 (checked against a brute-force search over faces).
BOX = trimesh.creation.box(extents=(0.1, 0.1, 0.1)).subdivide().subdivide()


def _off_the_face(n: int = 400) -> tuple[np.ndarray, np.ndarray]:
    """Points in front of / behind the box's +x face (|y|, |z| < 3 cm): signed distance = d."""
    rng = np.random.default_rng(0)
    d = rng.uniform(-0.02, 0.02, n)
    return np.c_[0.05 + d, rng.uniform(-0.03, 0.03, (n, 2))], d


def test_signed_distance_is_close_and_signed_on_a_box() -> None:
    pts, d = _off_the_face()
    sd = signed_distance(pts, BOX)
    assert sd.shape == (len(d),)
    assert (np.sign(sd) == np.sign(d)).all()
    assert np.abs(sd - d).max() < 1e-4  # measured 6e-5 m (1.2e-5 within 5 mm of the surface)


def test_signed_distance_is_exact_on_a_box() -> None:
    pts, d = _off_the_face()
    np.testing.assert_allclose(signed_distance(pts, BOX), d, atol=1e-9)


def test_signed_distance_of_a_single_point() -> None:
    box = trimesh.creation.box(extents=(0.1, 0.1, 0.1))  # 12 triangles
    point = np.array([[0.06, 0.0, 0.0]])
    assert signed_distance(np.repeat(point, 2, 0), box) == pytest.approx([0.01, 0.01], abs=1e-6)  # two: fine
    sd = signed_distance(point, box)
    assert np.shape(sd) == (1,) and float(np.ravel(sd)[0]) == pytest.approx(0.01, abs=1e-6)


def test_a_killed_grasp_run_resumes_its_shards_and_leaves_no_orphans(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The grasp tool's shard key is the mesh content and the settings, not the fresh temporary
    folder that holds the re-exported mesh: a run killed after its first shard (of two) is resumed
    by the next in the same shard folder, which labels only the missing shard, and once the grasp
    folder is written nothing is left beside it, not even the shards of another config's killed run."""
    mesh = tmp_path / "capsule.stl"
    trimesh.creation.capsule(height=0.12, radius=0.025).export(mesh)
    args = [str(mesh), "--n", "4", "--out", str(tmp_path / "grasps"), "--workers", "1"]  # participants 1 and 2: two shards
    orphan = tmp_path / ".grasps.shards-0123456789ab"  # another config's killed run
    orphan.mkdir()
    (orphan / "capsule-1.npz").write_bytes(b"partial")
    real, labelled = generate.label_grasps, []

    def killed_at_the_second(task: tuple) -> tuple:
        labelled.append(task[1])  # the shard's participant
        if len(labelled) == 2:
            raise KeyboardInterrupt
        return real(task)

    monkeypatch.setattr(generate, "label_grasps", killed_at_the_second)
    with pytest.raises(KeyboardInterrupt):
        grasp_main(args)
    (shards,) = set(tmp_path.glob(".grasps.shards-*")) - {orphan}
    assert [p.name for p in shards.iterdir()] == ["capsule-1.npz"] and not (tmp_path / "grasps").exists()

    labelled.clear()
    monkeypatch.setattr(generate, "label_grasps", lambda task: labelled.append(task[1]) or real(task))
    seen, assemble = [], generate._assemble
    monkeypatch.setattr(generate, "_assemble", lambda folder, shards, *rest: seen.append(shards) or assemble(folder, shards, *rest))
    grasp_main(args)
    assert seen == [shards] and labelled == [2]  # the same key: participant 1's shard was reused
    assert len(GraspFolder(tmp_path / "grasps").index["grasps"]) == 4
    assert sorted(p.name for p in tmp_path.iterdir()) == [".grasps.lock", "capsule.stl", "grasps"]
