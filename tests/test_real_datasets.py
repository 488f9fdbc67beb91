"""The real-dataset loaders on small fixtures in each dataset's own layout: counts, split rules,
frames, values that must come back, and errors that name the file and field."""

from __future__ import annotations

import datetime
import json
import logging
import pickle
import shutil
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
import trimesh
from _dataset_fixtures import (
    CONTACTPOSE_TEST,
    CONTACTPOSE_TRAIN,
    DEXYCB_SERIAL,
    DEXYCB_SUBJECT,
    apply,
    mano_hand,
    matrix,
    write_contactpose,
    write_dexycb,
    write_ho3d,
    write_perturbed_contactpose,
)
from _mano_fixture import write_mano_fixture

import s2contact.data.real  # noqa: F401  (registers the datasets)
from s2contact.data.real import s0_split
from s2contact.data.real.common import load_pickle
from s2contact.data.registry import build_dataset
from s2contact.data.sample import BACKGROUND, HAND, OBJECT
from s2contact.geometry.contact import capsule_contact
from s2contact.hand import MANO, MANO_ENV, build_hand_model
from s2contact.util.safe_pickle import DisallowedGlobal, LoaderError, MissingFile

FLIP = np.diag([1.0, -1.0, -1.0, 1.0])


@pytest.fixture(scope="module")
def mano_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("mano") / "MANO_RIGHT.pkl"
    write_mano_fixture(path)
    return path


def rebuild(mano_path: Path, params) -> np.ndarray:
    """Vertices of `params` through a fresh MANO layer: hand_params must reproduce the sample's hand."""
    layer = MANO(mano_path, ncomps=params.ncomps, flat_hand_mean=params.flat_hand_mean)
    args = [torch.as_tensor(a)[None] for a in (params.global_orient, params.pose, params.betas, params.transl)]
    with torch.no_grad():
        return layer(*args).vertices[0].numpy()


