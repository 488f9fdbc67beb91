"""DiffContact pose refinement (`s2contact.refine.diffcontact`): the loss terms, restarts, batching, recovery of
a known perturbation on smoke samples, target decoding and input errors."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import torch
import trimesh
from _helpers import lbs_reference, nearest_reference, reference_loss

from s2contact.data import build_dataset, vertex_normals
from s2contact.data.batch import ContactBatch, make_batch
from s2contact.geometry.contact import capsule_contact, class_to_contact
from s2contact.geometry.nearest import NearestSearch
from s2contact.hand import build_hand_model
from s2contact.hand.lbs import SkinnedHand, rodrigues
from s2contact.refine import kernels as refine_kernels
from s2contact.refine.diffcontact import (
    IMAGE_REFINE,
    REFINE_CONFIGS,
    RefineConfig,
    contact_cost,
    refine,
    refine_loss,
    restart_noise,
    target_from_logits,
)

PARAMS = ("global_orient", "pose", "betas", "transl")


@pytest.fixture(scope="module")
def hand() -> SkinnedHand:
    return build_hand_model("synthetic", ncomps=15)


@pytest.fixture(scope="module")
def smoke(tmp_path_factory: pytest.TempPathFactory) -> ContactBatch:
    """The 2 smoke test samples with 2048 object points each; targets are the true contact."""
    ds = build_dataset("synth_perturbed_contactpose", "test", profile="smoke", world="v1", root=tmp_path_factory.mktemp("cache"))
    return make_batch([ds[i] for i in range(len(ds))], generator=torch.Generator().manual_seed(0))


def _params(batch: ContactBatch, which: str = "init_hand_params") -> list[torch.Tensor]:
    return [torch.stack([torch.as_tensor(np.array(getattr(getattr(s, which), k))) for s in batch.samples]) for k in PARAMS]


def _scene(batch: ContactBatch) -> list[torch.Tensor]:
    return [batch.obj_points, batch.obj_normals, batch.hand_contact, batch.obj_contact]


def test_configs() -> None:
    assert REFINE_CONFIGS["contactpose"] == RefineConfig()
    image = IMAGE_REFINE
    assert (image.hand_weight, image.penetration_weight, image.restart_transl, image.restarts) == (2.5, 320.0, 0.02, 1)
    assert image.refine_object and not image.perturb_first  # one restart: start from the estimate itself
    with pytest.raises(ValueError, match="restarts >= 1"):
        RefineConfig(restarts=0)


# ------------------------------------------------------------------ loss terms
def test_contact_cost_is_asymmetric() -> None:
    target, current = torch.tensor([[1.0, 0.0, 0.4]]), torch.tensor([[0.0, 1.0, 0.4]])
    assert contact_cost(target, current).item() == pytest.approx((3.0 + 1.0 + 0.0) / 3)  # missing 3x, extra 1x
    assert contact_cost(target, current, asym=4.0).item() == pytest.approx((5.0 + 1.0 + 0.0) / 3)  # the `fine` preset: 5x


def test_loss_terms(hand: SkinnedHand) -> None:
    """Against a 4 cm sphere: no penetration (and no contact) far away, the exact depth for one
    vertex moved to the centre, and zero contact loss when the target is the current contact."""
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.04)
    ball = torch.as_tensor(sphere.vertices, dtype=torch.float32)[None]
    nrm = torch.as_tensor(np.array(sphere.vertex_normals), dtype=torch.float32)[None]
    with torch.no_grad():
        verts = hand(torch.zeros(1, 3), torch.zeros(1, 15), torch.zeros(1, 10), torch.zeros(1, 3)).vertices
    cfg = RefineConfig()
    zero_h, zero_o = torch.zeros(1, 778), torch.zeros(1, ball.shape[1])
    far = ball + torch.tensor([1.0, 0.0, 0.0])
    contact, pen = refine_loss(verts, hand.closed_faces, far, nrm, zero_h, zero_o, cfg)
    assert pen.item() == 0.0 and 0 < contact.item() < 0.01  # capsule contact ~ radius / distance, never exactly 0
    inside = verts.clone()
    inside[0, 100] = far[0].mean(0)  # the centre: depth = radius along the nearest point's normal
    _, pen = refine_loss(inside, hand.closed_faces, far, nrm, zero_h, zero_o, cfg)
    assert pen.item() == pytest.approx(cfg.penetration_weight * (0.04 - cfg.penetration_margin) / 778, rel=1e-3)

    tip = hand.tips[1]  # the sphere touching the index fingertip from outside
    v, n = verts[0, tip], vertex_normals(verts, hand.closed_faces)[0, tip]
    touching = ball + v + 0.0399 * n
    hand_c = capsule_contact(verts, touching, nrm, cfg.capsule)
    obj_c = capsule_contact(touching, verts, vertex_normals(verts, hand.closed_faces), cfg.capsule)
    assert hand_c.max() > 0.5 and obj_c.max() > 0.5
    contact, _ = refine_loss(verts, hand.closed_faces, touching, nrm, hand_c, obj_c, cfg)
    assert contact.item() == pytest.approx(0.0, abs=1e-7)
    contact, _ = refine_loss(verts, hand.closed_faces, touching, nrm, zero_h, zero_o, cfg)
    assert contact.item() == pytest.approx((obj_c.mean() + cfg.hand_weight * hand_c.mean()).item(), rel=1e-5)


@pytest.mark.parametrize("move_object,asym", [(False, 2.0), (True, 2.0), (False, 4.0)])
def test_loss_and_gradients_equal_the_reference(hand: SkinnedHand, smoke: ContactBatch, move_object: bool, asym: float) -> None:
    """The compiled loss (tracked searches, fused capsule and normal kernels) equals the
    straightforward form, values and gradients in the hand (and, refining the object, its points
    and normals), on hands pushed into the object so that every term is active; at ContactOpt's
    default weight of missing contact and at its ContactPose (`fine`) one."""
    params = _params(smoke)
    pts, nrm, t_hand, t_obj = _scene(smoke)
    cfg = RefineConfig(asym=asym)
    with torch.no_grad():
        verts = hand(*params).vertices
    verts = verts + 0.5 * (pts.mean(1, keepdim=True) - verts.mean(1, keepdim=True))  # some vertices inside
    searches = (NearestSearch(), NearestSearch())
    for step in range(3):  # the searches carry their trees and answers from call to call
        moved = (verts + 0.004 * step).requires_grad_()
        p, n = pts.clone().requires_grad_(move_object), nrm.clone().requires_grad_(move_object)
        inputs = [moved] + ([p, n] if move_object else [])
        weights = torch.tensor([1.0, 0.7]), torch.tensor([0.3, 1.3])
        results = []
        for loss_fn in (lambda *a: refine_loss(*a, searches), reference_loss):
            contact, pen = loss_fn(moved, hand.closed_faces, p, n, t_hand, t_obj, cfg)
            results.append((contact, pen, torch.autograd.grad((weights[0] * contact + weights[1] * pen).sum(), inputs)))
        (c, pe, grads), (c_ref, pe_ref, grads_ref) = results
        assert pe_ref.sum() > 0 and (c_ref > 0).all()
        torch.testing.assert_close(c, c_ref, rtol=1e-5, atol=0)
        torch.testing.assert_close(pe, pe_ref, rtol=1e-5, atol=1e-9)
        for g, g_ref in zip(grads, grads_ref):
            torch.testing.assert_close(g, g_ref, rtol=1e-4, atol=1e-5 * g_ref.abs().max().item())


@pytest.mark.parametrize("share", [1, 3])
def test_nearest_search_is_exact_as_sets_move(share: int) -> None:
    """Against brute force over calls that move the sets far from their first partition, with
    duplicated reference points (ties go to the lowest index) and a query set sharing none; with
    `share` = 3 one partition per 3 rows, made from the first of them, serves rows that differ."""
    g = torch.Generator().manual_seed(0)
    ref = torch.rand(6, 300, 3, generator=g)
    ref[:, 150:] = ref[:, :150]  # every point twice
    query = torch.rand(6, 500, 3, generator=g)
    search = NearestSearch(leaf=4, query_leaf=8, share=share)
    for step in range(4):
        ref_now = ref + 0.2 * step * torch.randn(6, 300, 3, generator=g) if step < 3 else ref.flip(1)
        query_now = query + 0.1 * step * torch.randn(6, 500, 3, generator=g)
        found = search(query_now, ref_now)
        assert torch.equal(found, nearest_reference(query_now, ref_now)), step
    with pytest.raises(ValueError, match="multiple of 4 rows"):
        NearestSearch(share=4)(query, ref)


def test_coinciding_points_enter_the_trees_once_and_answers_stay_exact() -> None:
    """Points drawn with replacement (repeats in queries and references, rows of a shared
    partition moved rigidly alike) are merged in the trees, and every answer is brute force's (a
    query gets its first occurrence's answer, ties the lowest index); when repeats stop
    coinciding the trees are rebuilt unmerged and the answers stay exact."""
    g = torch.Generator().manual_seed(1)
    base = torch.rand(2, 120, 3, generator=g)
    draw = torch.randint(0, 120, (2, 400), generator=g)  # with replacement: about a third repeats
    obj = torch.stack([base[i, draw[i]] for i in range(2)]).repeat_interleave(3, 0)  # 2 samples x 3 rows
    hand = torch.rand(6, 90, 3, generator=g)
    to_hand, to_obj = NearestSearch(leaf=4, query_leaf=8, share=3), NearestSearch(leaf=4, query_leaf=8, share=3)
    for step in range(3):
        hand_now = hand + 0.05 * step * torch.randn(6, 90, 3, generator=g)
        assert torch.equal(to_hand(obj, hand_now), nearest_reference(obj, hand_now)), step
        assert torch.equal(to_obj(hand_now, obj), nearest_reference(hand_now, obj)), step
        assert to_hand.merged == [True, False] and to_obj.merged == [False, True]
    apart = obj + 1e-3 * torch.randn(obj.shape, generator=g)  # the repeats no longer coincide
    assert torch.equal(to_hand(apart, hand), nearest_reference(apart, hand))
    assert torch.equal(to_obj(hand, apart), nearest_reference(hand, apart))
    assert to_hand.merged == [False, False] and to_obj.merged == [False, False]
    # repeats in a partition's first row that other rows of it do not repeat: never merged there
    rows = obj.clone()
    rows[1] += 1e-3 * torch.randn(rows[1].shape, generator=g)
    fresh = NearestSearch(leaf=4, query_leaf=8, share=3)
    assert torch.equal(fresh(hand, rows), nearest_reference(hand, rows)) and fresh.merged == [False, False]
    fresh = NearestSearch(leaf=4, query_leaf=8, share=3)
    assert torch.equal(fresh(rows, hand), nearest_reference(rows, hand)) and fresh.merged == [False, False]


def test_serial_torch_keeps_the_kernels_threads() -> None:
    """Inside `serial_torch` torch runs on one thread and the row kernels on the threads it had;
    torch's count comes back afterwards, nested or not, even on an error."""
    from s2contact.geometry import nearest

    before = torch.get_num_threads()
    seen: list[tuple[int, int]] = []
    spy = lambda lo, hi: seen.append((lo, hi))  # noqa: E731
    with pytest.raises(RuntimeError):
        with nearest.serial_torch():
            assert torch.get_num_threads() == 1
            with nearest.serial_torch():
                nearest.over_rows(spy, 10)
            assert torch.get_num_threads() == 1
            raise RuntimeError
    assert torch.get_num_threads() == before and nearest._ROW_THREADS is None
    assert sorted(seen) == [(int(a), int(b)) for a, b in zip(np.linspace(0, 10, before + 1)[:-1], np.linspace(0, 10, before + 1)[1:])]


