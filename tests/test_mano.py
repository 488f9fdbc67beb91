"""MANO loading without chumpy (restricted unpickler) and the MANO layer, on a fixture file."""

from __future__ import annotations

import os
import pickle
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh
from _mano_fixture import write_mano_fixture

from s2contact.hand import MANO, MANO_ENV, MANO_TO_OPENPOSE, load_mano_file
from s2contact.hand.mano import FINGERTIP_CONVENTIONS


@pytest.fixture(scope="module")
def mano_file(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, np.ndarray]]:
    path = tmp_path_factory.mktemp("mano") / "MANO_RIGHT.pkl"
    return path, write_mano_fixture(path)


def zeros(B: int, width: int) -> tuple[torch.Tensor, ...]:
    return torch.zeros(B, 3), torch.zeros(B, width), torch.zeros(B, 10), torch.zeros(B, 3)


@pytest.mark.parametrize("protocol", [1, 2])
def test_loads_without_chumpy(tmp_path: Path, protocol: int) -> None:
    path = tmp_path / "MANO_RIGHT.pkl"
    ref = write_mano_fixture(path, protocol=protocol)
    assert "chumpy" not in sys.modules
    data = load_mano_file(path)
    for key in ("v_template", "posedirs", "hands_components", "J_regressor"):
        np.testing.assert_allclose(data[key], ref[key])


def test_rest_pose_and_joints(mano_file) -> None:
    path, ref = mano_file
    m = MANO(path, ncomps=None, flat_hand_mean=True)
    out = m(*zeros(2, 45))
    v = torch.as_tensor(ref["v_template"], dtype=torch.float32)
    torch.testing.assert_close(out.vertices, v.expand(2, -1, -1))
    joints16 = torch.as_tensor(ref["J_regressor"] @ ref["v_template"], dtype=torch.float32)
    mano21 = torch.cat([joints16, v[list(FINGERTIP_CONVENTIONS["manopth"])]])
    torch.testing.assert_close(out.joints[0], mano21[list(MANO_TO_OPENPOSE)])
    # OpenPose order spelled out: wrist; thumb 13-15 + tip 745; index 1-3 + tip 317; little last
    torch.testing.assert_close(out.joints[0, [0, 1, 2, 3]], joints16[[0, 13, 14, 15]])
    torch.testing.assert_close(out.joints[0, [4, 8, 12, 16, 20]], v[[745, 317, 444, 556, 673]])
    torch.testing.assert_close(out.joints[0, [5, 6, 7, 17, 18, 19]], joints16[[1, 2, 3, 7, 8, 9]])


def test_fingertip_conventions(mano_file) -> None:
    """Only the five tip joints differ between conventions; ContactPose's are its own vertices."""
    path, _ = mano_file
    g, pose, betas, t = zeros(1, 45)
    pose.normal_(0, 0.3, generator=torch.Generator().manual_seed(0))
    ours = MANO(path, ncomps=None, flat_hand_mean=True)(g, pose, betas, t)
    cp = MANO(path, ncomps=None, flat_hand_mean=True, fingertips="contactpose")(g, pose, betas, t)
    torch.testing.assert_close(cp.vertices, ours.vertices)
    tips = [4, 8, 12, 16, 20]  # OpenPose: thumb, index, middle, ring, little tips
    others = [j for j in range(21) if j not in tips]
    torch.testing.assert_close(cp.joints[:, others], ours.joints[:, others])
    torch.testing.assert_close(cp.joints[0, tips], cp.vertices[0, [745, 333, 444, 555, 672]])
    assert (cp.joints[0, [8, 16, 20]] - ours.joints[0, [8, 16, 20]]).norm(dim=-1).min() > 0
    with pytest.raises(ValueError, match="unknown fingertip convention 'openpose'; known: manopth, contactpose"):
        MANO(path, fingertips="openpose")


def test_global_rotation_and_translation_are_rigid(mano_file) -> None:
    path, ref = mano_file
    m = MANO(path, ncomps=None, flat_hand_mean=True)
    g, pose, betas, _ = zeros(1, 45)
    g[0] = torch.tensor([0.3, -0.2, 0.5])
    t = torch.tensor([[0.1, 0.2, -0.3]])
    out = m(g, pose, betas, t)
    aa = g[0].numpy().astype(np.float64)
    R = torch.as_tensor(trimesh.transformations.rotation_matrix(np.linalg.norm(aa), aa / np.linalg.norm(aa))[:3, :3], dtype=torch.float32)
    v = torch.as_tensor(ref["v_template"], dtype=torch.float32)
    root = torch.as_tensor(ref["J_regressor"][0] @ ref["v_template"], dtype=torch.float32)
    torch.testing.assert_close(out.vertices[0], (v - root) @ R.T + root + t, atol=1e-6, rtol=0)


