"""Small copies of ContactPose, ContactOpt's Perturbed ContactPose pickle, HO-3D v2 and DexYCB in
their own file layouts, with the values the tests expect back. Hands come from the MANO fixture."""

from __future__ import annotations

import json
import pickle
import sys
import types
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import torch
import trimesh
import yaml
from scipy.spatial.transform import Rotation

from s2contact.hand import MANO


# ------------------------------------------------------------------ shared pieces
def random_pose(rng: np.random.Generator, scale: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """(quaternion (w, x, y, z), translation) of a random rigid motion."""
    xyzw = Rotation.random(random_state=int(rng.integers(1 << 30))).as_quat()
    return np.roll(xyzw, 1), rng.normal(0, scale, 3)


def matrix(q_wxyz: np.ndarray, t: np.ndarray) -> np.ndarray:
    """4x4 from (w, x, y, z) and t, through SciPy (independent of the loaders' quaternion code)."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(np.roll(q_wxyz, -1)).as_matrix()
    T[:3, 3] = t
    return T


def mano_hand(mano_path: Path, ncomps: int | None, flat: bool, orient, pose, betas, transl) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and joints of the fixture MANO for one parameter set (float64 arrays)."""
    layer = MANO(mano_path, ncomps=ncomps, flat_hand_mean=flat)
    args = [torch.as_tensor(np.asarray(a, dtype=np.float32))[None] for a in (orient, pose, betas, transl)]
    with torch.no_grad():
        out = layer(*args)
    return out.vertices[0].double().numpy(), out.joints[0].double().numpy()


def apply(T: np.ndarray, X: np.ndarray) -> np.ndarray:
    return X @ T[:3, :3].T + T[:3, 3]


def write_obj_model(path: Path, extents: tuple[float, float, float]) -> trimesh.Trimesh:
    """A YCB-style textured_simple.obj: a box with a material library and texture coordinates."""
    mesh = trimesh.creation.box(extents=extents)
    lines = ["mtllib textured_simple.obj.mtl"] + [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in mesh.vertices]
    lines += [f"vt {u:.4f} {u:.4f}" for u in np.linspace(0, 1, 3 * len(mesh.faces))] + ["usemtl material_0"]
    lines += [" ".join(["f"] + [f"{a + 1}/{3 * i + j + 1}" for j, a in enumerate(face)]) for i, face in enumerate(mesh.faces)]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    return mesh


# ------------------------------------------------------------------ ContactPose
# (participant, intent, object, valid hands [0 left, 1 right])
CONTACTPOSE_GRASPS = [
    (1, "use", "mug", [1]),
    (1, "use", "banana", [1]),
    (1, "handoff", "mug", [1]),
    (1, "handoff", "banana", [1]),
    (2, "use", "mug", [1]),
    (2, "handoff", "mug", [0]),  # left hand only: filtered
    (3, "use", "mug", [1]),
    (3, "handoff", "mug", [1]),
    (3, "handoff", "banana", [0, 1]),  # two hands: filtered
]
CONTACTPOSE_TRAIN = ["full1_handoff/banana", "full1_handoff/mug", "full1_use/banana", "full1_use/mug", "full2_use/mug"]
CONTACTPOSE_TEST = ["full3_handoff/mug", "full3_use/mug"]


def _pose_dict(q: np.ndarray, t: np.ndarray) -> dict:
    return {"rotation": q.tolist(), "translation": t.tolist()}


def write_contactpose(root: Path) -> dict[str, dict]:
    """Grasp folders with a coloured .ply, annotations.json and mano_fits_15.json; returns per kept
    grasp id its red channel, MANO fit (pose, betas) and mTc."""
    rng = np.random.default_rng(0)
    truth = {}
    for p, intent, obj, valid in CONTACTPOSE_GRASPS:
        folder = root / f"full{p}_{intent}" / obj
        folder.mkdir(parents=True)
        mesh = trimesh.creation.icosphere(subdivisions=2, radius=0.04 if obj == "mug" else 0.03)
        red = np.zeros(len(mesh.vertices), np.uint8)
        red[len(red) // 3 :] = rng.integers(20, 230, len(red) - len(red) // 3)
        colours = np.stack([red, np.full_like(red, 7), np.full_like(red, 9), np.full_like(red, 255)], 1)
        mesh.visual = trimesh.visual.ColorVisuals(mesh, vertex_colors=colours)
        mesh.export(folder / f"{obj}.ply")
        identity = _pose_dict(np.array([1.0, 0, 0, 0]), np.zeros(3))
        hands = [{"valid": k in valid, "moving": False, "joints": np.zeros((21, 3)).tolist()} for k in range(2)]
        annotations = {
            "frames": [{"object_pose_optimized": True, "oTw": identity, "hTo": [identity, identity]}],
            "cameras": {
                "kinect2_left": {
                    "valid": True,
                    "K": {"fx": 600, "fy": 600, "cx": 480, "cy": 270, "width": 960, "height": 540},
                    "wTc": identity,
                }
            },
            "hands": hands,
        }
        (folder / "annotations.json").write_text(json.dumps(annotations))
        fits = []
        for k in range(2):
            q, t = random_pose(rng)
            fits.append(
                {
                    "valid": k in valid,
                    "pose": rng.normal(0, 0.3, 18).tolist(),
                    "betas": rng.normal(0, 0.5, 10).tolist(),
                    "mTc": _pose_dict(q, t),
                }
            )
        (folder / "mano_fits_15.json").write_text(json.dumps(fits))
        if valid == [1]:
            truth[f"full{p}_{intent}/{obj}"] = {"red": red, "fit": fits[1], "folder": folder}
    return truth


# ------------------------------------------------------------------ Perturbed ContactPose (ContactOpt's pickle)
def _fake_contactopt() -> type:
    package, module = types.ModuleType("contactopt"), types.ModuleType("contactopt.hand_object")
    HandObject = type("HandObject", (), {"__module__": "contactopt.hand_object"})
    module.HandObject, package.hand_object = HandObject, module
    sys.modules.update({"contactopt": package, "contactopt.hand_object": module})
    return HandObject


def write_perturbed_contactpose(
    path: Path,
    mano_path: Path,
    vertex_counts: tuple[int, ...] = (19708, 200),
    per_grasp: int = 2,
    edit: Callable[[dict], None] | None = None,
) -> list[dict]:
    """A pickle laid out as ContactOpt's create_dataset_contactpose.py writes it (one list of dicts,
    ho_gt shared among a grasp's perturbations); returns per entry the expected hands. `edit` may
    change the first ground-truth HandObject's state before pickling (to break it)."""
    rng = np.random.default_rng(1)
    HandObject = _fake_contactopt()
    try:
        entries, truth = [], []
        for g, count in enumerate(vertex_counts):
            sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.04)
            extra = rng.normal(0, 0.01, (count - len(sphere.vertices), 3))  # unreferenced, to reach the count
            gt = HandObject()
            pose, beta = rng.normal(0, 0.3, 18), rng.normal(0, 0.5, 10)
            q, t = random_pose(rng)
            mTc = matrix(q, t)
            verts, joints = mano_hand(mano_path, 15, False, pose[:3], pose[3:], beta, np.zeros(3))
            gt.__dict__.update(
                is_left=False,
                hand_beta=beta,
                hand_pose=pose,
                hand_mTc=mTc,
                path=None,
                obj_normals=None,
                hand_verts=apply(mTc, verts).astype(np.float32),
                hand_joints=apply(mTc, joints).astype(np.float32),
                hand_contact=rng.uniform(0, 1, (778, 1)),
                obj_verts=np.concatenate([sphere.vertices, extra]).astype(np.float32),
                obj_faces=np.array(sphere.faces, dtype=np.int32),
                obj_contact=rng.uniform(0, 1, (count, 1)).astype(np.float32),
            )
            for _ in range(per_grasp):
                aug = HandObject()
                aug_pose = pose + np.concatenate([rng.normal(0, 0.1, 3), rng.normal(0, 0.5, 15)])
                aug_mTc = mTc.copy()
                aug_mTc[:3, 3] += rng.normal(0, 0.05, 3)
                a_verts, a_joints = mano_hand(mano_path, 15, False, aug_pose[:3], aug_pose[3:], beta, np.zeros(3))
                aug.__dict__.update(
                    gt.__dict__,
                    hand_pose=aug_pose,
                    hand_mTc=aug_mTc,
                    hand_verts=apply(aug_mTc, a_verts).astype(np.float32),
                    hand_joints=apply(aug_mTc, a_joints).astype(np.float32),
                    obj_normals=rng.normal(size=(count, 3)).astype(np.float32),
                )
                entries.append(
                    {
                        "ho_gt": gt,
                        "ho_aug": aug,
                        "obj_sampled_idx": rng.integers(0, count, 2048),
                        "hand_feats_aug": np.zeros((778, 25)),
                        "obj_feats_aug": np.zeros((2048, 25)),
                    }
                )
                truth.append({"grasp": g, "gt": dict(gt.__dict__), "aug": dict(aug.__dict__)})
        if edit is not None:
            edit(entries[0]["ho_gt"].__dict__)
        path.write_bytes(pickle.dumps(entries, protocol=4))
    finally:
        del sys.modules["contactopt"], sys.modules["contactopt.hand_object"]
    return truth


# ------------------------------------------------------------------ HO-3D v2
HO3D_SIZE = (48, 64)  # RGB height, width; the seg masks are half of it
HO3D_DEPTH_SCALE = 0.00012498664727900177


def encode_ho3d_depth(metres: np.ndarray) -> np.ndarray:
    """Metres -> HO-3D's BGR png channels (R = low byte, G = high byte)."""
    q = np.round(metres / HO3D_DEPTH_SCALE).astype(np.int64)
    return np.stack([np.zeros_like(q), q // 256, q % 256], -1).astype(np.uint8)


def write_ho3d(root: Path) -> dict[str, dict]:
    """1 training sequence x 2 frames, 1 evaluation sequence x 1 frame, one YCB model."""
    rng = np.random.default_rng(2)
    h, w = HO3D_SIZE
    write_obj_model(root / "models" / "006_mustard_bottle" / "textured_simple.obj", (0.06, 0.09, 0.19))
    cam = np.array([[60.0, 0, 32], [0, 60.0, 24], [0, 0, 1]])
    truth = {}
    for split, seq, ids in (("train", "MC1", ("0000", "0001")), ("evaluation", "SM1", ("0000",))):
        (root / f"{split}.txt").write_text("".join(f"{seq}/{i}\n" for i in ids))
        folder = root / split / seq
        for sub in ("rgb", "depth", "meta") + (("seg",) if split == "train" else ()):
            (folder / sub).mkdir(parents=True)
        for fid in ids:
            depth = rng.uniform(0.3, 1.5, (h, w))
            cv2.imwrite(str(folder / "rgb" / f"{fid}.png"), rng.integers(0, 255, (h, w, 3), dtype=np.uint8))
            cv2.imwrite(str(folder / "depth" / f"{fid}.png"), encode_ho3d_depth(depth))
            meta = {
                "objName": "006_mustard_bottle",
                "camMat": cam.astype(np.float32),
                "objRot": rng.normal(0, 1, (3, 1)).astype(np.float32),
                "objTrans": np.array([0.02, -0.01, -0.5], np.float32),
                "objCorners3DRest": np.zeros((8, 3), np.float32),
            }
            if split == "train":
                seg = np.zeros((h // 2, w // 2, 3), np.uint8)
                seg[: h // 4, : w // 4] = (0, 0, 255)  # red hand (BGR)
                seg[h // 4 :, w // 4 :] = (255, 0, 0)  # blue object
                cv2.imwrite(str(folder / "seg" / f"{fid}.jpg"), seg)
                meta |= {
                    "handPose": rng.normal(0, 0.3, 48).astype(np.float32),
                    "handTrans": np.array([0.0, 0.02, -0.45], np.float32),
                    "handBeta": rng.normal(0, 0.5, 10).astype(np.float32),
                    "handJoints3D": np.zeros((21, 3), np.float32),
                }
            else:
                meta |= {
                    "handJoints3D": np.array([0.01, 0.02, -0.4], np.float32),
                    "handBoundingBox": np.array([10.0, 5.0, 40.0, 30.0], np.float32),
                }
            (folder / "meta" / f"{fid}.pkl").write_bytes(pickle.dumps(meta, protocol=2))
            truth[f"{split}/{seq}/{fid}"] = {"meta": meta, "depth": depth, "meta_path": folder / "meta" / f"{fid}.pkl"}
    return truth


# ------------------------------------------------------------------ DexYCB
DEXYCB_SUBJECT, DEXYCB_SERIAL = "20200709-subject-01", "836212060125"  # the released name
DEXYCB_SIZE = (48, 64)


def write_dexycb(root: Path) -> dict[str, object]:
    """1 subject: a right-hand sequence (1 camera, 3 frames, frame 1 without a hand) and a
    left-hand sequence (skipped); calibration and two YCB models."""
    rng = np.random.default_rng(3)
    h, w = DEXYCB_SIZE
    for name, extents in (("003_cracker_box", (0.16, 0.06, 0.21)), ("006_mustard_bottle", (0.06, 0.09, 0.19))):
        write_obj_model(root / "models" / name / "textured_simple.obj", extents)
    intr = root / "calibration" / "intrinsics" / f"{DEXYCB_SERIAL}_640x480.yml"
    intr.parent.mkdir(parents=True)
    intr.write_text(
        yaml.safe_dump(
            {"color": {"fx": 61.0, "fy": 62.0, "ppx": 31.0, "ppy": 23.0}, "depth": {"fx": 1.0, "fy": 1.0, "ppx": 0.0, "ppy": 0.0}}
        )
    )
    betas = rng.normal(0, 0.5, 10)
    (root / "calibration" / "mano_20200709-subject-01").mkdir(parents=True)
    (root / "calibration" / "mano_20200709-subject-01" / "mano.yml").write_text(yaml.safe_dump({"betas": betas.tolist()}))
    frames = {}
    for seq, side in (("20200709_141754", "right"), ("20200709_141841", "left")):
        folder = root / DEXYCB_SUBJECT / seq
        folder.mkdir(parents=True)
        meta = {
            "serials": [DEXYCB_SERIAL],
            "num_frames": 3,
            "ycb_ids": [2, 5],
            "ycb_grasp_ind": 1,
            "mano_sides": [side],
            "mano_calib": ["20200709-subject-01"],
            "extrinsics": "20200702_151821",
        }
        (folder / "meta.yml").write_text(yaml.safe_dump(meta))
        if side == "left":
            continue
        camera = folder / DEXYCB_SERIAL
        camera.mkdir()
        for f in range(3):
            q, t = random_pose(rng)
            pose_y = np.stack([matrix(q, t + [0, 0, 0.7])[:3], matrix(*random_pose(rng))[:3]]).astype(np.float32)
            pose_m = np.concatenate([rng.normal(0, 0.3, 48), [0.0, 0.05, 0.6]])[None].astype(np.float32)
            joint_3d = rng.normal(0, 0.05, (1, 21, 3)).astype(np.float32)
            if f == 1:
                pose_m[:] = 0
                joint_3d[:] = -1
            seg = np.zeros((h, w), np.uint8)
            seg[:10, :10], seg[20:30, 20:30], seg[40:, 50:] = 255, 5, 2
            np.savez_compressed(
                camera / f"labels_{f:06d}.npz",
                seg=seg,
                pose_y=pose_y,
                pose_m=pose_m,
                joint_3d=joint_3d,
                joint_2d=np.zeros((1, 21, 2), np.float32),
            )
            depth_mm = rng.integers(300, 2000, (h, w)).astype(np.uint16)
            cv2.imwrite(str(camera / f"aligned_depth_to_color_{f:06d}.png"), depth_mm)
            cv2.imwrite(str(camera / f"color_{f:06d}.jpg"), rng.integers(0, 255, (h, w, 3), dtype=np.uint8))
            frames[f] = {"pose_y": pose_y, "pose_m": pose_m, "depth_mm": depth_mm, "seg": seg, "label_path": camera / f"labels_{f:06d}.npz"}
    return {"betas": betas, "frames": frames}
