"""The video worlds (synth_ho3d, synth_dexycb), the network batch, pictures and the grasp command."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh
from _helpers import builds_after_the_lock, refusal
from scipy.ndimage import binary_dilation

from s2contact.data import BACKGROUND, HAND, OBJECT, build_dataset
from s2contact.data.batch import BatchConfig, make_batch
from s2contact.data.estimator import ar1 as _ar1
from s2contact.data.grasp.__main__ import main as grasp_main
from s2contact.data.grasp_folder import GraspFolder
from s2contact.data.show import main as show_main
from s2contact.geometry.objects import load_object, make_object
from s2contact.hand import build_hand_model


@pytest.fixture(scope="module")
def cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("cache")


@pytest.fixture(scope="module")
def ho3d(cache: Path):
    return {split: build_dataset("synth_ho3d", split, profile="smoke", root=cache, workers=1) for split in ("train", "evaluation")}


def test_ho3d_frames_are_consistent(ho3d) -> None:
    train, evaluation = ho3d["train"], ho3d["evaluation"]
    assert len(train) == 2 * 2 and len(evaluation) == 3 * 2  # smoke: sequences x frames
    assert all(train[i].obj_contact is None and train[i].hand_contact is None for i in range(len(train)))
    assert {evaluation[i].object_name for i in range(len(evaluation))} == {"mustard_bottle", "potted_meat_can", "bleach_cleanser"}
    hand = build_hand_model("synthetic", ncomps=15)
    for i in range(len(evaluation)):
        s = evaluation[i]
        assert s.obj_contact is not None and s.image.shape == (48, 64, 3) and s.mask.dtype == np.uint8
        assert set(np.unique(s.mask)) <= {BACKGROUND, HAND, OBJECT} and (s.mask == HAND).any() and (s.mask == OBJECT).any()
        assert (s.depth[s.mask > 0] > 0.3).all() and (s.depth[s.mask == 0] == 0).all()
        # the canonical object moved by obj_pose is obj_verts; everything is in front of the camera
        canon = make_object(s.object_name).mesh.vertices
        np.testing.assert_allclose(canon @ s.obj_pose[:3, :3].T.astype(np.float64) + s.obj_pose[:3, 3], s.obj_verts, atol=1e-5)
        assert (s.hand_verts[:, 2] > 0).all() and (s.obj_verts[:, 2] > 0).all()
        # hand parameters in the camera frame rebuild the hand, truth and estimate
        for params, verts in ((s.hand_params, s.hand_verts), (s.init_hand_params, s.init_hand_verts)):
            t = lambda a: torch.as_tensor(np.array(a))[None]  # noqa: E731
            out = hand(t(params.global_orient), t(params.pose), t(params.betas), t(params.transl))
            np.testing.assert_allclose(out.vertices[0].numpy(), verts, atol=2e-5)

        # the rendered hand is where the truth projects: its vertices land on hand or object pixels
        # (the object hides some), up to one pixel at the silhouette (a pixel is ~8 mm here)
        def on_mask(verts: np.ndarray, s=s) -> float:
            uv = verts @ s.camera.K.T.astype(np.float64)
            col, row = np.floor(uv[:, :2] / uv[:, 2:]).astype(int).T
            inside = (col >= 0) & (col < 64) & (row >= 0) & (row < 48)
            grown = binary_dilation(s.mask > 0)
            return float(np.mean(inside & grown[row.clip(0, 47), col.clip(0, 63)]))

        assert on_mask(s.hand_verts) > 0.98
        assert on_mask(s.hand_verts + np.array([0.0, 0.0, -0.25], dtype=np.float32)) < 0.9  # a wrong depth would not
        assert not np.allclose(s.init_hand_verts, s.hand_verts) and not np.allclose(s.init_obj_pose, s.obj_pose)


def test_estimator_noise_is_temporally_correlated_with_its_std() -> None:
    rng = np.random.default_rng(0)
    std = np.array([0.005, 0.005, 0.02])
    e = _ar1(rng, 20000, std, 0.9)
    np.testing.assert_allclose(e.std(0), std, rtol=0.08)  # stationary std, largest along z
    lag1 = [np.corrcoef(e[1:, k], e[:-1, k])[0, 1] for k in range(3)]
    np.testing.assert_allclose(lag1, 0.9, atol=0.02)


def test_dexycb_uses_other_cameras(cache: Path, ho3d) -> None:
    dex = build_dataset("synth_dexycb", "s0_test", profile="smoke", root=cache, workers=1)
    s, h = dex[0], ho3d["evaluation"][0]
    assert s.camera.K[0, 0] != h.camera.K[0, 0]  # another focal length
    assert s.obj_verts[:, 2].mean() > 0.55  # further away (0.6-0.9 m)
    assert s.obj_contact is not None and s.meta["id"].startswith("synth_dexycb/s0_test/")


def test_make_batch(ho3d) -> None:
    samples = [ho3d["evaluation"][i] for i in range(3)]
    a = make_batch(samples, BatchConfig(obj_points=256), torch.Generator().manual_seed(0))
    b = make_batch(samples, BatchConfig(obj_points=256), torch.Generator().manual_seed(0))
    assert a.pos.shape == (3, 778 + 256, 3) and a.feat.shape == (3, 778 + 256, 25)
    torch.testing.assert_close(a.feat, b.feat)
    torch.testing.assert_close(a.obj_index, b.obj_index)
    # input hand is the estimate; targets are the sampled vertices' contact
    torch.testing.assert_close(a.hand_verts[0], torch.as_tensor(samples[0].init_hand_verts))
    torch.testing.assert_close(a.obj_contact[1], torch.as_tensor(samples[1].obj_contact)[a.obj_index[1]])
    assert a.feat[:, :778, 0].eq(1).all() and a.feat[:, 778:, 0].eq(0).all()
    # hand normals point out of the closed hand: moving along them leaves the mesh, against them
    # enters it (a few outward probes land in a neighbouring finger of a closed grasp)
    closed = build_hand_model("synthetic", ncomps=None, flat_hand_mean=True).closed_faces.numpy()
    mesh = trimesh.Trimesh(a.hand_verts[0].numpy(), closed, process=False)
    outward, inward = (mesh.contains((a.hand_verts[0] + sign * 0.001 * a.hand_normals[0]).numpy()).mean() for sign in (1, -1))
    assert outward < 0.05 and inward > 0.9, (outward, inward)
    unlabelled = make_batch([ho3d["train"][0]], BatchConfig(obj_points=64))
    assert unlabelled.obj_contact is None and unlabelled.hand_contact is None


def test_show_writes_pictures(tmp_path: Path, cache: Path, ho3d) -> None:
    frame = ["synth_ho3d", "--split", "evaluation", "--profile", "smoke", "--root", str(cache)]
    show_main(["--hand", "--out", str(tmp_path / "hand.png")])
    show_main([*frame, "--index", "1", "--out", str(tmp_path / "frame.png")])
    for name in ("hand.png", "frame.png"):
        data = (tmp_path / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000
    assert "--index 99 is outside" in refusal(show_main, [*frame, "--index", "99", "--out", str(tmp_path / "x.png")])


def test_contact_colours_read_against_the_colour_bar() -> None:
    """A face in contact keeps `contact_colors`' colour (the colour bar's), unshaded; a face of the
    lowest bin is grey, shaded by the headlight (never lighter than the grey)."""
    import matplotlib.pyplot as plt

    from s2contact.data.show import LOWEST_BIN, contact_colormap, contact_colors, draw_contact

    verts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]], dtype=float)
    faces = np.array([[0, 1, 2], [0, 1, 3], [1, 3, 4]])
    contact = np.array([0.5, 0.6, 0.7, 0.0, 0.0])  # face 0 in contact, face 2 in the lowest bin, face 1 mixed
    ax = plt.figure().add_subplot(projection="3d")
    draw_contact(ax, verts, faces, contact)
    drawn = ax.collections[0].get_facecolor()[:, :3]
    np.testing.assert_allclose(drawn[0], contact_colors(contact)[faces[0]].mean(0), atol=1e-6)
    np.testing.assert_allclose(contact_colormap()(0.6)[:3], contact_colors(np.array([0.6]))[0], atol=1e-6)  # the bar's colour
    grey = contact_colors(np.array([LOWEST_BIN / 2]))[0]
    assert (drawn[2] <= grey + 1e-6).all() and (drawn[2] < grey - 1e-3).any()  # shaded: the shape shows
    plt.close("all")


def test_grasp_command_on_a_user_mesh(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    mesh = tmp_path / "capsule.stl"
    trimesh.creation.capsule(height=0.12, radius=0.025).export(mesh)
    out = tmp_path / "grasps"
    grasp_main([str(mesh), "--n", "2", "--out", str(out), "--workers", "1"])
    printed = capsys.readouterr().out
    assert '"acceptance_rate"' in printed and "penetration_max_mm" in printed
    assert (out / "grasp0.png").is_file()
    ds = build_dataset("folder", "train", root=out)
    s = ds[0]
    assert s.object_name == "capsule" and s.obj_contact.max() == pytest.approx(0.95)
    assert sorted(p.name for p in tmp_path.iterdir()) == [".grasps.lock", "capsule.stl", "grasps"]  # nothing left beside it but the lock
    with pytest.raises(SystemExit) as refused:  # a user error: one line naming the file, exit status 2
        grasp_main([str(tmp_path / "missing.ply"), "--n", "2", "--out", str(tmp_path / "g2")])
    assert refused.value.code == 2 and "missing.ply: no such mesh file" in capsys.readouterr().err


def test_load_object(tmp_path: Path) -> None:
    assert load_object("apple").name == "apple"
    path = tmp_path / "box.obj"
    trimesh.creation.box(extents=(0.05, 0.06, 0.07)).export(path)
    assert load_object(path).diameter == pytest.approx(np.sqrt(0.05**2 + 0.06**2 + 0.07**2))
    with pytest.raises(KeyError, match="neither a procedural object"):
        load_object("teapot")


def test_video_generation_waits_for_another_process(tmp_path: Path, ho3d) -> None:
    """A second process that wants the same uncached video world waits for the first's lock."""
    first = builds_after_the_lock(tmp_path / ho3d["train"].folder.name, tmp_path, "synth_ho3d", "train")
    np.testing.assert_array_equal(first.hand_verts, ho3d["train"][0].hand_verts)
    np.testing.assert_array_equal(first.image, ho3d["train"][0].image)