def test_pca_pose_space(mano_file) -> None:
    """ncomps PCA coefficients equal the axis-angle pose c @ components[:ncomps] (+ mean)."""
    path, ref = mano_file
    pca, full = MANO(path, ncomps=15), MANO(path, ncomps=None)
    c = torch.randn(2, 15, generator=torch.Generator().manual_seed(0)) * 0.5
    g, _, betas, t = zeros(2, 15)
    articulation = c @ torch.as_tensor(ref["hands_components"][:15], dtype=torch.float32)
    torch.testing.assert_close(pca(g, c, betas, t).vertices, full(g, articulation, betas, t).vertices)
    rest = MANO(path, ncomps=None, flat_hand_mean=True)(*zeros(1, 45)).vertices
    assert not torch.allclose(pca(*zeros(1, 15)).vertices, rest)  # flat_hand_mean=False adds the mean


def test_articulation_moves_only_skinned_vertices_and_is_differentiable(mano_file) -> None:
    path, ref = mano_file
    m = MANO(path, ncomps=None, flat_hand_mean=True)
    g, pose, betas, t = zeros(1, 45)
    pose = pose.clone().requires_grad_(True)
    bend = torch.zeros(1, 45)
    bend[0, 3 * 14 : 3 * 15] = torch.tensor([0.0, 0.0, 0.8])  # joint 15, a fingertip joint (thumb 3)
    out = m(g, pose + bend, betas, t)
    # pose blend shapes shift every vertex by millimetres; skinning moves joint 15's by centimetres
    moved = (out.vertices[0] - torch.as_tensor(ref["v_template"], dtype=torch.float32)).norm(dim=-1) > 0.01
    owners = ref["weights"].argmax(1)
    assert moved.any() and set(owners[moved.numpy()].tolist()) <= {15}
    out.vertices.sum().backward()
    assert pose.grad is not None and torch.isfinite(pose.grad).all() and pose.grad.abs().sum() > 0


def test_closed_faces_are_watertight(mano_file) -> None:
    path, ref = mano_file
    m = MANO(path)
    assert m.faces.shape == (1538, 3) and m.closed_faces.shape == (1552, 3)
    closed = trimesh.Trimesh(ref["v_template"], m.closed_faces.numpy(), process=False)
    assert closed.is_watertight and closed.is_winding_consistent and closed.volume > 0


def test_rejects_code_in_the_pickle(tmp_path: Path) -> None:
    class Evil:
        def __reduce__(self):
            return (os.system, ("echo pwned",))

    path = tmp_path / "MANO_RIGHT.pkl"
    path.write_bytes(pickle.dumps({"v_template": Evil()}, protocol=2))
    with pytest.raises(ValueError, match="not allowed"):
        load_mano_file(path)


def test_missing_and_wrong_files(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, mano_file) -> None:
    monkeypatch.delenv(MANO_ENV, raising=False)
    with pytest.raises(FileNotFoundError, match=f"mano.is.tue.mpg.de.*{MANO_ENV}"):
        load_mano_file()
    monkeypatch.setenv(MANO_ENV, str(tmp_path))
    with pytest.raises(FileNotFoundError, match="no MANO file here"):
        load_mano_file()
    monkeypatch.setenv(MANO_ENV, str(mano_file[0].parent))
    assert load_mano_file()["f"].shape == (1538, 3)
    bad = tmp_path / "bad.pkl"
    data = {k: v for k, v in mano_file[1].items()}
    data["shapedirs"] = data["shapedirs"][:, :, :5]
    bad.write_bytes(pickle.dumps(data, protocol=2))
    with pytest.raises(ValueError, match="'shapedirs' has shape"):
        load_mano_file(bad)
    del data["weights"]
    bad.write_bytes(pickle.dumps(data, protocol=2))
    with pytest.raises(ValueError, match="missing MANO field"):
        load_mano_file(bad)
    with pytest.raises(ValueError, match="MANO expects"):
        MANO(mano_file[0])(*zeros(1, 45))  # ncomps=15 model given 45 values
