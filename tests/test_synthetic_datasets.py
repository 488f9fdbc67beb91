"""The embedded ContactPose-like world (`synth_contactpose`, `synth_perturbed_contactpose`) at the
smoke profile, its on-disk cache, the grasp-folder reader ("folder") with its errors, and `Sample`
validation. The world is generated once per module in a temporary cache (``$S2CONTACT_CACHE``)."""

from __future__ import annotations

import json
import shutil
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import torch
from _helpers import builds_after_the_lock

from s2contact.data import (
    Camera,
    HandParams,
    Sample,
    build_dataset,
    get_dataset_spec,
    list_datasets,
    perturb_hand,
)
from s2contact.data.grasp_folder import GraspFolder
from s2contact.data.sample import split_params
from s2contact.data.synthetic import CONTACTPOSE_PROFILES
from s2contact.geometry.objects import make_object
from s2contact.hand import build_hand_model

SMOKE = CONTACTPOSE_PROFILES["smoke"]
ARRAY_FIELDS = ("obj_verts", "obj_faces", "obj_pose", "hand_verts", "hand_joints", "obj_contact", "hand_contact")


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, object]]:
    """The smoke world (seed 0) generated on two worker processes into a fresh cache named by
    $S2CONTACT_CACHE (regenerations below run in this process: workers=1, cached synthesizers)."""
    cache = tmp_path_factory.mktemp("cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("S2CONTACT_CACHE", str(cache))
        train = build_dataset("synth_contactpose", "train", profile="smoke", world="v1", workers=2)
        test = build_dataset("synth_contactpose", "test", profile="smoke", world="v1")
        yield {"cache": cache, "train": train, "test": test, "root": train.folder.root}


@pytest.fixture(scope="module")
def hand15() -> torch.nn.Module:
    return build_hand_model("synthetic", ncomps=15)


def _rebuild(hand: torch.nn.Module, params: HandParams) -> tuple[np.ndarray, np.ndarray]:
    assert params.model == "synthetic" and params.ncomps == 15 and params.flat_hand_mean is False
    t = lambda a: torch.as_tensor(np.array(a))[None]  # noqa: E731
    with torch.no_grad():
        out = hand(t(params.global_orient), t(params.pose), t(params.betas), t(params.transl))
    return out.vertices[0].numpy(), out.joints[0].numpy()


def _all(ds) -> list[Sample]:
    return [ds[i] for i in range(len(ds))]


def _assert_same_samples(a: list[Sample], b: list[Sample]) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert x.object_name == y.object_name and x.meta == y.meta
        for name in ARRAY_FIELDS:
            np.testing.assert_array_equal(getattr(x, name), getattr(y, name), err_msg=name)
        for name in ("global_orient", "pose", "betas", "transl"):
            np.testing.assert_array_equal(getattr(x.hand_params, name), getattr(y.hand_params, name), err_msg=name)


# ------------------------------------------------------------------ synth_contactpose
def test_cache_location_and_splits_follow_the_80_percent_rule(world) -> None:
    root = world["root"]
    assert root.parent == world["cache"] and root.name.startswith("contactpose-")
    assert not list(world["cache"].glob(".*.shards-*"))  # shards are removed once assembled
    index = json.loads((root / "index.json").read_text())
    G = len(index["grasps"])
    requests = SMOKE.participants * 2 * len(SMOKE.objects)  # participants × intents × objects
    assert G == requests - len(index["stats"]["failures"]) and G >= requests - 1
    n_train = int(0.8 * G)
    assert index["splits"] == {"train": list(range(n_train)), "test": list(range(n_train, G))}
    assert len(world["train"]) == n_train and len(world["test"]) == G - n_train
    assert world["train"].name == "synth_contactpose" and world["train"].split == "train"
    participants = [g["participant"] for g in index["grasps"]]
    assert participants == sorted(participants)  # participant order: the first 80 % train
    assert {g["object"] for g in index["grasps"]} == set(SMOKE.objects)
    assert index["hand"] == {"model": "synthetic", "ncomps": 15, "flat_hand_mean": False}


def test_samples_validate_and_params_rebuild_the_hand(world, hand15) -> None:
    objects = {name: make_object(name) for name in SMOKE.objects}
    for ds in (world["train"], world["test"]):
        for i, s in enumerate(_all(ds)):
            obj = objects[s.object_name].mesh
            assert s.meta["id"] == f"grasp{ds.ids[i]}" and s.meta["object"] == s.object_name
            assert s.obj_verts.shape == (len(obj.vertices), 3) and s.obj_verts.dtype == np.float32
            np.testing.assert_allclose(s.obj_verts, obj.vertices, atol=1e-6)  # the object frame
            np.testing.assert_array_equal(s.obj_faces, obj.faces)
            np.testing.assert_array_equal(s.obj_pose, np.eye(4))
            assert s.hand_verts.shape == (778, 3) and s.hand_joints.shape == (21, 3)
            assert s.obj_contact.shape == (len(obj.vertices),) and s.hand_contact.shape == (778,)
            for c in (s.obj_contact, s.hand_contact):
                assert c.dtype == np.float32 and c.min() >= 0 and c.max() <= 1
            assert s.obj_contact.max() == pytest.approx(0.95)  # thermal normalisation: largest -> 0.95
            assert (s.obj_contact == 0).sum() > len(obj.vertices) / 2  # the hand touches a patch
            assert s.hand_contact.max() > 0.3  # some hand vertices lie on the object
            assert s.init_hand_verts is None and s.input_hand[0] is s.hand_verts
            verts, joints = _rebuild(hand15, s.hand_params)
            np.testing.assert_allclose(verts, s.hand_verts, atol=1e-5, rtol=0)
            np.testing.assert_allclose(joints, s.hand_joints, atol=1e-5, rtol=0)


def test_cache_reload_and_determinism(world, tmp_path_factory: pytest.TempPathFactory) -> None:
    root = world["root"]
    stamp = (root / "index.json").stat().st_mtime_ns
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("S2CONTACT_CACHE", str(world["cache"]))
        again = build_dataset("synth_contactpose", "train", profile="smoke", world="v1")
    assert again.folder.root == root and (root / "index.json").stat().st_mtime_ns == stamp  # loaded, not rebuilt
    reference = _all(world["train"]) + _all(world["test"])
    _assert_same_samples(_all(again), _all(world["train"]))
    # generated again from scratch elsewhere (root= instead of the environment), in this process
    # rather than on two workers (the cache key ignores `workers`): the same world
    fresh = tmp_path_factory.mktemp("fresh")
    regen = [build_dataset("synth_contactpose", split, profile="smoke", root=fresh, world="v1", workers=1) for split in ("train", "test")]
    assert regen[0].folder.root == fresh / root.name  # the folder name is the config's hash
    _assert_same_samples(_all(regen[0]) + _all(regen[1]), reference)
    # another seed: other hand shapes and grasps
    other = build_dataset(
        "synth_contactpose", "train", profile="smoke", seed=1, world="v1", root=tmp_path_factory.mktemp("seed1"), workers=1
    )
    assert other.folder.root.name != root.name
    first = other[0]
    assert not np.allclose(first.hand_params.betas, reference[0].hand_params.betas)
    assert not np.allclose(first.hand_verts, reference[0].hand_verts, atol=1e-3)


# ------------------------------------------------------------------ synth_perturbed_contactpose
def test_perturbed_protocol(world, hand15) -> None:
    cfg = SMOKE.perturb
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("S2CONTACT_CACHE", str(world["cache"]))
        sets = {split: build_dataset("synth_perturbed_contactpose", split, profile="smoke", world="v1") for split in ("train", "test")}
    folder = world["train"].folder
    shifts = []
    for split, n in (("train", cfg.per_train), ("test", cfg.per_test)):
        ds, ids = sets[split], folder.split(split)
        assert ds.folder.root == world["root"]  # the same grasp folder, no second world
        assert len(ds) == len(ids) * n
        # the exact construction: row g·n + i is perturbation i of grasp ids[g], one seeded draw
        params = np.asarray(folder.arrays["hand_params"])[ids]
        go, pose, betas, transl = (torch.as_tensor(np.ascontiguousarray(a)) for a in split_params(params, 15))
        expected = perturb_hand(go, pose, transl, split, cfg, torch.Generator().manual_seed(0))
        for row, s in enumerate(_all(ds)):
            g = ids[row // n]
            assert s.meta["id"] == f"grasp{g}-p{row}"
            np.testing.assert_array_equal(s.hand_verts, world[split][row // n].hand_verts)  # ground truth untouched
            init = s.init_hand_params
            for got, want in zip((init.global_orient, init.pose, init.transl), expected):
                np.testing.assert_allclose(got, want[row].numpy(), atol=1e-6)
            np.testing.assert_array_equal(init.betas, s.hand_params.betas)  # the shape is not perturbed
            assert np.linalg.norm(s.init_hand_verts - s.hand_verts, axis=1).mean() > 0.005
            assert not np.allclose(s.init_hand_joints, s.hand_joints, atol=1e-3)
            assert s.input_hand[0] is s.init_hand_verts
            verts, joints = _rebuild(hand15, init)
            np.testing.assert_allclose(verts, s.init_hand_verts, atol=1e-5, rtol=0)
            np.testing.assert_allclose(joints, s.init_hand_joints, atol=1e-5, rtol=0)
            shifts.append(init.transl - s.hand_params.transl)
    # (6·2 + 2·1) × 3 draws of N(0, 5 cm): the sample std is within ±40 % of the configured one (≈ 4.6 cm)
    assert 0.6 * cfg.transl_std < np.std(shifts) < 1.4 * cfg.transl_std
    assert [p.name for p in (world["root"]).glob("perturbed_*")]  # written once into the folder


# ------------------------------------------------------------------ the grasp-folder dataset
def test_folder_dataset_reads_the_same_samples(world) -> None:
    root = world["root"]
    for split in ("train", "test"):
        ds = build_dataset("folder", split, root=root)
        assert ds.name == "folder" and len(ds) == len(world[split])
        _assert_same_samples(_all(ds), _all(world[split]))
    cfg = SMOKE.perturb
    perturbed = build_dataset("folder", "train", root=str(root), perturbed=True, per_train=cfg.per_train, per_test=cfg.per_test)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("S2CONTACT_CACHE", str(world["cache"]))
        synth = build_dataset("synth_perturbed_contactpose", "train", profile="smoke", world="v1")
    assert len(perturbed) == len(synth) > 0
    for a, b in zip(_all(perturbed), _all(synth), strict=True):
        np.testing.assert_array_equal(a.init_hand_verts, b.init_hand_verts)
    with pytest.raises(TypeError, match="unexpected options for an unperturbed folder dataset: per_train"):
        build_dataset("folder", "train", root=root, per_train=2)


def test_perturbation_cache_depends_on_the_noise(world, tmp_path: Path) -> None:
    root = _copy(world, tmp_path, "noise")
    counts = dict(perturbed=True, per_train=SMOKE.perturb.per_train, per_test=SMOKE.perturb.per_test)
    noisy = build_dataset("folder", "train", root=root, **counts)[0]
    assert not np.allclose(noisy.init_hand_params.transl, noisy.hand_params.transl)
    clean = build_dataset("folder", "train", root=root, transl_std=0.0, rot_std=0.0, pca_std=0.0, **counts)[0]
    np.testing.assert_array_equal(clean.init_hand_params.transl, clean.hand_params.transl)  # no noise asked


def _copy(world, tmp_path: Path, name: str) -> Path:
    dst = tmp_path / name
    shutil.copytree(world["root"], dst)
    return dst


def test_folder_errors_name_the_file_or_field(world, tmp_path: Path) -> None:
    G = len(json.loads((world["root"] / "index.json").read_text())["grasps"])
    with pytest.raises(ValueError, match=r"dataset 'folder' reads your copy of the data: pass root="):
        build_dataset("folder", "train")
    with pytest.raises(FileNotFoundError, match=r"nowhere.index\.json: not a grasp folder"):
        build_dataset("folder", "train", root=tmp_path / "nowhere")
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match=r"empty.index\.json: not a grasp folder"):
        build_dataset("folder", "train", root=tmp_path / "empty")
    # a truncated array
    cut = _copy(world, tmp_path, "cut")
    data = (cut / "hand_verts.npy").read_bytes()
    (cut / "hand_verts.npy").write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match=r"cut.hand_verts\.npy: unreadable or truncated array"):
        build_dataset("folder", "train", root=cut)
    # a missing array
    gone = _copy(world, tmp_path, "gone")
    (gone / "hand_contact.npy").unlink()
    with pytest.raises(FileNotFoundError, match=r"gone.hand_contact\.npy: missing array"):
        GraspFolder(gone)
    # a wrong shape
    wrong = _copy(world, tmp_path, "wrong")
    np.save(wrong / "hand_verts.npy", np.zeros((G, 777, 3), np.float32))
    with pytest.raises(ValueError, match=rf"wrong.hand_verts\.npy: shape \({G}, 777, 3\), expected \({G}, 778, 3\)"):
        build_dataset("folder", "train", root=wrong)
    offsets = _copy(world, tmp_path, "offsets")
    np.save(offsets / "obj_offsets.npy", np.load(offsets / "obj_offsets.npy") + 1)
    with pytest.raises(ValueError, match=r"obj_offsets\.npy: offsets end at"):
        GraspFolder(offsets)
    # NaN vertices: the folder opens, the bad grasp raises when read, naming file and grasp
    nan = _copy(world, tmp_path, "nan")
    verts = np.load(nan / "hand_verts.npy")
    verts[1, 5, 0] = np.nan
    np.save(nan / "hand_verts.npy", verts)
    ds = build_dataset("folder", "train", root=nan)
    ds[0]
    with pytest.raises(ValueError, match=r"nan.hand_verts\.npy: grasp 1 has NaN or infinite vertices"):
        ds[1]
    # a broken index
    bad = _copy(world, tmp_path, "bad")
    index = json.loads((bad / "index.json").read_text())
    (bad / "index.json").write_text("{not json")
    with pytest.raises(ValueError, match=r"index\.json: not valid JSON"):
        GraspFolder(bad)
    (bad / "index.json").write_text(json.dumps({k: v for k, v in index.items() if k != "splits"}))
    with pytest.raises(ValueError, match=r"index\.json: missing field 'splits'"):
        GraspFolder(bad)
    (bad / "index.json").write_text(json.dumps(index | {"format": "s2contact-grasps/0"}))
    with pytest.raises(ValueError, match=r"format 's2contact-grasps/0', expected 's2contact-grasps/1'"):
        GraspFolder(bad)
    with pytest.raises(ValueError, match=r"no split 'val'; it has train, test"):
        GraspFolder(world["root"]).split("val")


def test_registry_errors() -> None:
    assert {"synth_contactpose", "synth_perturbed_contactpose", "folder"} <= set(list_datasets())
    assert "folder" in list_datasets("real") and "synth_contactpose" in list_datasets("synthetic")
    with pytest.raises(ValueError, match=r"dataset 'synth_contactpose' has no split 'val'; its splits are train, test"):
        build_dataset("synth_contactpose", "val", profile="smoke")
    with pytest.raises(KeyError, match=r"unknown dataset 'contactpose2'; available: .*synth_contactpose"):
        build_dataset("contactpose2", "train")
    with pytest.raises(ValueError, match=r"unknown profile 'huge'; use one of smoke, quick, paper"):
        build_dataset("synth_contactpose", "train", profile="huge")
    for name in list_datasets("real"):  # every real dataset needs the user's copy
        with pytest.raises(ValueError, match=rf"dataset '{name}' reads your copy of the data: pass root="):
            build_dataset(name, get_dataset_spec(name).splits[0])


# ------------------------------------------------------------------ Sample validation
def _sample(**changes: object) -> Sample:
    verts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=np.float64) * 0.05
    base = dict(
        object_name="tet",
        obj_verts=verts,
        obj_faces=np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], np.int32),
        obj_diameter=0.07,
        obj_pose=np.eye(4),
        hand_verts=np.zeros((778, 3)),
        hand_joints=np.zeros((21, 3)),
        obj_contact=np.array([0.0, 0.5, 1.0, 0.2]),
        hand_contact=np.zeros(778),
        meta={"id": "s1"},
    )
    return Sample(**(base | changes))