def test_video_generation_removes_what_a_killed_render_worker_left(tmp_path: Path, ho3d) -> None:
    """A sequence whose writer was killed left only its temporary folder: the next generation
    removes that folder under the lock and renders the sequence again, the same as before."""
    import shutil

    folder = shutil.copytree(ho3d["train"].folder, tmp_path / ho3d["train"].folder.name)
    shutil.rmtree(folder / "00001")
    (folder / ".00001.tmp-killed").mkdir()
    (folder / ".00001.tmp-killed" / "image.npy").write_bytes(b"half")
    again = build_dataset("synth_ho3d", "train", profile="smoke", root=tmp_path, workers=1)
    assert not (folder / ".00001.tmp-killed").exists() and (folder / "00001").is_dir()
    np.testing.assert_array_equal(again[len(again) - 1].image, ho3d["train"][len(again) - 1].image)


def test_grasp_command_is_reproducible_and_never_replaces_what_is_not_its_own(tmp_path: Path) -> None:
    """The same mesh content and --seed give the same grasps from any path; an --out holding other
    files, or grasps of another config, is refused with nothing touched; --force regenerates; a
    killed writer's temporary folder is cleaned up."""
    mesh = tmp_path / "a" / "capsule.stl"
    mesh.parent.mkdir()
    trimesh.creation.capsule(height=0.12, radius=0.025).export(mesh)
    moved = tmp_path / "b" / "capsule.stl"
    moved.parent.mkdir()
    moved.write_bytes(mesh.read_bytes())
    (tmp_path / ".g2.tmp-killed").mkdir()  # what a killed writer of g2 left
    grasp_main([str(mesh), "--n", "2", "--out", str(tmp_path / "g1"), "--workers", "1"])
    grasp_main([str(moved), "--n", "2", "--out", str(tmp_path / "g2"), "--workers", "1"])
    first, second = (GraspFolder(tmp_path / g) for g in ("g1", "g2"))
    np.testing.assert_array_equal(first.arrays["hand_params"], second.arrays["hand_params"])
    assert first.index["config"] == second.index["config"] and "mesh_sha1" in first.index["config"]
    assert not (tmp_path / ".g2.tmp-killed").exists()

    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("precious")
    assert "is not empty and is not a grasp folder (no index.json); refusing to replace it" in refusal(
        grasp_main, [str(mesh), "--n", "2", "--out", str(mine)]
    )
    assert (mine / "thesis.tex").read_text() == "precious" and sorted(p.name for p in mine.iterdir()) == ["thesis.tex"]

    before = first.arrays["hand_params"].copy()
    for other in (["--seed", "1"], ["--n", "3"], ["--scale", "1.01"]):
        assert "holds grasps generated with" in refusal(grasp_main, [str(mesh), "--n", "2", "--out", str(tmp_path / "g1"), *other])
    np.testing.assert_array_equal(GraspFolder(tmp_path / "g1").arrays["hand_params"], before)
    grasp_main([str(mesh), "--n", "2", "--out", str(tmp_path / "g1"), "--seed", "1", "--force", "--workers", "1"])
    assert GraspFolder(tmp_path / "g1").index["config"]["seed"] == 1


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--n", "0"], "--n must be at least 2"),
        (["--n", "1"], "--n must be at least 2"),
        (["--n", "2", "--scale", "0"], "--scale must be positive"),
    ],
)
def test_grasp_command_rejects_bad_numbers(tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], message: str) -> None:
    assert message in refusal(grasp_main, [str(tmp_path / "any.ply"), "--out", str(tmp_path / "g"), *args])
    assert not (tmp_path / "g").exists()
