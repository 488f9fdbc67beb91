"""The simulated image-based estimator of the video worlds: how its initial hand and object poses err.

Modelled on Hasson et al.'s estimator (docs/datasets.md, "The simulated estimator"), the one behind
Table 2's Initial Pose row. Each entity (hand, object) has its own scale/translation head, so its
errors are independent of the other's:
- depth from a regressed scale: a relative scale error ε moves the entity along the camera ray
  through its root by ε·Z (the root: the hand's middle MCP, Hasson's centre joint; the object's origin);
- a small image-plane error of the root (px), i.e. (δu, δv)·Z / f in metres;
- a global rotation error about the root (hand and object: whole-entity offsets with the above);
- per-digit articulation error along each digit's closing path (`closing_pose` of the grasp
  synthesis): positive closes the digit further (into the object), negative opens it (floats);
- a small isotropic PCA residual: articulation the image leaves ambiguous.
Every error is a stationary AR(1) process over a sequence's frames (temporally correlated, like a
per-frame network's). A term whose stds are all zero draws nothing: `V1_ESTIMATOR` (the first world's
isotropic camera-axis errors, none of the new terms) draws exactly what the first world drew.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields, replace
from functools import lru_cache

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from s2contact.data.grasp.synthesis import closing_pose
from s2contact.data.sample import HandParams
from s2contact.data.transforms import rt_matrix
from s2contact.hand.synthetic import load_pose_pca

DIGITS = 5  # thumb, index, middle, ring, little: `closing_pose`'s curl order
HAND_JOINTS = 21
MIDDLE_MCP = 9  # in the hands' 21-joint (OpenPose) order, as Hasson et al.'s `mano_center_idx`


@dataclass(frozen=True)
class EstimatorNoise:
    """Stationary stds of the estimator's AR(1) errors, `rho` their frame-to-frame correlation.

    `*_depth` is relative (the scale error ε), `*_image` px at 640 px wide (the rigs' focal
    convention), `*_transl` m per camera axis (x, y, z: an error independent of depth, the first
    world's only translation error), `*_rot` rad per axis, `hand_curl` per digit in closing-path
    units (0 open .. 1 closed), `hand_pca` per PCA coefficient. `root_joint` is the hand joint
    the estimate is expressed about: its ray carries the depth error and it pivots the rotation.
    """

    # Calibrated on Table 2's Initial Pose row only (before refinement; docs/datasets.md, "The simulated
    # estimator"; python -m bench.studies.estimator_fit): depth on the intersection volume, the digits'
    # and residual articulation on the PA joint error (split as the grasps' pose variance: 74 % along
    # the closing paths), the object's depth on ADD; image-plane errors and rotations as the first world's.
    rho: float = 0.9
    root_joint: int = MIDDLE_MCP
    hand_depth: float = 0.036
    hand_image: float = 5.6
    hand_transl: tuple[float, float, float] = (0.0, 0.0, 0.0)
    hand_rot: float = 0.08
    hand_curl: float = 0.151
    hand_pca: float = 0.095
    obj_depth: float = 0.030
    obj_image: float = 4.5
    obj_transl: tuple[float, float, float] = (0.0, 0.0, 0.0)
    obj_rot: float = 0.06

    def __post_init__(self) -> None:
        if not (isinstance(self.rho, (int, float)) and 0 <= self.rho < 1):
            raise ValueError(f"EstimatorNoise.rho must be in [0, 1), got {self.rho!r}")
        if not (isinstance(self.root_joint, int) and 0 <= self.root_joint < HAND_JOINTS):
            raise ValueError(f"EstimatorNoise.root_joint must be a joint index in 0..{HAND_JOINTS - 1}, got {self.root_joint!r}")
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in ("rho", "root_joint"):
                continue
            stds = value if isinstance(value, tuple) else (value,)
            if f.name.endswith("_transl") and len(stds) != 3:
                raise ValueError(f"EstimatorNoise.{f.name} needs 3 stds (x, y, z), got {value!r}")
            if not all(isinstance(s, (int, float)) and math.isfinite(s) and s >= 0 for s in stds):
                raise ValueError(f"EstimatorNoise.{f.name} must be finite stds >= 0, got {value!r}")


# The first world's estimator: isotropic camera-axis translation, rotation about the wrist, PCA noise
V1_ESTIMATOR = EstimatorNoise(
    root_joint=0,
    hand_depth=0.0,
    hand_image=0.0,
    hand_transl=(0.005, 0.005, 0.02),
    hand_curl=0.0,
    hand_pca=0.22,
    obj_depth=0.0,
    obj_image=0.0,
    obj_transl=(0.004, 0.004, 0.015),
)


def ar1(rng: np.random.Generator, frames: int, std: np.ndarray, rho: float) -> np.ndarray:
    """(frames, len(std)) AR(1) noise with stationary std `std` and lag-1 correlation `rho`."""
    out = np.zeros((frames, len(std)))
    out[0] = rng.standard_normal(len(std)) * std
    for t in range(1, frames):
        out[t] = rho * out[t - 1] + np.sqrt(1 - rho**2) * rng.standard_normal(len(std)) * std
    return out


@lru_cache(maxsize=4)
def closing_directions(ncomps: int) -> np.ndarray:
    """(5, ncomps) the change of the PCA pose coefficients per unit curl of each digit, on the grasp
    synthesis's closing path at its middle (curl 0.5, no spread, middle flexion ratio and opposition)."""
    components, _ = load_pose_pca()
    style = {k: torch.tensor(0.5 if k != "spread" else 0.0, dtype=torch.float64) for k in ("spread", "ratio", "opposition")}
    step = 0.05 * torch.eye(DIGITS, dtype=torch.float64)
    mid = torch.full((DIGITS, DIGITS), 0.5, dtype=torch.float64)
    d45 = ((closing_pose(mid + step, **style) - closing_pose(mid - step, **style)) / 0.1).numpy()
    return d45 @ components[:ncomps].T  # the components' rows are orthonormal


def _ray_shift(point: np.ndarray, image: np.ndarray, depth: np.ndarray, focal: float) -> np.ndarray:
    """(F, 3) translation error of roots `point` (F, 3, camera frame, m) from image-plane errors
    `image` (F, 2, px) and relative depth errors `depth` (F, 1): along the ray ε·point, across it (δu, δv)·Z/f."""
    lateral = np.concatenate([image * point[:, 2:] / focal, np.zeros((len(point), 1))], 1)
    return depth * point + lateral


Term = Callable[[tuple[float, ...]], np.ndarray]  # stds (k,) -> the sequence's AR(1) errors (F, k)


def _hand_estimate(noise: EstimatorNoise, term: Term, hands: list[HandParams], joints: np.ndarray, focal: float) -> list[HandParams]:
    """The initial hands for the true `hands` (F) and their joints (F, 21, 3)."""
    image, depth, transl = term((noise.hand_image,) * 2), term((noise.hand_depth,)), term(noise.hand_transl)
    rot, curl, pca = term((noise.hand_rot,) * 3), term((noise.hand_curl,) * DIGITS), term((noise.hand_pca,) * hands[0].ncomps)
    joints = np.asarray(joints, dtype=np.float64)
    root, wrist = joints[:, noise.root_joint], joints[:, 0]
    shift = _ray_shift(root, image, depth, focal)
    articulation = curl @ closing_directions(hands[0].ncomps)
    out = []
    for f, h in enumerate(hands):
        turn = Rotation.from_rotvec(rot[f])
        pivot = turn.apply(wrist[f] - root[f]) + root[f] - wrist[f]  # the model turns about the wrist: turn about the root
        orient = (turn * Rotation.from_rotvec(h.global_orient)).as_rotvec()
        out.append(replace(h, global_orient=orient, pose=h.pose + pca[f] + articulation[f], transl=h.transl + transl[f] + shift[f] + pivot))
    return out


def _object_estimate(noise: EstimatorNoise, term: Term, obj_pose: np.ndarray, focal: float) -> np.ndarray:
    """(F, 4, 4) the initial object poses for the true ones, turned about the object's origin."""
    image, depth, transl, rot = term((noise.obj_image,) * 2), term((noise.obj_depth,)), term(noise.obj_transl), term((noise.obj_rot,) * 3)
    centre = obj_pose[:, :3, 3]
    shift = _ray_shift(centre.astype(np.float64), image, depth, focal)
    turns = Rotation.from_rotvec(rot).as_matrix()
    return np.stack([rt_matrix(turns[f] @ obj_pose[f, :3, :3], centre[f] + transl[f] + shift[f]) for f in range(len(obj_pose))])


def draw_estimate(
    noise: EstimatorNoise, rng: np.random.Generator, hands: list[HandParams], joints: np.ndarray, obj_pose: np.ndarray, focal: float
) -> tuple[list[HandParams], np.ndarray]:
    """The estimator's initial hands (F `HandParams`) and object poses (F, 4, 4) for a sequence's true
    hands, their joints (F, 21, 3) and object poses (F, 4, 4), camera frame, m; `focal` px at 640 wide.
    Hand errors are drawn first, then the object's, each term in the order of `EstimatorNoise`'s fields."""
    if any(h.model != "synthetic" or not h.ncomps or h.flat_hand_mean for h in hands):
        raise ValueError("draw_estimate needs the synthetic hand in PCA coefficients on its mean pose (the video worlds' hand)")

    def term(std: tuple[float, ...]) -> np.ndarray:
        return ar1(rng, len(hands), np.asarray(std, dtype=np.float64), noise.rho) if any(std) else np.zeros((len(hands), len(std)))

    return _hand_estimate(noise, term, hands, joints, focal), _object_estimate(noise, term, obj_pose, focal)