def test_sample_converts_and_validates() -> None:
    s = _sample()
    assert s.obj_verts.dtype == np.float32 and s.obj_faces.dtype == np.int64 and s.obj_pose.dtype == np.float32
    assert s.input_hand[0] is s.hand_verts
    cases = {
        "obj_verts": (np.zeros((4, 2)), r"field 'obj_verts' must have shape \(N, 3\), got \(4, 2\)"),
        "obj_pose": (np.eye(3), r"field 'obj_pose' must have shape \(4, 4\)"),
        "hand_verts": (np.zeros((777, 3)), r"field 'hand_verts' must have shape \(778, 3\), got \(777, 3\)"),
        "init_hand_joints": (np.zeros((20, 3)), r"field 'init_hand_joints' must have shape \(21, 3\)"),
        "obj_contact": (np.zeros(5), r"field 'obj_contact' must have shape \(4\), got \(5,\)"),
        "hand_contact": (np.full(778, -0.1), r"field 'hand_contact' must lie in \[0, 1\], got \[-0.1, -0.1\]"),
    }
    for name, (value, pattern) in cases.items():
        with pytest.raises(ValueError, match=rf"sample 's1': {pattern}"):
            _sample(**{name: value})
    joints = np.zeros((21, 3))
    joints[3, 1] = np.nan
    with pytest.raises(ValueError, match=r"field 'hand_joints' has NaN or infinite values"):
        _sample(hand_joints=joints)
    with pytest.raises(ValueError, match=r"field 'obj_verts' has NaN or infinite values"):
        _sample(obj_verts=np.full((4, 3), np.inf))
    with pytest.raises(ValueError, match=r"field 'obj_contact' must lie in \[0, 1\], got \[0, 1.5\]"):
        _sample(obj_contact=np.array([0.0, 0.5, 1.5, 0.2]))
    for faces in (np.array([[0, 1, 4]]), np.array([[0, -1, 2]])):
        with pytest.raises(ValueError, match=r"sample 's1': obj_faces index outside the 4 object vertices"):
            _sample(obj_faces=faces)
    with pytest.raises(ValueError, match=r"field 'obj_verts' is required"):
        _sample(obj_verts=None)
    with pytest.raises(ValueError, match=r"field 'mask' must have shape \(8, 6\)"):
        _sample(image=np.zeros((8, 6, 3), np.uint8), mask=np.zeros((6, 8), np.uint8))
    with pytest.raises(ValueError, match=r"sample 's1' has no hand"):
        _ = _sample(hand_verts=None, hand_joints=None).input_hand
    # replace() validates too
    with pytest.raises(ValueError, match=r"field 'hand_contact' must lie in \[0, 1\]"):
        s.replace(hand_contact=np.full(778, 2.0))


