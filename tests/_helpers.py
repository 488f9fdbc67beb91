"""Shared test helpers: seeded random inputs and naive (loop / float64) reference implementations.

The references are deliberately written the slow, obvious way so that they test the vectorised
ops in `backbones.ops` rather than repeat them.
"""

from __future__ import annotations

import contextlib
import io
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import torch

from s2contact.data import Sample, build_dataset, vertex_normals
from s2contact.geometry.contact import capsule_contact
from s2contact.hand.base import MANO_TO_OPENPOSE
from s2contact.hand.lbs import SkinnedHand, rodrigues
from s2contact.refine.diffcontact import contact_cost
from s2contact.util.io import generation_lock

BACKBONES: tuple[str, ...] = ("pointnet", "pointnet2", "dgcnn", "gcn_contact", "gcn_contact_combined")
IN_FEATURES = 25


def generator(seed: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def random_points(B: int, N: int, C: int = 3, seed: int = 0, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """(B, N, C) points uniform in the unit cube, from a private generator."""
    return torch.rand(B, N, C, generator=generator(seed), dtype=dtype)


def random_cloud(
    B: int = 2, N: int = 300, F: int = IN_FEATURES, seed: int = 0, dtype: torch.dtype = torch.float32
) -> tuple[torch.Tensor, torch.Tensor]:
    """(pos (B, N, 3) uniform in a 1 m cube, feat (B, N, F) standard normal), seeded."""
    g = generator(seed)
    pos = torch.rand(B, N, 3, generator=g, dtype=dtype)
    feat = torch.randn(B, N, F, generator=g, dtype=dtype)
    return pos, feat


def sq_dists(query: torch.Tensor, ref: torch.Tensor) -> np.ndarray:
    """Exact (B, M, N) squared distances in float64 by broadcasting (no |a|²−2ab+|b|² shortcut)."""
    q = query.detach().double().numpy()
    r = ref.detach().double().numpy()
    return ((q[:, :, None, :] - r[:, None, :, :]) ** 2).sum(-1)


def naive_knn(query: torch.Tensor, ref: torch.Tensor, k: int) -> tuple[np.ndarray, np.ndarray]:
    """k nearest by a stable float64 argsort: (squared distances, indices), nearest first."""
    d2 = sq_dists(query, ref)
    idx = np.argsort(d2, axis=-1, kind="stable")[..., :k]
    return np.take_along_axis(d2, idx, -1), idx


def naive_fps(pos: torch.Tensor, m: int, start: list[int]) -> np.ndarray:
    """Farthest-point sampling, one sample at a time in plain Python over float64 points."""
    p = pos.detach().double().numpy()
    out = np.empty((p.shape[0], m), dtype=np.int64)
    for b in range(p.shape[0]):
        chosen = [start[b]]
        while len(chosen) < m:
            best, best_d = -1, -1.0
            for j in range(p.shape[1]):
                d = min(float(((p[b, j] - p[b, c]) ** 2).sum()) for c in chosen)
                if d > best_d:  # strict: ties keep the lowest index
                    best, best_d = j, d
            chosen.append(best)
        out[b] = chosen
    return out


def naive_ball_query(pos: torch.Tensor, centres: torch.Tensor, radius: float, nsample: int) -> np.ndarray:
    """First `nsample` indices (in index order) within `radius` of each centre, padded with the first."""
    d2 = sq_dists(centres, pos)
    B, M, _ = d2.shape
    out = np.empty((B, M, nsample), dtype=np.int64)
    for b in range(B):
        for i in range(M):
            inside = [j for j in range(d2.shape[2]) if d2[b, i, j] <= radius * radius][:nsample]
            out[b, i] = inside + [inside[0]] * (nsample - len(inside))
    return out


def naive_edge_slice_sets(idx: torch.Tensor, d: int) -> list[list[set[int]]]:
    """For each (b, i): the set of idx values whose flat edge position (b·N+i)·K+j is a multiple of d."""
    B, N, K = idx.shape
    flat = idx.reshape(-1).tolist()
    kept: list[list[set[int]]] = [[set() for _ in range(N)] for _ in range(B)]
    for pos_, value in enumerate(flat):
        if pos_ % d == 0:
            row = pos_ // K
            kept[row // N][row % N].add(value)
    return kept


def builds_after_the_lock(folder: Path, cache: Path, name: str, split: str, world: str = "v2") -> Sample:
    """Build dataset `name`/`split` (smoke, in `world`) in a subprocess while this process holds `folder`'s
    generation lock: the subprocess must say it waits and write nothing until the lock is released,
    then build the dataset. Returns its first sample, loaded here from `cache`."""
    script = (
        "from s2contact.data import build_dataset; "
        f"print(len(build_dataset({name!r}, {split!r}, profile='smoke', root={str(cache)!r}, world={world!r}, workers=1)))"
    )
    with generation_lock(folder):
        proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        assert proc.stderr is not None
        line = proc.stderr.readline()  # logged as a warning: stderr, even where logging is not set up
        assert line.startswith("waiting for another process that generates") and str(folder) in line, line
        assert not folder.exists() or not any(folder.iterdir())  # nothing written while the lock is held
    out, _ = proc.communicate(timeout=600)
    assert proc.returncode == 0
    ds = build_dataset(name, split, profile="smoke", root=cache, world=world, workers=1)
    assert out.strip() == str(len(ds))
    return ds[0]


def nearest_reference(query: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
    """Exact nearest `ref` index of each query point: float64 distances, the lowest index among ties."""
    return torch.cdist(query.double(), ref.double(), compute_mode="donot_use_mm_for_euclid_dist").argmin(-1)


def reference_loss(verts, faces, pts, nrm, t_hand, t_obj, cfg) -> tuple[torch.Tensor, torch.Tensor]:
    """refine_loss written the straightforward way: autograd through the formulas, brute-force searches."""
    to_obj = nearest_reference(verts, pts)
    hand_c = capsule_contact(verts, pts, nrm, cfg.capsule, to_obj)
    obj_c = capsule_contact(pts, verts, vertex_normals(verts, faces), cfg.capsule, nearest_reference(pts, verts))
    contact = contact_cost(t_obj, obj_c, cfg.asym) + cfg.hand_weight * contact_cost(t_hand, hand_c, cfg.asym)
    rows = torch.arange(verts.shape[0])[:, None]
    depth = -((verts - pts[rows, to_obj]) * nrm[rows, to_obj]).sum(-1) - cfg.penetration_margin
    return contact, cfg.penetration_weight * depth.relu().mean(-1)


def lbs_reference(hand: SkinnedHand, go, pose, betas, transl) -> tuple[torch.Tensor, torch.Tensor]:
    """Linear blend skinning the textbook way: 4 x 4 transforms joint by joint, blended per vertex."""
    B = pose.shape[0]
    rot = rodrigues(torch.cat([go, hand.articulation(pose)], -1).view(B, 16, 3))
    rot = hand.joint_frames @ rot @ hand.joint_frames.transpose(-1, -2)
    v_shaped = hand.v_template + torch.einsum("vck,bk->bvc", hand.shapedirs, betas)
    joints = hand.joint_template + torch.einsum("jck,bk->bjc", hand.joint_shapedirs, betas)
    world = []
    for j, parent in enumerate(hand.parents):
        local = torch.eye(4).repeat(B, 1, 1)
        local[:, :3, :3], local[:, :3, 3] = rot[:, j], joints[:, j] - (joints[:, parent] if parent >= 0 else 0)
        world.append(local if parent < 0 else world[parent] @ local)
    G = torch.stack(world, 1)
    G[..., :3, 3] -= (G[..., :3, :3] @ joints[..., None])[..., 0]
    T = torch.einsum("vj,bjrc->bvrc", hand.weights, G)
    verts = (T[..., :3, :3] @ v_shaped[..., None])[..., 0] + T[..., :3, 3] + transl[:, None]
    posed = torch.stack([w[:, :3, 3] for w in world], 1) + transl[:, None]
    return verts, torch.cat([posed, verts[:, list(hand.tips)]], 1)[:, list(MANO_TO_OPENPOSE)]


def save_checkpoint(model: torch.nn.Module, path: Path) -> Path:
    """`model`'s weights as a trainer checkpoint at `path` (what a recorded run's model folder holds)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"model": model.state_dict(), "optimizer": {}, "epoch": 1, "config": {}, "history": []}, path)
    return path


def refusal(main: Callable[[list[str]], object], argv: list[str]) -> str:
    """The stderr of a command that refuses `argv` as a user error (exit status 2, argparse's way)."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2, (exit_.value.code, err.getvalue())
    return err.getvalue()
