"""The simulated image-based estimator (s2contact.data.estimator): its error modes as documented, the
first world's draws unchanged, bad configs refused."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from bench.studies.estimator_fit import closing_share
from s2contact.data import HandParams, build_dataset
from s2contact.data.estimator import DIGITS, V1_ESTIMATOR, EstimatorNoise, closing_directions, draw_estimate
from s2contact.data.fingerprint import fingerprint
from s2contact.data.generate import pca_hand
from s2contact.data.transforms import rt_matrix

FOCAL = 614.0  # the HO-3D-like rig's
OFF = {f: 0.0 for f in ("hand_depth", "hand_image", "hand_rot", "hand_curl", "hand_pca", "obj_depth", "obj_image", "obj_rot")}


def only(**stds: float) -> EstimatorNoise:
    """Frame-independent errors (rho 0) with every term off but `stds`."""
    return replace(EstimatorNoise(), rho=0.0, **(OFF | stds))


def draw(noise: EstimatorNoise, frames: int, seed: int = 0):
    """The estimates of one true hand and object, repeated over `frames`: (true hand, its output,
    the initial hands' output, the initial params, true object pose, initial object poses)."""
    hand = pca_hand()
    true = HandParams(np.array([0.3, -0.2, 0.1]), np.zeros(15), np.zeros(10), np.array([0.05, -0.03, 0.5]))
    with torch.no_grad():
        out = hand(*HandParams.stack([true]))
    obj_pose = np.repeat(rt_matrix(np.eye(3), np.array([-0.04, 0.02, 0.55]))[None], frames, 0)
    joints = np.repeat(out.joints.numpy(), frames, 0)
    init, init_obj = draw_estimate(noise, np.random.default_rng(seed), [true] * frames, joints, obj_pose, FOCAL)
    with torch.no_grad():
        init_out = hand(*HandParams.stack(init))
    return true, out, init_out, init, obj_pose, init_obj


def test_depth_error_lies_along_the_viewing_ray_and_the_image_error_across_it() -> None:
    root_err = lambda out, init_out, j=EstimatorNoise().root_joint: (init_out.joints[:, j] - out.joints[:, j]).numpy()  # noqa: E731
    _, out, init_out, *_ = draw(only(hand_depth=0.04), 4000)
    root = out.joints[0, EstimatorNoise().root_joint].numpy()
    err = root_err(out, init_out)
    ray = root / np.linalg.norm(root)
    along = err @ ray
    np.testing.assert_allclose(np.linalg.norm(err - along[:, None] * ray, axis=1), 0, atol=1e-5)  # all of it along the ray
    np.testing.assert_allclose(along.std() / np.linalg.norm(root), 0.04, rtol=0.05)  # ε of the distance
    _, out, init_out, *_ = draw(only(hand_image=6.0), 4000)
    err = root_err(out, init_out)
    np.testing.assert_allclose(err[:, 2], 0, atol=1e-5)  # in the image plane
    np.testing.assert_allclose(err[:, :2].std(0), 6.0 * root[2] / FOCAL, rtol=0.05)  # px at the root's depth
    # the default model: the share of the translation error along the ray is the documented one
    noise = replace(EstimatorNoise(), rho=0.0, hand_rot=0.0, hand_curl=0.0, hand_pca=0.0)
    _, out, init_out, *_ = draw(noise, 4000)
    err = root_err(out, init_out)
    depth, lateral = noise.hand_depth * np.linalg.norm(root), noise.hand_image * root[2] / FOCAL
    share = np.mean((err @ ray) ** 2) / np.mean(np.sum(err**2, 1))
    assert share == pytest.approx(depth**2 / (depth**2 + 2 * lateral**2), abs=0.03) and share > 0.5


def test_rotation_turns_the_hand_about_its_root() -> None:
    _, out, init_out, *_ = draw(only(hand_rot=0.1), 200)
    j = EstimatorNoise().root_joint
    np.testing.assert_allclose(init_out.joints[:, j].numpy(), out.joints[:, j].numpy().repeat(200, 0), atol=1e-5)
    assert (init_out.joints[:, 0] - out.joints[:, 0]).norm(dim=-1).mean() > 0.005  # the wrist swings


def test_closing_errors_are_per_digit_symmetric_and_close_with_a_positive_sign() -> None:
    sigma = 0.15
    true, out, init_out, init, *_ = draw(only(hand_curl=sigma), 3000)
    delta = np.stack([p.pose for p in init]) - true.pose  # (F, 15): curl errors along the closing directions only
    kappa, residual, *_ = np.linalg.lstsq(closing_directions(15).T, delta.T, rcond=None)
    assert residual.max() < 1e-8
    np.testing.assert_allclose(kappa.std(1), sigma, rtol=0.06)  # per digit, the documented scale
    np.testing.assert_allclose(kappa.mean(1), 0, atol=0.015)  # as many float as sink
    assert np.abs(np.corrcoef(kappa)[np.triu_indices(DIGITS, 1)]).max() < 0.08  # independent digits
    # a positive error closes the digit: its tip comes nearer the palm
    palm = init_out.vertices[:, pca_hand().palm_centre]
    tips = torch.tensor([4, 8, 12, 16, 20])  # thumb, index, middle, ring, little (OpenPose order): the closing path's
    reach = (init_out.joints[:, tips] - palm[:, None]).norm(dim=-1).numpy()  # (F, 5)
    for d in range(DIGITS):
        assert np.corrcoef(kappa[d], reach[:, d])[0, 1] < -0.8, d


def test_hand_and_object_errors_are_independent() -> None:
    _, out, init_out, _, obj_pose, init_obj = draw(replace(EstimatorNoise(), rho=0.0), 3000)
    hand_err = (init_out.joints[:, EstimatorNoise().root_joint] - out.joints[:, EstimatorNoise().root_joint]).numpy()
    obj_err = init_obj[:, :3, 3] - obj_pose[:, :3, 3]
    assert np.abs(obj_err).std(0).min() > 0 and np.abs(hand_err).std(0).min() > 0
    corr = np.corrcoef(hand_err.T, obj_err.T)[:3, 3:]
    assert np.abs(corr).max() < 0.08, corr
    assert np.corrcoef(np.linalg.norm(hand_err, axis=1), np.linalg.norm(obj_err, axis=1))[0, 1] < 0.08


def test_v1_estimator_has_none_of_the_new_terms() -> None:
    assert V1_ESTIMATOR.root_joint == 0 and V1_ESTIMATOR.hand_curl == V1_ESTIMATOR.hand_depth == V1_ESTIMATOR.obj_depth == 0
    true, out, init_out, init, obj_pose, init_obj = draw(replace(V1_ESTIMATOR, rho=0.0), 4000)
    err = np.stack([p.transl for p in init]) - true.transl  # camera-axis translation, the first world's
    np.testing.assert_allclose(err.std(0), V1_ESTIMATOR.hand_transl, rtol=0.06)


V1_FINGERPRINTS = {  # measured before the estimator had its image-based terms (commit cf1721f)
    ("synth_ho3d", "evaluation"): "6b6975f2a4dca50e",
    ("synth_ho3d", "train"): "c376788bf112fc58",
    ("synth_dexycb", "s0_test"): "36d0bd7e6f949142",
}


@pytest.mark.slow
def test_v1_world_draws_what_it_always_drew(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("S2CONTACT_CACHE", str(tmp_path))
    for (name, split), expected in V1_FINGERPRINTS.items():
        assert fingerprint(build_dataset(name, split, profile="smoke", world="v1")) == expected, (name, split)


@pytest.mark.parametrize(
    ("change", "named"),
    [
        ({"rho": 1.0}, "rho"),
        ({"rho": -0.1}, "rho"),
        ({"hand_depth": -0.01}, "hand_depth"),
        ({"hand_curl": float("nan")}, "hand_curl"),
        ({"obj_transl": (0.01, 0.01)}, "obj_transl"),
        ({"hand_transl": (0.0, 0.0, float("inf"))}, "hand_transl"),
        ({"root_joint": 21}, "root_joint"),
        ({"obj_image": "5"}, "obj_image"),
    ],
)
def test_bad_config_values_are_refused_naming_the_field(change: dict, named: str) -> None:
    with pytest.raises(ValueError, match=f"EstimatorNoise.{named} "):
        replace(EstimatorNoise(), **change)


def test_draw_estimate_refuses_hands_it_cannot_articulate() -> None:
    flat = HandParams(np.zeros(3), np.zeros(45), np.zeros(10), np.zeros(3), ncomps=None, flat_hand_mean=True)
    with pytest.raises(ValueError, match="synthetic hand in PCA coefficients"):
        draw_estimate(EstimatorNoise(), np.random.default_rng(0), [flat], np.zeros((1, 21, 3)), np.eye(4)[None], FOCAL)


def test_the_default_articulation_split_follows_the_grasps_pose_variance() -> None:
    """No before-refinement metric tells closing errors from the PCA residual: the default splits them as
    the world's grasp poses vary (bench.studies.estimator_fit's documented rule)."""
    split = closing_share()
    assert 0.5 < split["closing_share"] < 1
    noise = EstimatorNoise()
    assert noise.hand_pca == pytest.approx(noise.hand_curl * split["pca_over_curl"], rel=0.01)