def test_hand_params_and_camera_validate() -> None:
    p = HandParams(np.zeros(3), np.zeros(15), np.zeros(10), np.zeros(3))
    assert p.pose.dtype == np.float32 and p.ncomps == 15
    assert HandParams(np.zeros(3), np.zeros(45), np.zeros(10), np.zeros(3), ncomps=None).pose.shape == (45,)
    with pytest.raises(ValueError, match=r"HandParams.pose must have shape \(15,\), got \(45,\)"):
        HandParams(np.zeros(3), np.zeros(45), np.zeros(10), np.zeros(3))
    with pytest.raises(ValueError, match=r"HandParams.betas has NaN or infinite values"):
        HandParams(np.zeros(3), np.zeros(15), np.full(10, np.nan), np.zeros(3))
    with pytest.raises(ValueError, match=r"HandParams.transl must have shape \(3,\)"):
        HandParams(np.zeros(3), np.zeros(15), np.zeros(10), np.zeros(2))
    assert Camera(np.eye(3), 640, 480).K.dtype == np.float32
    with pytest.raises(ValueError, match=r"Camera.K must be \(3, 3\), got \(3, 4\)"):
        Camera(np.zeros((3, 4)), 640, 480)


def test_a_second_process_waits_for_the_generation_and_loads_it(world, tmp_path: Path) -> None:
    """Two processes that want the same uncached world (two torchrun ranks) do not race: the second
    waits for the first's lock, then generates the world once (here, after the lock is released)."""
    first = builds_after_the_lock(tmp_path / world["root"].name, tmp_path, "synth_contactpose", "train", world="v1")
    _assert_same_samples([first], [world["train"][0]])


