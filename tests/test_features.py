"""s2contact.data.features: the 25 features on constructed geometry, the frame, invariances."""

from __future__ import annotations

import math

import torch

from s2contact.data import NUM_FEATURES, FeatureConfig, build_features, contact_frame, vertex_normals


def _scene(B: int = 2, seed: int = 0) -> tuple[torch.Tensor, ...]:
    g = torch.Generator().manual_seed(seed)
    hand = torch.rand(B, 778, 3, generator=g) * 0.05 + torch.tensor([0.1, 0.0, 0.0])
    hand_n = torch.randn(B, 778, 3, generator=g)
    joints = torch.rand(B, 21, 3, generator=g) * 0.05 + 0.1
    obj = torch.randn(B, 2048, 3, generator=g) * 0.03
    obj_n = torch.randn(B, 2048, 3, generator=g)
    return hand, hand_n, joints, obj, obj_n


def test_shapes_flag_and_joint_distances() -> None:
    hand, hand_n, joints, obj, obj_n = _scene()
    pos, feat = build_features(hand, hand_n, joints, obj, obj_n)
    assert pos.shape == (2, 2826, 3) and feat.shape == (2, 2826, NUM_FEATURES)
    assert feat[:, :778, 0].eq(1).all() and feat[:, 778:, 0].eq(0).all()
    torch.testing.assert_close(feat[0, 5, 4 + 7], (hand[0, 5] - joints[0, 7]).norm())
    torch.testing.assert_close(feat[1, 900, 4 + 20], (obj[1, 900 - 778] - joints[1, 20]).norm())


def test_joint_distances_are_exact_far_from_the_origin() -> None:
    """A grasp 1 m from the camera with hand points 0-1 mm from joints: the distances come from the
    differences, to float32 rounding (cdist's matrix-multiply form is off by up to 0.49 mm here)."""
    g = torch.Generator().manual_seed(1)
    joints = torch.rand(1, 21, 3, generator=g) * 0.05 + torch.tensor([0.6, 0.5, 0.6])
    hand = joints[:, torch.arange(778) % 21] + torch.randn(1, 778, 3, generator=g) * 5e-4
    hand[:, :21] = joints  # on the joints themselves: distance 0
    obj = torch.randn(1, 2048, 3, generator=g) * 0.03 + joints.mean(1, keepdim=True)
    _, feat = build_features(hand, torch.randn(1, 778, 3, generator=g), joints, obj, torch.randn(1, 2048, 3, generator=g))
    exact = torch.cat([hand, obj], 1).double().unsqueeze(2).sub(joints.double().unsqueeze(1)).norm(dim=-1)
    assert feat[0, :21, 4:].diagonal().eq(0).all()
    torch.testing.assert_close(feat[..., 4:].double(), exact, rtol=1e-6, atol=1e-7)


def test_distance_features_on_a_plane() -> None:
    """Object: points on z = 0 with normal +z; one hand vertex 3 mm above a point, normal −z."""
    xs = torch.linspace(-0.05, 0.05, 32)
    grid = torch.stack(torch.meshgrid(xs, xs, indexing="ij"), -1).reshape(-1, 2)[:2048]
    obj = torch.cat([grid, torch.zeros(len(grid), 1)], 1).unsqueeze(0)
    obj_n = torch.tensor([0.0, 0, 1]).expand_as(obj)
    hand = obj[:, :778] + torch.tensor([0, 0, 0.003])
    hand_n = torch.tensor([0.0, 0, -1]).expand_as(hand)
    joints = torch.zeros(1, 21, 3)
    _, feat = build_features(hand, hand_n, joints, obj, obj_n, FeatureConfig(random_rotation=False))
    torch.testing.assert_close(feat[0, :778, 2], torch.full((778,), 0.003), atol=1e-6, rtol=0)  # nearest distance
    torch.testing.assert_close(feat[0, :778, 3], torch.full((778,), 0.003), atol=1e-6, rtol=0)  # along −z normal
    expected = ((hand[0] - obj[0].mean(0)) * hand_n[0]).sum(-1)
    torch.testing.assert_close(feat[0, :778, 1], expected)