def copy_tree(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


# ------------------------------------------------------------------ ContactPose
@pytest.fixture(scope="module")
def contactpose(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    root = tmp_path_factory.mktemp("contactpose")
    return root, write_contactpose(root)


def test_contactpose_split_and_filter(contactpose, mano_path) -> None:
    root, _ = contactpose
    train = build_dataset("contactpose", "train", root=root, mano_path=mano_path)
    test = build_dataset("contactpose", "test", root=root, mano_path=mano_path)
    assert [g.id for g in train.grasps] == CONTACTPOSE_TRAIN  # 7 right-hand grasps: int(0.8 * 7) = 5 train
    assert [g.id for g in test.grasps] == CONTACTPOSE_TEST


def test_contactpose_sample(contactpose, mano_path) -> None:
    root, truth = contactpose
    ds = build_dataset("contactpose", "train", root=root, mano_path=mano_path)
    s = ds[0]
    t = truth[s.meta["id"]]
    assert s.meta == {"participant": 1, "intent": "handoff", "object": "banana", "id": "full1_handoff/banana", "hand_moving": 0}
    np.testing.assert_array_equal(s.obj_pose, np.eye(4))
    mesh = trimesh.load(t["folder"] / "banana.ply", process=False)
    np.testing.assert_allclose(s.obj_verts, mesh.vertices, atol=1e-6)  # vertex order kept
    red = t["red"].astype(np.float64)
    nz = red > 0
    want = np.zeros_like(red)
    lo, hi = red[nz].min(), red[nz].max()  # ContactPose's logistic curve through (lo, 0.05), (hi, 0.95)
    k, mu = 2 * np.log(19) / (hi - lo), (lo + hi) / 2
    want[nz] = 1 / (1 + np.exp(-k * (red[nz] - mu)))
    np.testing.assert_allclose(s.obj_contact, want, atol=1e-6)
    # hand: MANO with zero translation, moved by inv(pose_matrix(mTc)) (quaternion via SciPy here)
    fit = t["fit"]
    verts, joints = mano_hand(mano_path, 15, False, fit["pose"][:3], fit["pose"][3:], fit["betas"], np.zeros(3))
    hTm = np.linalg.inv(matrix(np.array(fit["mTc"]["rotation"]), np.array(fit["mTc"]["translation"])))
    np.testing.assert_allclose(s.hand_verts, apply(hTm, verts), atol=1e-5)
    # joints: ContactPose's mano_joints_with_fingertips takes the tips [333, 444, 672, 555, 745] in
    # MANO's index, middle, little, ring, thumb order, i.e. OpenPose joints 8, 12, 20, 16, 4
    joints[[8, 12, 20, 16, 4]] = verts[[333, 444, 672, 555, 745]]
    np.testing.assert_allclose(s.hand_joints, apply(hTm, joints), atol=1e-5)
    assert s.hand_params.model == "mano" and s.hand_params.ncomps == 15 and not s.hand_params.flat_hand_mean
    assert s.hand_params.fingertips == "contactpose"
    np.testing.assert_allclose(rebuild(mano_path, s.hand_params), s.hand_verts, atol=1e-5)
    # the model that refinement rebuilds from the parameters gives the dataset's own joints
    layer = build_hand_model(**s.hand_params.model_config(), path=mano_path)
    args = [torch.as_tensor(getattr(s.hand_params, k))[None] for k in ("global_orient", "pose", "betas", "transl")]
    np.testing.assert_allclose(layer(*args).joints[0].detach().numpy(), s.hand_joints, atol=1e-5)
    normals = torch.tensor(np.array(mesh.vertex_normals), dtype=torch.float32)[None]
    want_contact = capsule_contact(torch.as_tensor(s.hand_verts)[None], torch.as_tensor(s.obj_verts)[None], normals)[0]
    np.testing.assert_allclose(s.hand_contact, want_contact.numpy(), atol=1e-6)
    assert s.obj_diameter == pytest.approx(0.06, rel=0.01)


def test_contactpose_needs_mano(contactpose, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(MANO_ENV, raising=False)
    with pytest.raises(
        FileNotFoundError, match=r"'contactpose' needs MANO to turn its hand parameters into vertices.*mano\.is\.tue\.mpg\.de"
    ):
        build_dataset("contactpose", "train", root=contactpose[0])


def test_contactpose_bad_inputs(contactpose, mano_path, tmp_path: Path) -> None:
    with pytest.raises(MissingFile, match="no-such-root"):
        build_dataset("contactpose", "train", root=tmp_path / "no-such-root", mano_path=mano_path)
    root = copy_tree(contactpose[0], tmp_path / "cp")
    grasp = root / "full1_handoff" / "banana"

    def first() -> object:
        return build_dataset("contactpose", "train", root=root, mano_path=mano_path)[0]

    fits = grasp / "mano_fits_15.json"
    text = fits.read_text()
    fits.write_text(text[: len(text) // 2])
    with pytest.raises(LoaderError, match=r"banana/mano_fits_15\.json: not valid JSON"):
        first()
    data = json.loads(text)
    data[1]["pose"] = data[1]["pose"][:10]
    fits.write_text(json.dumps(data))
    with pytest.raises(LoaderError, match=r"mano_fits_15\.json: field 'pose' must have shape \(18\)"):
        first()
    fits.unlink()
    with pytest.raises(MissingFile, match=r"banana/mano_fits_15\.json: no such file"):
        first()
    fits.write_text(text)

    ply = grasp / "banana.ply"
    mesh = trimesh.load(ply, process=False)
    mesh.vertices[3] = np.nan
    mesh.export(ply)
    with pytest.raises(LoaderError, match=r"banana\.ply: field 'vertices' has NaN"):
        first()

    ann = grasp / "annotations.json"
    ann_text = ann.read_text()
    ann.write_text(json.dumps({"frames": []}))
    with pytest.raises(LoaderError, match=r"banana/annotations\.json: field 'hands' is missing"):
        first()
    ann.write_text(ann_text)
    (root / "full2_use" / "spoon").mkdir()
    with pytest.raises(LoaderError, match=r"full2_use/spoon: unknown ContactPose object 'spoon'"):
        first()


# ------------------------------------------------------------------ Perturbed ContactPose
@pytest.fixture(scope="module")
def perturbed(tmp_path_factory: pytest.TempPathFactory, mano_path: Path) -> tuple[Path, list[dict]]:
    root = tmp_path_factory.mktemp("perturbed")
    truth = write_perturbed_contactpose(root / "perturbed_contactpose_test.pkl", mano_path)
    return root, truth


def test_perturbed_contactpose(perturbed, mano_path) -> None:
    root, truth = perturbed
    ds = build_dataset("perturbed_contactpose", "test", root=root)
    assert len(ds) == 4 and len(ds.grasps) == 2  # ho_gt shared by each grasp's two perturbations
    for i, t in enumerate(truth):
        s = ds[i]
        assert s.meta["grasp"] == t["grasp"]
        assert s.object_name == ("toothbrush" if t["grasp"] == 0 else "unknown_200_verts")
        np.testing.assert_allclose(s.hand_verts, t["gt"]["hand_verts"], atol=1e-6)
        np.testing.assert_allclose(s.init_hand_verts, t["aug"]["hand_verts"], atol=1e-6)
        np.testing.assert_allclose(s.obj_contact, t["gt"]["obj_contact"][:, 0], atol=1e-6)
        np.testing.assert_allclose(s.hand_contact, t["gt"]["hand_contact"][:, 0], atol=1e-6)
        np.testing.assert_allclose(s.init_hand_params.pose, t["aug"]["hand_pose"][3:], atol=1e-6)
        np.testing.assert_array_equal(s.obj_pose, np.eye(4))
        np.testing.assert_allclose(rebuild(mano_path, s.hand_params), s.hand_verts, atol=1e-5)
        np.testing.assert_allclose(rebuild(mano_path, s.init_hand_params), s.init_hand_verts, atol=1e-5)


def test_perturbed_contactpose_bad_inputs(perturbed, mano_path, tmp_path: Path) -> None:
    with pytest.raises(MissingFile, match=r"perturbed_contactpose_train\.pkl: no such file"):
        build_dataset("perturbed_contactpose", "train", root=perturbed[0])
    raw = (perturbed[0] / "perturbed_contactpose_test.pkl").read_bytes()
    path = tmp_path / "perturbed_contactpose_test.pkl"
    path.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(LoaderError, match=r"perturbed_contactpose_test\.pkl: not a readable pickle, truncated"):
        build_dataset("perturbed_contactpose", "test", root=tmp_path)
    path.write_bytes(pickle.dumps([{"ho_gt": datetime.date(2020, 1, 1), "ho_aug": None}]))
    with pytest.raises(DisallowedGlobal, match=r"perturbed_contactpose_test\.pkl: the pickle refers to datetime\.date"):
        build_dataset("perturbed_contactpose", "test", root=tmp_path)

    # ContactOpt's HandObject with a wrong-shaped hand, then with NaN object vertices
    def broken(field: str, value: np.ndarray) -> Callable[[dict], None]:
        return lambda state: state.update({field: value})

    for field, value, message in (
        ("hand_verts", np.zeros((700, 3), np.float32), r"entry 0 ho_gt: field 'hand_verts' must have shape \(778, 3\)"),
        ("obj_verts", np.full((200, 3), np.nan, np.float32), r"entry 0 ho_gt: field 'obj_verts' has NaN"),
    ):
        write_perturbed_contactpose(path, mano_path, vertex_counts=(200,), per_grasp=1, edit=broken(field, value))
        with pytest.raises(LoaderError, match=message):
            build_dataset("perturbed_contactpose", "test", root=tmp_path)


# ------------------------------------------------------------------ HO-3D v2
@pytest.fixture(scope="module")
def ho3d(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    root = tmp_path_factory.mktemp("ho3d")
    return root, write_ho3d(root)


def test_ho3d_train(ho3d, mano_path) -> None:
    root, truth = ho3d
    ds = build_dataset("ho3d", "train", root=root, mano_path=mano_path)
    assert len(ds) == 2
    s = ds[1]
    t = truth[s.meta["id"]]
    meta = t["meta"]
    assert s.meta["id"] == "train/MC1/0001" and s.object_name == "006_mustard_bottle"
    R, _ = cv2.Rodrigues(meta["objRot"].astype(np.float64))
    want_pose = FLIP @ matrix(np.array([1.0, 0, 0, 0]), meta["objTrans"]) @ np.block([[R, np.zeros((3, 1))], [np.zeros((1, 3)), 1]])
    np.testing.assert_allclose(s.obj_pose, want_pose, atol=1e-6)
    assert s.obj_verts[:, 2].min() > 0  # in front of the camera after the OpenGL -> OpenCV flip
    assert s.image.shape == (48, 64, 3) and s.camera.width == 64 and s.camera.height == 48
    np.testing.assert_allclose(s.camera.K, meta["camMat"])
    np.testing.assert_allclose(s.depth, t["depth"], atol=0.5 * 0.00012498664727900177 + 1e-6)
    assert s.mask[5, 5] == HAND and s.mask[40, 50] == OBJECT and s.mask[40, 5] == BACKGROUND
    assert (s.mask == HAND).mean() == pytest.approx(0.25, abs=0.05)
    verts, joints = mano_hand(mano_path, None, True, meta["handPose"][:3], meta["handPose"][3:], meta["handBeta"], meta["handTrans"])
    np.testing.assert_allclose(s.hand_verts, apply(FLIP, verts), atol=1e-5)
    np.testing.assert_allclose(s.hand_joints, apply(FLIP, joints), atol=1e-5)
    assert s.hand_params.ncomps is None and s.hand_params.flat_hand_mean
    np.testing.assert_allclose(rebuild(mano_path, s.hand_params), s.hand_verts, atol=1e-5)
    assert s.obj_contact is None and s.hand_contact is None


def test_ho3d_evaluation(ho3d, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(MANO_ENV, raising=False)  # no hand parameters there: MANO is not needed
    ds = build_dataset("ho3d", "evaluation", root=ho3d[0])
    assert len(ds) == 1
    s = ds[0]
    assert s.hand_verts is None and s.hand_params is None and s.mask is None
    assert (s.meta["hand_root_x"], s.meta["hand_root_y"], s.meta["hand_root_z"]) == pytest.approx((0.01, -0.02, 0.4))
    assert (s.meta["hand_box_x0"], s.meta["hand_box_y1"]) == (10.0, 30.0)


def test_ho3d_bad_inputs(ho3d, mano_path, tmp_path: Path) -> None:
    root = copy_tree(ho3d[0], tmp_path / "ho3d")
    meta_path = root / "train" / "MC1" / "meta" / "0000.pkl"
    meta = load_pickle(meta_path, "HO-3D meta")  # the fixture we wrote, read the way the loader reads it
    ds = build_dataset("ho3d", "train", root=root, mano_path=mano_path)
    cases = [
        ({**meta, "objName": "999_unicorn"}, LoaderError, r"0000\.pkl: field 'objName' names an unknown object '999_unicorn'"),
        ({k: v for k, v in meta.items() if k != "handBeta"}, LoaderError, r"0000\.pkl: field 'handBeta' is missing"),
        ({**meta, "handPose": np.zeros(45)}, LoaderError, r"0000\.pkl: field 'handPose' must have shape \(48\)"),
        ({**meta, "objTrans": np.array([0, np.nan, 0])}, LoaderError, r"0000\.pkl: field 'objTrans' has NaN"),
        ({**meta, "extra": datetime.date(2020, 1, 1)}, DisallowedGlobal, r"0000\.pkl: the pickle refers to datetime\.date"),
    ]
    for bad, error, message in cases:
        meta_path.write_bytes(pickle.dumps(bad, protocol=2))
        with pytest.raises(error, match=message):
            ds[0]
    meta_path.write_bytes(pickle.dumps(meta, protocol=2)[:100])
    with pytest.raises(LoaderError, match=r"0000\.pkl: not a readable pickle"):
        ds[0]
    meta_path.unlink()
    with pytest.raises(MissingFile, match=r"meta/0000\.pkl: no such file"):
        ds[0]
    (root / "evaluation.txt").unlink()
    with pytest.raises(MissingFile, match=r"evaluation\.txt: no such file"):
        build_dataset("ho3d", "evaluation", root=root)


# ------------------------------------------------------------------ DexYCB
@pytest.fixture(scope="module")
def dexycb(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    root = tmp_path_factory.mktemp("dexycb")
    return root, write_dexycb(root)


def test_dexycb_s0_rule() -> None:
    assert [s0_split(0, q) for q in range(6)] == ["s0_train"] * 4 + ["s0_val", "s0_train"]
    assert s0_split(1, 9) == "s0_val" and s0_split(2, 9) == "s0_test" and s0_split(9, 94) == "s0_test"


def test_dexycb(dexycb, mano_path, caplog: pytest.LogCaptureFixture) -> None:
    root, truth = dexycb
    with caplog.at_level(logging.WARNING, logger="s2contact.data.real.dexycb"):
        ds = build_dataset("dexycb", "s0_train", root=root, mano_path=mano_path)
    assert len(ds) == 2 and ds.skipped_frames == 1 and ds.skipped_left_sequences == 1
    assert sum("skipped 1 frames without a hand" in r.getMessage() for r in caplog.records) == 1
    assert len(build_dataset("dexycb", "s0_val", root=root, mano_path=mano_path)) == 0
    s = ds[1]
    t = truth["frames"][2]
    assert s.meta["id"] == f"{DEXYCB_SUBJECT}/20200709_141754/{DEXYCB_SERIAL}/000002"
    assert s.object_name == "006_mustard_bottle"  # ycb_ids[ycb_grasp_ind] = 5
    want_pose = np.vstack([t["pose_y"][1], [0, 0, 0, 1]])
    np.testing.assert_allclose(s.obj_pose, want_pose, atol=1e-6)
    box = trimesh.creation.box(extents=(0.06, 0.09, 0.19))
    np.testing.assert_allclose(s.obj_verts, apply(want_pose, box.vertices), atol=1e-5)
    np.testing.assert_allclose(s.depth, t["depth_mm"] / 1000.0, atol=1e-7)
    np.testing.assert_allclose(s.camera.K, [[61, 0, 31], [0, 62, 23], [0, 0, 1]])
    assert s.mask[5, 5] == HAND and s.mask[25, 25] == OBJECT and s.mask[45, 55] == BACKGROUND  # other object
    pm = t["pose_m"][0]
    verts, joints = mano_hand(mano_path, 45, False, pm[:3], pm[3:48], truth["betas"], pm[48:])
    np.testing.assert_allclose(s.hand_verts, verts, atol=1e-5)
    np.testing.assert_allclose(s.hand_joints, joints, atol=1e-5)
    assert s.hand_params.ncomps == 45 and not s.hand_params.flat_hand_mean


def test_dexycb_bad_inputs(dexycb, mano_path, tmp_path: Path) -> None:
    root = copy_tree(dexycb[0], tmp_path / "dexycb")
    ds = build_dataset("dexycb", "s0_train", root=root, mano_path=mano_path)
    label = dexycb[1]["frames"][0]["label_path"]
    label = root / label.relative_to(dexycb[0])
    raw = label.read_bytes()
    with np.load(label) as data:
        arrays = dict(data)
    np.savez(label, **{**arrays, "pose_m": np.zeros((1, 48), np.float32)})
    with pytest.raises(LoaderError, match=r"labels_000000\.npz: field 'pose_m' must have shape \(1, 51\)"):
        ds[0]
    np.savez(label, **{k: v for k, v in arrays.items() if k != "seg"})
    with pytest.raises(LoaderError, match=r"labels_000000\.npz: field\(s\) 'seg' missing"):
        ds[0]
    label.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(LoaderError, match=r"labels_000000\.npz: not a readable \.npz"):
        ds[0]
    label.write_bytes(raw)
    (label.parent / "color_000000.jpg").unlink()  # a frame lost from a partial copy: found when it is read
    with pytest.raises(MissingFile, match=r"color_000000\.jpg: no such file"):
        ds[0]
    meta_path = root / DEXYCB_SUBJECT / "20200709_141754" / "meta.yml"
    meta_path.write_text(meta_path.read_text().replace("- 5", "- 42"))
    with pytest.raises(LoaderError, match=r"meta\.yml: field 'ycb_ids' holds unknown YCB object id 42"):
        build_dataset("dexycb", "s0_train", root=root, mano_path=mano_path)
    with pytest.raises(MissingFile, match="DexYCB root"):
        build_dataset("dexycb", "s0_train", root=tmp_path / "missing", mano_path=mano_path)


def test_dexycb_subject_folders(dexycb, mano_path, tmp_path: Path) -> None:
    """The released names (dex-ycb-toolkit's) and the pre-release ones both load; neither found
    names every folder looked for; one subject under both names is refused."""
    root = copy_tree(dexycb[0], tmp_path / "dexycb")
    released = len(build_dataset("dexycb", "s0_train", root=root, mano_path=mano_path))
    (root / DEXYCB_SUBJECT).rename(root / "20200709-weiy")
    assert len(build_dataset("dexycb", "s0_train", root=root, mano_path=mano_path)) == released > 0
    (root / DEXYCB_SUBJECT).mkdir()
    with pytest.raises(LoaderError, match=r"subject 1 is there twice, as 20200709-subject-01/ and 20200709-weiy/"):
        build_dataset("dexycb", "s0_train", root=root, mano_path=mano_path)
    (root / DEXYCB_SUBJECT).rmdir()
    (root / "20200709-weiy").rename(root / "subject-one")
    with pytest.raises(
        FileNotFoundError, match=r"looked for the released names 20200709-subject-01, .*20201022-subject-10 and the pre-release"
    ):
        build_dataset("dexycb", "s0_train", root=root, mano_path=mano_path)