def test_a_second_process_waits_for_the_perturbed_inputs_and_loads_them(world, tmp_path: Path) -> None:
    """The same for the Perturbed protocol's inputs of a cached world (the torchrun race that once
    deleted a folder the other rank was reading): the second process waits, then writes them once."""
    root = tmp_path / world["root"].name
    shutil.copytree(world["root"], root, ignore=shutil.ignore_patterns("perturbed_*", ".perturbed_*"))
    folder = GraspFolder(root).perturbed_folder("test", SMOKE.perturb, 0)
    first = builds_after_the_lock(folder, tmp_path, "synth_perturbed_contactpose", "test", world="v1")
    here = build_dataset("synth_perturbed_contactpose", "test", profile="smoke", root=world["cache"], world="v1")[0]
    _assert_same_samples([first], [here])
    np.testing.assert_array_equal(first.init_hand_verts, here.init_hand_verts)


def test_hand_params_round_trip_a_stored_row() -> None:
    """`HandParams.to_row` is the row the folders store and `from_row` its inverse, for PCA and full poses."""
    from s2contact.data.sample import HandParams

    rng = np.random.default_rng(0)
    for ncomps in (15, None):
        p = HandParams(
            rng.normal(size=3), rng.normal(size=ncomps or 45), rng.normal(size=10), rng.normal(size=3), "mano", ncomps, True, "contactpose"
        )
        row = p.to_row()
        assert row.dtype == np.float32 and row.shape == (3 + (ncomps or 45) + 10 + 3,)
        q = HandParams.from_row(row, "mano", ncomps, True, "contactpose")
        assert (q.model, q.ncomps, q.flat_hand_mean, q.fingertips) == ("mano", ncomps, True, "contactpose")
        np.testing.assert_array_equal(q.to_row(), row)
    with pytest.raises(ValueError, match=r"HandParams.transl must have shape \(3,\)"):
        HandParams.from_row(row[:-1], ncomps=None)
