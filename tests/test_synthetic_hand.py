"""s2contact.hand.synthetic: the embedded articulated hand (topology, rest pose, rigid motion,
flexion, joint limits, shape parameters, PCA pose space) and its model contract."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh
from scipy.spatial.transform import Rotation

from s2contact.data.grasp import closing_pose
from s2contact.data.grasp.fit_pca import fit
from s2contact.hand import MANO_TO_OPENPOSE, build_hand_model, cap_boundary, list_hand_models
from s2contact.hand.lbs import rodrigues
from s2contact.hand.synthetic import (
    PARTS,
    PCA_FILE,
    SHAPE_DIRECTIONS,
    HandSpec,
    SyntheticHand,
    build_geometry,
    load_pose_pca,
    pose_limits,
    shaped_spec,
    synthetic_hand_data,
)
from s2contact.util.safe_pickle import LoaderError

# OpenPose joint ids
WRIST, INDEX_MCP, MIDDLE_TIP, LITTLE_MCP = 0, 5, 12, 17
TIPS_OPENPOSE = (4, 8, 12, 16, 20)  # thumb, index, middle, ring, little


@pytest.fixture(scope="module")
def flat() -> SyntheticHand:
    """45 axis-angle values, no mean pose: zero pose is the rest pose."""
    return SyntheticHand(ncomps=None, flat_hand_mean=True)


@pytest.fixture(scope="module")
def data() -> dict[str, np.ndarray]:
    return synthetic_hand_data()


def zeros(B: int, width: int) -> tuple[torch.Tensor, ...]:
    return torch.zeros(B, 3), torch.zeros(B, width), torch.zeros(B, 10), torch.zeros(B, 3)


def boundary_edges(faces: np.ndarray) -> list[tuple[int, int]]:
    """Directed edges whose reverse is in no face (edges of exactly one face of an oriented mesh)."""
    directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]).tolist()
    edges = {tuple(e) for e in directed}
    return [tuple(e) for e in directed if (e[1], e[0]) not in edges]


# ------------------------------------------------------------------ topology
def test_counts_cap_and_closed_mesh(flat: SyntheticHand, data) -> None:
    assert flat.v_template.shape == (778, 3) and flat.faces.shape == (1538, 3)
    assert flat.closed_faces.shape == (1552, 3)
    faces = flat.faces.numpy()
    torch.testing.assert_close(flat.closed_faces[:1538], flat.faces, rtol=0, atol=0)
    # the open mesh has one boundary: a single loop of 16 vertices at the wrist
    boundary = boundary_edges(faces)
    loop = {a for a, _ in boundary}
    assert len(boundary) == 16 and loop == {b for _, b in boundary} and len(loop) == 16
    cap = flat.closed_faces[1538:].numpy()
    assert cap.shape == (14, 3) and set(np.unique(cap).tolist()) == loop
    np.testing.assert_array_equal(cap, cap_boundary(faces))
    # wrist loop vertices lie in the plane y = 0 of the wrist joint
    np.testing.assert_allclose(data["v_template"][sorted(loop), 1], 0.0, atol=1e-12)
    closed = trimesh.Trimesh(data["v_template"], flat.closed_faces.numpy(), process=False)
    assert closed.is_watertight and closed.is_winding_consistent and closed.volume > 0
    assert closed.euler_number == 2  # a sphere: no handles
    assert not trimesh.Trimesh(data["v_template"], faces, process=False).is_watertight
    with pytest.raises(ValueError, match="no boundary"):
        cap_boundary(flat.closed_faces.numpy())
    # every vertex is used, parts cover the six names
    assert set(np.unique(faces).tolist()) == set(range(778))
    assert flat.parts.shape == (778,) and set(flat.parts.tolist()) == set(range(len(PARTS)))


@pytest.mark.parametrize("ncomps", [15, None])
def test_output_shapes(ncomps: int | None) -> None:
    hand = SyntheticHand(ncomps=ncomps)
    B, width = 3, ncomps or 45
    g = torch.Generator().manual_seed(0)
    out = hand(
        torch.randn(B, 3, generator=g) * 0.3,
        torch.randn(B, width, generator=g) * 0.3,
        torch.randn(B, 10, generator=g),
        torch.randn(B, 3, generator=g) * 0.1,
    )
    assert out.vertices.shape == (B, 778, 3) and out.joints.shape == (B, 21, 3)
    assert out.vertices.dtype == torch.float32 and torch.isfinite(out.vertices).all()
    assert hand.pose_width == width
    # a posed closed hand is still a closed, outward-oriented surface
    posed = trimesh.Trimesh(out.vertices[0].numpy(), hand.closed_faces.numpy(), process=False)
    assert posed.is_watertight and posed.volume > 0


# ------------------------------------------------------------------ rest pose
def test_zero_pose_is_the_rest_pose(flat: SyntheticHand, data) -> None:
    out = flat(*zeros(2, 45))
    v = torch.as_tensor(data["v_template"], dtype=torch.float32)
    # not bit-exact: the joint frames F (float32) give F·I·Fᵀ = I only up to rounding (~3e-8 m)
    torch.testing.assert_close(out.vertices, v.expand(2, -1, -1), atol=1e-6, rtol=0)
    j16 = torch.as_tensor(data["joint_template"], dtype=torch.float32)
    rest21 = torch.cat([j16, v[list(flat.tips)]])[list(MANO_TO_OPENPOSE)]
    torch.testing.assert_close(out.joints[0], rest21, atol=1e-6, rtol=0)
    torch.testing.assert_close(out.joints[0, list(TIPS_OPENPOSE)], out.vertices[0, list(flat.tips)], atol=0, rtol=0)
    torch.testing.assert_close(out.joints[0, [1, 2, 3]], j16[[13, 14, 15]], atol=1e-6, rtol=0)  # thumb first
    torch.testing.assert_close(out.joints[0, [17, 18, 19]], j16[[7, 8, 9]], atol=1e-6, rtol=0)  # little last
    # the rest joints are the spec's: base, base + l0·d̂, base + (l0 + l1)·d̂; tip = base + Σl·d̂
    for f, tip in zip(HandSpec().fingers, flat.tips[1:]):
        d = np.asarray(f.direction) / np.linalg.norm(f.direction)
        expected = [np.asarray(f.base) + sum(f.lengths[:k]) * d for k in range(3)]
        np.testing.assert_allclose(data["joint_template"][list(f.joints)], expected, atol=1e-12)
        np.testing.assert_allclose(data["v_template"][tip], np.asarray(f.base) + sum(f.lengths) * d, atol=1e-12)
    np.testing.assert_allclose(data["joint_template"][0, 1:], 0.0)  # wrist at y = z = 0


def test_global_rotation_and_translation_are_rigid_about_the_wrist(flat: SyntheticHand) -> None:
    g = torch.Generator().manual_seed(1)
    lim = torch.as_tensor(pose_limits())
    pose = lim[:, 0] + torch.rand(1, 45, generator=g) * (lim[:, 1] - lim[:, 0])
    betas = torch.randn(1, 10, generator=g)
    aa = torch.tensor([[0.3, -0.2, 0.5]])
    t = torch.tensor([[0.1, 0.2, -0.3]])
    local = flat(torch.zeros(1, 3), pose, betas, torch.zeros(1, 3))
    moved = flat(aa, pose, betas, t)
    R = torch.as_tensor(Rotation.from_rotvec(aa[0].double().numpy()).as_matrix(), dtype=torch.float32)
    root = local.joints[0, WRIST]
    torch.testing.assert_close(moved.vertices[0], (local.vertices[0] - root) @ R.T + root + t, atol=1e-6, rtol=0)
    torch.testing.assert_close(moved.joints[0], (local.joints[0] - root) @ R.T + root + t, atol=1e-6, rtol=0)
    torch.testing.assert_close(moved.joints[0, WRIST], root + t[0], atol=1e-7, rtol=0)


def test_rodrigues_matches_scipy_and_is_smooth_at_zero() -> None:
    aa = torch.randn(64, 3, generator=torch.Generator().manual_seed(2), dtype=torch.float64) * 1.5
    aa[0] = 1e-9
    np.testing.assert_allclose(rodrigues(aa).numpy(), Rotation.from_rotvec(aa.numpy()).as_matrix(), atol=1e-12)
    jac = torch.autograd.functional.jacobian(rodrigues, torch.zeros(3, dtype=torch.float64))  # (3, 3, 3)
    generators = torch.tensor(
        [[[0, 0, 0], [0, 0, -1], [0, 1, 0]], [[0, 0, 1], [0, 0, 0], [-1, 0, 0]], [[0, -1, 0], [1, 0, 0], [0, 0, 0]]],
        dtype=torch.float64,
    )
    torch.testing.assert_close(jac.permute(2, 0, 1), generators)  # dR/dω at 0 = the so(3) generators


def test_gradients_reach_every_input() -> None:
    hand = SyntheticHand(ncomps=15)
    g = torch.Generator().manual_seed(3)
    inputs = [torch.randn(2, w, generator=g).mul(s).requires_grad_(True) for w, s in ((3, 0.3), (15, 0.5), (10, 1.0), (3, 0.1))]
    out = hand(*inputs)
    weight = torch.randn(out.vertices.shape, generator=g)
    ((out.vertices * weight).sum() + out.joints.square().sum()).backward()
    for name, x in zip(("global_orient", "pose", "betas", "transl"), inputs):
        assert x.grad is not None and torch.isfinite(x.grad).all(), name
        assert (x.grad.abs().sum(1) > 0).all(), name  # every sample of the batch gets a gradient


# ------------------------------------------------------------------ articulation
# (pose index of the digit's base-joint flexion, part id); pose index = 3 · (MANO joint − 1)
DIGITS = {"index": (0, 2), "middle": (9, 3), "little": (18, 5), "ring": (27, 4), "thumb": (36, 1)}


@pytest.mark.parametrize("digit", sorted(DIGITS))
def test_positive_flexion_curls_towards_the_palm_and_moves_only_that_digit(flat: SyntheticHand, digit: str) -> None:
    index, part = DIGITS[digit]
    pose = torch.zeros(2, 45)
    pose[1, index] = 0.5
    out = flat(torch.zeros(2, 3), pose, torch.zeros(2, 10), torch.zeros(2, 3))
    tip = flat.tips[part - 1]  # tips: thumb, index, middle, ring, little = parts 1..5
    move = out.vertices[1, tip] - out.vertices[0, tip]
    assert move[2] > 0.02  # +Z: the volar (palm) side, by centimetres for 0.5 rad
    if digit != "thumb":  # fingers curl in their own plane: mostly along Z, towards the wrist in Y
        assert move[2] > 3 * move[:2].abs().max() and move[1] < 0
    else:  # the thumb's pad faces across the palm: it moves ulnar (−X) and volar
        assert move[0] < -0.02
    parts = flat.parts
    others = (parts != part) & (parts != 0)
    torch.testing.assert_close(out.vertices[1, others], out.vertices[0, others], atol=1e-7, rtol=0)
    assert (out.vertices[1, parts == part] - out.vertices[0, parts == part]).norm(dim=-1).max() > 0.02
    # the opposite sign curls dorsally
    pose[1, index] = -0.3
    back = flat(torch.zeros(2, 3), pose, torch.zeros(2, 10), torch.zeros(2, 3))
    assert back.vertices[1, tip, 2] < back.vertices[0, tip, 2]


def test_pose_limits() -> None:
    lim = pose_limits()
    assert lim.shape == (45, 2) and (lim[:, 0] < lim[:, 1]).all()
    flexion = lim[0::3]
    assert (flexion[:, 1] >= 1.0).all() and (flexion[:, 1] > -flexion[:, 0]).all()  # curls mostly volar
    assert (lim[0::3][:12:3, 0] < 0).all()  # finger MCPs hyperextend a little; PIP/DIP do not
    assert (lim[3:36:9, 0] == 0).all() and (lim[6:36:9, 0] == 0).all()


def test_closing_pose_stays_within_the_limits() -> None:
    lim = torch.as_tensor(pose_limits())
    g = torch.Generator().manual_seed(4)
    N = 512
    curl = torch.rand(N, 5, generator=g)
    style = (torch.rand(N, generator=g) * 2 - 1, torch.rand(N, generator=g), torch.rand(N, generator=g))
    extremes = torch.tensor(list(itertools.product((0.0, 1.0), (-1.0, 1.0), (0.0, 1.0), (0.0, 1.0))))  # curl, spread, ratio, opp
    curls = torch.cat([curl, extremes[:, :1].expand(-1, 5)])
    spread, ratio, opp = (torch.cat([s, extremes[:, k]]) for k, s in zip((1, 2, 3), style))
    pose = closing_pose(curls, spread, ratio, opp)
    assert pose.shape == (N + len(extremes), 45)
    assert (pose >= lim[:, 0]).all() and (pose <= lim[:, 1]).all()
    # open hand: fingers straight, the thumb's CMC preflexed 0.25; closed hand: index MCP 1.45 rad
    open_ = closing_pose(torch.zeros(1, 5), torch.zeros(1), torch.zeros(1), torch.zeros(1))[0]
    assert open_[:36].abs().max() == 0 and open_[36] == pytest.approx(0.25)
    shut = closing_pose(torch.ones(1, 5), torch.zeros(1), torch.ones(1), torch.zeros(1))[0]
    assert shut[0] == pytest.approx(1.45) and shut[3] == pytest.approx(1.8) and shut[6] == pytest.approx(1.1)
    # inputs beyond the documented range are clamped onto the limits
    wild = closing_pose(torch.full((1, 5), 3.0), torch.full((1,), -4.0), torch.full((1,), 2.0), torch.full((1,), 5.0))[0]
    assert (wild >= lim[:, 0]).all() and (wild <= lim[:, 1]).all()
    assert wild[0] == lim[0, 1] and wild[3] == lim[3, 1]


# ------------------------------------------------------------------ shape
def _rest(hand: SyntheticHand, betas: torch.Tensor, pose: torch.Tensor | None = None):
    B = betas.shape[0]
    pose = torch.zeros(B, 45) if pose is None else pose.expand(B, -1)
    return hand(torch.zeros(B, 3), pose, betas, torch.zeros(B, 3))


def test_every_beta_changes_the_hand(flat: SyntheticHand) -> None:
    assert len(SHAPE_DIRECTIONS) == 10
    out = _rest(flat, torch.cat([torch.zeros(1, 10), torch.eye(10)]))
    shift = (out.vertices[1:] - out.vertices[:1]).norm(dim=-1).amax(1)
    assert (shift > 2e-4).all(), shift  # the smallest (fingertip taper) moves vertices by ~0.5 mm


def test_overall_size_and_palm_width(flat: SyntheticHand) -> None:
    betas = torch.zeros(5, 10)
    betas[1, 0], betas[2, 0], betas[3, 1], betas[4, 2] = 1.0, -1.0, 1.0, 1.0
    J = _rest(flat, betas).joints.double()
    length = (J[:, MIDDLE_TIP] - J[:, WRIST]).norm(dim=-1)
    width = (J[:, INDEX_MCP] - J[:, LITTLE_MCP]).norm(dim=-1)
    assert 0.17 < length[0] < 0.21  # an adult hand, wrist joint to middle fingertip
    # beta 0 multiplies every length by 1 + 0.06 β; the geometry is homogeneous in the lengths, so
    # the (central-difference) shape direction is exact and only float32 rounding (~1e-7) remains
    assert length[1] / length[0] == pytest.approx(1.06, abs=1e-5)
    assert length[2] / length[0] == pytest.approx(0.94, abs=1e-5)
    assert width[1] / width[0] == pytest.approx(1.06, abs=1e-5)
    # palm width (beta 1, a 5 % step of the bases' x): knuckle width grows ~5 %, length < 0.1 %
    dw, dl = width[3] / width[0] - 1, length[3] / length[0] - 1
    assert 0.04 < dw < 0.06 and abs(dl) < 1e-3 and dw > 10 * abs(dl)
    # finger length (beta 2) is the other way round
    assert length[4] / length[0] - 1 > 0.02 and abs(width[4] / width[0] - 1) < 1e-5


def test_betas_are_linear_even_when_posed(flat: SyntheticHand) -> None:
    g = torch.Generator().manual_seed(5)
    beta = torch.randn(1, 10, generator=g)
    pose = closing_pose(torch.rand(1, 5, generator=g), torch.zeros(1), torch.full((1,), 0.5), torch.full((1,), 0.5))
    for p in (None, pose):  # LBS is affine in the joints, which are linear in betas: still exact posed
        v = _rest(flat, torch.cat([torch.zeros(1, 10), beta, 2 * beta]), p).vertices
        torch.testing.assert_close(v[2] - v[0], 2 * (v[1] - v[0]), atol=2e-6, rtol=0)
    # the linear model follows the (slightly non-linear) shaped geometry at beta = +1: its shape
    # directions are central differences of `shaped_spec` (measured worst case 1.7e-5 m, beta 5)
    v = _rest(flat, torch.eye(10)).vertices.double().numpy()
    for k in range(10):
        assert np.abs(v[k] - build_geometry(shaped_spec(np.eye(10)[k]))[0]).max() < 5e-5, k


# ------------------------------------------------------------------ PCA pose space
def test_pca_file_and_full_basis_round_trip(data) -> None:
    components, mean = load_pose_pca()
    assert components.shape == (45, 45) and mean.shape == (45,)
    np.testing.assert_allclose(components @ components.T, np.eye(45), atol=1e-5)
    with np.load(PCA_FILE) as z:
        explained = z["explained"]
    assert explained.sum() == pytest.approx(1.0, abs=1e-5) and (np.diff(explained) <= 1e-7).all()
    full, pca45 = SyntheticHand(ncomps=None, flat_hand_mean=False), SyntheticHand(ncomps=45)
    torch.testing.assert_close(full.pose_mean, torch.as_tensor(mean))  # the mean is added in both
    g = torch.Generator().manual_seed(6)
    lim = torch.as_tensor(pose_limits())
    articulation = lim[:, 0] + torch.rand(4, 45, generator=g) * (lim[:, 1] - lim[:, 0])
    coeffs = (articulation - full.pose_mean) @ pca45.components.T  # projection onto all 45 components
    torch.testing.assert_close(pca45.articulation(coeffs), articulation, atol=1e-5, rtol=0)
    args = torch.zeros(4, 3), torch.zeros(4, 10), torch.zeros(4, 3)
    a = full(args[0], articulation - full.pose_mean, args[1], args[2]).vertices
    b = pca45(args[0], coeffs, args[1], args[2]).vertices
    torch.testing.assert_close(a, b, atol=1e-6, rtol=0)


def test_fifteen_components_reconstruct_the_grasp_family(flat: SyntheticHand) -> None:
    """closing_pose is affine in (c_i, ratio·c_i, spread, spread·c_i, c_0, opposition): a 15-d
    family that never reaches the clamp for inputs in range, so the 15-component PCA fitted on it
    reconstructs it to float precision (measured: max vertex error 6e-8 m)."""
    with np.load(PCA_FILE) as z:
        assert z["explained"][:15].sum() > 0.99999 and int(z["count"]) > 100
    pca15 = SyntheticHand(ncomps=15)
    g = torch.Generator().manual_seed(7)
    N = 128
    pose = closing_pose(
        torch.rand(N, 5, generator=g), torch.rand(N, generator=g) * 2 - 1, torch.rand(N, generator=g), torch.rand(N, generator=g)
    )
    coeffs = (pose - pca15.pose_mean) @ pca15.components.T
    zeros_ = torch.zeros(N, 3), torch.zeros(N, 10), torch.zeros(N, 3)
    ref = flat(zeros_[0], pose, zeros_[1], zeros_[2]).vertices
    err = (pca15(zeros_[0], coeffs, zeros_[1], zeros_[2]).vertices - ref).norm(dim=-1)
    assert err.max() < 1e-5  # 10 µm (far below the 1 mm a grasp label cares about)
    # a pose outside the family (uniform within the limits) is not representable: millimetres off
    lim = torch.as_tensor(pose_limits())
    wild = lim[:, 0] + torch.rand(N, 45, generator=g) * (lim[:, 1] - lim[:, 0])
    coeffs = (wild - pca15.pose_mean) @ pca15.components.T
    err = (pca15(zeros_[0], coeffs, zeros_[1], zeros_[2]).vertices - flat(zeros_[0], wild, zeros_[1], zeros_[2]).vertices).norm(dim=-1)
    assert err.mean() > 1e-3


def test_fit_recovers_a_known_subspace() -> None:
    rng = np.random.default_rng(8)
    Q, _ = np.linalg.qr(rng.standard_normal((45, 2)))
    u, v = Q.T
    mean = rng.standard_normal(45) * 0.1
    # zero-mean, uncorrelated coefficients: the variance ratio is known exactly
    a = np.array([0.5, -0.5, 0.0, 0.0, 0.0, 0.0])
    b = np.array([0.0, 0.0, 0.2, -0.2, 0.0, 0.0])
    poses = mean + a[:, None] * u + b[:, None] * v
    out = fit(poses)
    assert out["components"].shape == (45, 45) and out["mean"].shape == (45,) and out["explained"].shape == (45,)
    np.testing.assert_allclose(out["mean"], mean, atol=1e-7)
    np.testing.assert_allclose(out["components"] @ out["components"].T, np.eye(45), atol=1e-5)
    top = out["components"][:2].astype(np.float64)
    assert abs(top[0] @ u) == pytest.approx(1.0, abs=1e-5) and abs(top[1] @ v) == pytest.approx(1.0, abs=1e-5)
    np.testing.assert_allclose(np.linalg.norm(top @ Q, axis=0), 1.0, atol=1e-5)  # the first two span {u, v}
    np.testing.assert_allclose(out["explained"][:2], [0.25 / 0.29, 0.04 / 0.29], atol=1e-6)
    assert out["explained"][:2].sum() == pytest.approx(1.0, abs=1e-6) and out["explained"][2:].max() < 1e-10


def test_a_pose_pca_without_variance_is_neither_fitted_nor_read(tmp_path: Path) -> None:
    for poses, message in ((np.zeros((0, 45)), "at least 2 grasp poses, got 0"), (np.ones((3, 45)), "all the same")):
        with pytest.raises(ValueError, match=message):
            fit(poses)
    nan = tmp_path / "pca.npz"
    np.savez(nan, components=np.full((45, 45), np.nan, np.float32), mean=np.zeros(45, np.float32))
    with pytest.raises(LoaderError, match=r"pca\.npz: the pose PCA must be finite"):
        load_pose_pca(nan)
    nan.write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(LoaderError, match=r"pca\.npz: not a readable pose PCA"):
        load_pose_pca(nan)


# ------------------------------------------------------------------ contract
def test_build_hand_model_and_errors() -> None:
    assert list_hand_models() == ["synthetic", "mano"]
    hand = build_hand_model("synthetic")
    assert isinstance(hand, SyntheticHand) and hand.ncomps == 15 and hand.pose_width == 15
    assert build_hand_model("synthetic", ncomps=None, flat_hand_mean=True).pose_mean.abs().max() == 0
    with pytest.raises(KeyError, match="unknown hand model 'manoo'; available: synthetic, mano"):
        build_hand_model("manoo")
    with pytest.raises(ValueError, match="ncomps must be between 1 and 45"):
        SyntheticHand(ncomps=46)
    with pytest.raises(
        ValueError, match=r"expects global_orient \(B, 3\), pose \(B, 15\), betas \(B, 10\), transl \(B, 3\); got .*\(1, 45\)"
    ):
        hand(*zeros(1, 45))
    g, p, b, t = zeros(2, 15)
    with pytest.raises(ValueError, match=r"betas \(B, 10\).*\(2, 9\)"):
        hand(g, p, b[:, :9], t)
    with pytest.raises(ValueError, match=r"transl \(B, 3\).*\(1, 3\)$"):
        hand(g, p, b, t[:1])