def test_frame_puts_object_at_origin_and_hand_on_x() -> None:
    hand, hand_n, joints, obj, obj_n = _scene()
    for rotate in (False, True):
        pos, _ = build_features(hand, hand_n, joints, obj, obj_n, FeatureConfig(random_rotation=rotate))
        torch.testing.assert_close(pos[:, 778:].mean(1), torch.zeros(2, 3), atol=1e-6, rtol=0)
        c = pos[:, :778].mean(1)
        assert (c[:, 0] > 0).all()
        torch.testing.assert_close(c[:, 1:], torch.zeros(2, 2), atol=1e-6, rtol=0)
    rot, _ = contact_frame(hand, obj, torch.Generator().manual_seed(0), True)
    torch.testing.assert_close(rot.transpose(1, 2) @ rot, torch.eye(3).expand(2, 3, 3), atol=1e-6, rtol=0)
    assert torch.allclose(torch.linalg.det(rot), torch.ones(2))


def test_features_invariant_to_rigid_motion() -> None:
    hand, hand_n, joints, obj, obj_n = _scene()
    a = 0.7
    R = torch.tensor([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1.0]])
    t = torch.tensor([0.3, -0.1, 0.2])
    move = lambda x: x @ R.T + t  # noqa: E731
    cfg = FeatureConfig(random_rotation=False)
    pos0, f0 = build_features(hand, hand_n, joints, obj, obj_n, cfg)
    pos1, f1 = build_features(move(hand), hand_n @ R.T, move(joints), move(obj), obj_n @ R.T, cfg)
    torch.testing.assert_close(f0, f1, atol=1e-5, rtol=1e-4)
    torch.testing.assert_close(pos0[..., 0], pos1[..., 0], atol=1e-5, rtol=1e-4)  # x is the hand axis


def test_jitter_and_seed() -> None:
    hand, hand_n, joints, obj, obj_n = _scene()
    cfg = FeatureConfig(object_jitter=0.0005)
    a = build_features(hand, hand_n, joints, obj, obj_n, cfg, torch.Generator().manual_seed(3))
    b = build_features(hand, hand_n, joints, obj, obj_n, cfg, torch.Generator().manual_seed(3))
    c = build_features(hand, hand_n, joints, obj, obj_n, FeatureConfig(), torch.Generator().manual_seed(3))
    torch.testing.assert_close(a[1], b[1])
    assert not torch.allclose(a[1][:, 778:, 4:], c[1][:, 778:, 4:])


def test_vertex_normals_of_a_cube_point_outwards() -> None:
    import trimesh

    box = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    v = torch.as_tensor(box.vertices, dtype=torch.float32).unsqueeze(0)
    n = vertex_normals(v, torch.as_tensor(box.faces))
    assert ((n[0] * v[0]).sum(-1) > 0).all()
    torch.testing.assert_close(n.norm(dim=-1), torch.ones(1, 8))


def test_object_points_come_from_the_surface() -> None:
    """Vertices no face uses (no normal, no contact) are never drawn; a fully used mesh draws
    exactly ``randint(V)`` so the batches of clean meshes stay as they were."""
    from s2contact.data.batch import _surface_points

    faces = torch.tensor([[0, 2, 4], [2, 4, 6]])
    idx = _surface_points(8, faces, 500, torch.Generator().manual_seed(0))
    assert set(idx.tolist()) == {0, 2, 4, 6}
    full = torch.tensor([[0, 1, 2], [1, 2, 3]])
    torch.testing.assert_close(
        _surface_points(4, full, 50, torch.Generator().manual_seed(1)), torch.randint(4, (50,), generator=torch.Generator().manual_seed(1))
    )