def test_compiled_vertex_normals_equal_autograd(hand: SkinnedHand) -> None:
    g = torch.Generator().manual_seed(0)
    with torch.no_grad():
        verts = hand(0.3 * torch.randn(4, 3, generator=g), torch.randn(4, 15, generator=g), torch.zeros(4, 10), torch.zeros(4, 3)).vertices
    verts.requires_grad_()
    weight = torch.randn(4, 778, 3, generator=g)
    got, want = refine_kernels.compiled_vertex_normals(verts, hand.closed_faces), vertex_normals(verts, hand.closed_faces)
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-6)
    (g_got,), (g_want,) = (torch.autograd.grad((n * weight).sum(), verts) for n in (got, want))
    torch.testing.assert_close(g_got, g_want, rtol=1e-4, atol=1e-5 * g_want.abs().max().item())


def test_shaped_hand_equals_textbook_skinning(hand: SkinnedHand) -> None:
    """`with_shape(betas)` posing R = 3 rows per shape (one product per shape, the chain level by
    level) gives the textbook skinning's mesh and joints, and the forward does the same."""
    g = torch.Generator().manual_seed(0)
    betas = torch.randn(2, 10, generator=g)
    go, pose, transl = 0.5 * torch.randn(6, 3, generator=g), torch.randn(6, 15, generator=g), 0.1 * torch.randn(6, 3, generator=g)
    verts, joints = lbs_reference(hand, go, pose, betas.repeat_interleave(3, 0), transl)
    for out in (hand.with_shape(betas)(go, pose, transl), hand(go, pose, betas.repeat_interleave(3, 0), transl)):
        torch.testing.assert_close(out.vertices, verts, rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(out.joints, joints, rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="multiple of 2 rows"):
        hand.with_shape(betas)(go[:5], pose[:5], transl[:5])


# ------------------------------------------------------------------ restarts and batching
def test_start_is_the_perturbed_input(hand: SkinnedHand, smoke: ContactBatch) -> None:
    """With 0 iterations every restart is its start: rotation R_euler(XYZ) @ R_init, translation
    + restart_transl · noise; without perturbation of restart 0 and one restart, the input."""
    params = _params(smoke)
    cfg = RefineConfig(iterations=0, restarts=3)
    noise = restart_noise(2, 3, torch.Generator().manual_seed(3))
    res = refine(hand, *params, *_scene(smoke), cfg, noise=noise)
    best = res.restart_loss.argmin(1)
    n = noise[torch.arange(2), best]
    ax, ay, az = (n[:, :3] * math.radians(cfg.restart_rot_deg)).unbind(-1)
    e = torch.eye(3).expand(2, 3, 3)
    turn = rodrigues(ax[:, None] * e[:, 0]) @ rodrigues(ay[:, None] * e[:, 1]) @ rodrigues(az[:, None] * e[:, 2])
    torch.testing.assert_close(rodrigues(res.global_orient), turn @ rodrigues(params[0]), atol=1e-5, rtol=0)
    torch.testing.assert_close(res.transl, params[3] + cfg.restart_transl * n[:, 3:])
    torch.testing.assert_close(res.pose, params[1])
    torch.testing.assert_close(res.loss, res.initial_loss)

    plain = refine(hand, *params, *_scene(smoke), RefineConfig(iterations=0, restarts=1, perturb_first=False))
    for got, want in zip((plain.global_orient, plain.pose, plain.transl), (params[0], params[1], params[3])):
        torch.testing.assert_close(got, want)
    with torch.no_grad():
        torch.testing.assert_close(plain.vertices, hand(*params).vertices)


def test_keeps_the_best_restart(hand: SkinnedHand, smoke: ContactBatch) -> None:
    params = _params(smoke)
    cfg = RefineConfig(iterations=5, restarts=4)
    res = refine(hand, *params, *_scene(smoke), cfg, generator=torch.Generator().manual_seed(0))
    assert res.restart_loss.shape == (2, 4)
    assert (res.restart_loss.std(1) > 1e-3).all()  # the restarts really differ
    torch.testing.assert_close(res.loss, res.restart_loss.min(1).values)
    torch.testing.assert_close(res.loss, res.contact_loss + res.penetration_loss)
    with torch.no_grad():  # the returned mesh is the returned parameters' hand
        out = hand(res.global_orient, res.pose, params[2], res.transl)
    torch.testing.assert_close(res.vertices, out.vertices)
    torch.testing.assert_close(res.joints, out.joints)


def test_batched_equals_per_sample(hand: SkinnedHand, smoke: ContactBatch) -> None:
    """Sample b depends only on its inputs and noise[b]; restart noise is drawn per sample, so one
    generator used in sample order reproduces the batched call."""
    args = _params(smoke) + _scene(smoke)
    cfg = RefineConfig(iterations=8, restarts=2)
    batched = refine(hand, *args, cfg, generator=torch.Generator().manual_seed(7))
    gen = torch.Generator().manual_seed(7)
    alone = [refine(hand, *[a[b : b + 1] for a in args], cfg, generator=gen) for b in range(2)]
    second = refine(hand, *[a[1:] for a in args], cfg, noise=restart_noise(2, 2, torch.Generator().manual_seed(7))[1:])
    for name in ("loss", "restart_loss", "initial_loss", "global_orient", "pose", "transl", "vertices", "joints"):
        want = getattr(batched, name)
        torch.testing.assert_close(torch.cat([getattr(r, name) for r in alone]), want, atol=1e-5, rtol=1e-4)
        torch.testing.assert_close(getattr(second, name), want[1:], atol=1e-5, rtol=1e-4)


# ------------------------------------------------------------------ the optimisation
def test_refinement_reduces_the_loss(hand: SkinnedHand, smoke: ContactBatch) -> None:
    cfg = RefineConfig(iterations=30, restarts=2)
    with torch.inference_mode():  # callers in no_grad / inference mode still get an optimisation
        res = refine(hand, *_params(smoke), *_scene(smoke), cfg, generator=torch.Generator().manual_seed(0))
    assert not res.vertices.requires_grad and res.vertices.shape == (2, 778, 3) and res.joints.shape == (2, 21, 3)
    assert (res.loss <= res.initial_loss).all()
    assert res.loss.mean() < 0.85 * res.initial_loss.mean()  # measured: 0.77 at 30 iterations


def test_recovers_a_known_perturbation(hand: SkinnedHand, smoke: ContactBatch) -> None:
    """True hands moved 1.5 cm along +X with PCA noise N(0, 0.1): refining towards the true contact,
    without restart noise, brings the mean joint error from 17-19 mm to 3-5 mm (ratios 0.28 and
    0.14 measured; 0.14-0.43 over shifts along ±X, ±Y, ±Z). The error does not reach 0: the loss
    is not minimal at the truth, whose labels come from other contact models than the refinement's
    capsule (refining from the truth itself ends 2-4 mm away)."""
    go, pose, betas, transl = _params(smoke, "hand_params")
    truth = torch.stack([torch.as_tensor(s.hand_joints) for s in smoke.samples])
    noisy_pose = pose + 0.1 * torch.randn(pose.shape, generator=torch.Generator().manual_seed(1))
    start = (go, noisy_pose, betas, transl + torch.tensor([0.015, 0, 0]))
    with torch.no_grad():
        before = (hand(*start).joints - truth).norm(dim=-1).mean(-1)
    res = refine(hand, *start, *_scene(smoke), RefineConfig(iterations=150, restarts=1, perturb_first=False))
    after = (res.joints - truth).norm(dim=-1).mean(-1)
    assert (before > 0.014).all()
    assert (after < 0.4 * before).all(), (before, after)


def test_object_refinement_moves_a_shifted_object_back(hand: SkinnedHand, smoke: ContactBatch) -> None:
    """True hands, objects shifted 1 cm along +X: with `refine_object` the object's rigid motion
    takes it back towards the hand (the hand moves too, so the two share the correction: measured
    7.8 and 7.1 mm left of 10 at 150 iterations); without it the object stays put."""
    shift = torch.tensor([0.01, 0.0, 0.0])
    pts, nrm, t_hand, t_obj = _scene(smoke)
    params = _params(smoke, "hand_params")
    cfg = RefineConfig(iterations=150, restarts=1, perturb_first=False, refine_object=True, hand_weight=2.5, penetration_weight=320.0)
    res = refine(hand, *params, pts + shift, nrm, t_hand, t_obj, cfg)
    moved = torch.stack([res.move_object(b, pts[b] + shift) for b in range(2)])
    before, after = shift.norm(), (moved - pts).mean(1).norm(dim=-1)
    assert (after < 0.85 * before).all(), after
    rot = res.obj_transform[:, :3, :3]
    assert torch.allclose(rot @ rot.transpose(1, 2), torch.eye(3).expand(2, 3, 3), atol=1e-5)  # rigid
    fixed = refine(hand, *params, pts + shift, nrm, t_hand, t_obj, replace(cfg, refine_object=False, iterations=5))
    assert torch.equal(fixed.obj_transform, torch.eye(4).expand(2, 4, 4))


# ------------------------------------------------------------------ targets and errors
def test_target_from_logits() -> None:
    logits = torch.zeros(2, 3, 10)
    cls = torch.tensor([[0, 9, 4], [7, 2, 0]])
    logits.scatter_(-1, cls.unsqueeze(-1), 5.0)
    target = target_from_logits(logits)
    torch.testing.assert_close(target, (cls.float() + 0.5) / 10)
    torch.testing.assert_close(target, class_to_contact(cls))
    for bad in (torch.zeros(3, 10), torch.zeros(2, 3, 9)):
        with pytest.raises(ValueError, match=r"logits \(B, N, 10\)"):
            target_from_logits(bad)


def test_input_errors(hand: SkinnedHand, smoke: ContactBatch) -> None:
    go, pose, betas, transl = _params(smoke)
    pts, nrm, th, to = _scene(smoke)
    cfg = RefineConfig(iterations=1, restarts=2)
    cases = {
        r"pose must have shape \(B, 15\) \(B=2 from global_orient\), got \(2, 45\)": dict(pose=torch.zeros(2, 45)),
        r"global_orient must have shape \(B, 3\), got \(2, 4\)": dict(global_orient=torch.zeros(2, 4)),
        r"betas must have shape \(B, 10\) \(B=2 from global_orient\), got \(1, 10\)": dict(betas=betas[:1]),
        r"obj_normals must have shape \(B, M, 3\) \(B=2 from global_orient, M=2048 from obj_points\), got \(2, 100, 3\)": dict(
            obj_normals=nrm[:, :100]
        ),
        r"target_hand must have shape \(B, 778\)": dict(target_hand=th[:, :10]),
        r"target_obj must have shape \(B, M\) \(.*M=2048 from obj_points\), got \(2, 2047\)": dict(target_obj=to[:, 1:]),
        r"noise must have shape \(B, 2, 6\) \(B=2 from global_orient\), got \(2, 1, 6\)": dict(noise=torch.zeros(2, 1, 6)),
    }
    base = dict(global_orient=go, pose=pose, betas=betas, transl=transl, obj_points=pts, obj_normals=nrm, target_hand=th, target_obj=to)
    for message, change in cases.items():
        with pytest.raises(ValueError, match=message):
            refine(hand, **{**base, **change}, cfg=cfg)


@pytest.mark.cuda
def test_refine_on_cuda(hand: SkinnedHand, smoke: ContactBatch) -> None:
    if not torch.cuda.is_available():
        pytest.skip("no CUDA device")
    args = _params(smoke) + _scene(smoke)
    cfg = RefineConfig(iterations=20, restarts=2)
    noise = restart_noise(2, 2, torch.Generator().manual_seed(0))
    cpu = refine(hand, *args, cfg, noise=noise)
    gpu = refine(build_hand_model("synthetic", ncomps=15).to("cuda"), *[a.cuda() for a in args], cfg, noise=noise.cuda())
    assert gpu.vertices.device.type == "cuda" and gpu.loss.device.type == "cuda"
    torch.testing.assert_close(gpu.loss.cpu(), cpu.loss, atol=1e-3, rtol=1e-2)


def test_sharpened_targets_follow_contactopt() -> None:
    """`sharpen` maps targets through clamp(2c − t, 0, 1): the ambient tail below t / 2 goes to 0,
    hot contact saturates; without it the targets are untouched."""
    c = torch.tensor([0.05, 0.15, 0.4, 0.7, 0.95])
    torch.testing.assert_close(RefineConfig(sharpen=0.3).targets(c), torch.tensor([0.0, 0.0, 0.5, 1.0, 1.0]))
    assert RefineConfig().targets(c) is c
    with pytest.raises(ValueError, match="sharpen in"):
        RefineConfig(sharpen=2.5)


def test_pose_dims_moves_only_the_leading_coefficients(hand: SkinnedHand, smoke: ContactBatch) -> None:
    """With `pose_dims` = 10 the last five coefficients end where they started, the first ten move."""
    params = _params(smoke)
    res = refine(hand, *params, *_scene(smoke), RefineConfig(iterations=5, restarts=1, perturb_first=False, pose_dims=10))
    torch.testing.assert_close(res.pose[:, 10:], params[1][:, 10:], rtol=0, atol=0)
    assert (res.pose[:, :10] - params[1][:, :10]).abs().max() > 0
