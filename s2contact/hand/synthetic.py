"""The embedded hand: an articulated right hand the project builds itself, with MANO's structure.

Why: MANO cannot ship (licence), yet every experiment must run out of the box with the same N as
MANO. This hand has MANO's counts (778 vertices; 1538 faces open at a 16-vertex wrist loop, closed
by 14 more; 16 joints in MANO's order + 5 fingertips), linear blend skinning over a smooth surface,
anatomical joint limits, 10 shape parameters and its own PCA pose space fitted on its grasp poses.

Canonical frame (metres): wrist joint at the origin, +Y towards the fingers, +Z out of the palm
(volar), +X towards the thumb (radial side). Each joint's 3 axis-angle values are expressed in its
anatomical frame: x = flexion axis (positive curls towards the palm), y = along the bone (twist),
z = abduction axis.

Surface construction (all quads split in two, one winding rule throughout): a 16-ring at the wrist,
a band to 32-rings up the palm, the top palm ring made of the four fingers' 8-vertex base rings
joined by web quads, finger tubes of 8-rings closed by a tip vertex, a thumb tube of 10-rings grown
from a hole in the radial side of the palm, and one vertex splitting the quad at the palm centre.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from s2contact.hand.base import HAND_FACES, HAND_VERTICES
from s2contact.hand.lbs import SkinnedHand

PARENTS = [-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14]  # MANO's kinematic tree
PCA_FILE = Path(__file__).with_name("synthetic_pca.npz")
PALM_ROWS = 6  # 32-vertex palm rings above the band: rows 0..PALM_ROWS, the last one the finger bases
FINGER_RING, THUMB_RING, PALM_RING, WRIST_RING = 8, 10, 32, 16
_HOLE = ((1, 1), (2, 1))  # (row, column) palm vertices removed for the thumb: a 10-vertex opening
_CENTRE_QUAD = (3, 7)  # palm quad split by a centre vertex (row, column), on the volar side


@dataclass(frozen=True)
class Finger:
    """One digit at rest: MANO joint ids (base, middle, end), base joint position, direction,
    bone lengths (the last one runs to the tip), ring radii (lateral w, volar h) at base and tip."""

    joints: tuple[int, int, int]
    base: tuple[float, float, float]
    direction: tuple[float, float, float]
    lengths: tuple[float, float, float]
    radius_base: tuple[float, float]
    radius_tip: tuple[float, float]
    rings: int


@dataclass(frozen=True)
class HandSpec:
    """Rest geometry of an adult right hand (about 18.5 cm long, 8.5 cm wide), betas = 0."""

    fingers: tuple[Finger, ...] = (  # index, middle, ring, little: radial to ulnar
        Finger((1, 2, 3), (0.029, 0.094, 0.0), (0.10, 1.0, 0.0), (0.040, 0.024, 0.022), (0.0092, 0.0085), (0.0074, 0.0066), 14),
        Finger((4, 5, 6), (0.010, 0.097, 0.0), (0.02, 1.0, 0.0), (0.045, 0.028, 0.023), (0.0094, 0.0088), (0.0076, 0.0068), 15),
        Finger((10, 11, 12), (-0.009, 0.092, 0.0), (-0.06, 1.0, 0.0), (0.042, 0.027, 0.022), (0.0090, 0.0083), (0.0072, 0.0064), 13),
        Finger((7, 8, 9), (-0.027, 0.083, 0.0), (-0.15, 1.0, 0.0), (0.033, 0.020, 0.020), (0.0080, 0.0074), (0.0064, 0.0057), 11),
    )
    thumb: Finger = Finger(
        (13, 14, 15), (0.021, 0.027, 0.004), (0.62, 0.70, 0.26), (0.046, 0.032, 0.027), (0.0125, 0.0110), (0.0092, 0.0080), 11
    )
    thumb_start: float = 0.024  # distance of the first thumb ring from the CMC joint
    wrist_radius: tuple[float, float] = (0.028, 0.017)
    palm_radius: tuple[float, float] = (0.040, 0.0165)  # lateral and volar half-extent of the mid palm
    palm_base_y: float = 0.014  # height of the first 32-ring
    knuckle_height: float = 0.0115  # volar/dorsal half-extent of the finger base rings
    superellipse: float = 2.6  # palm cross-section exponent (2 = ellipse, larger = boxier)
    blend: float = 0.006  # half-width of the skinning blend across each joint (m)


# What each of the 10 shape parameters does: a relative change per unit beta of a group of lengths.
SHAPE_DIRECTIONS = (
    "overall size",
    "palm width",
    "finger length",
    "finger thickness",
    "palm length",
    "thumb length",
    "palm thickness",
    "index/ring length ratio",
    "little finger length",
    "fingertip taper",
)
_SHAPE_STEP = (0.06, 0.05, 0.05, 0.06, 0.04, 0.06, 0.08, 0.03, 0.06, 0.06)


def _scale(t: tuple[float, ...], s: float | tuple[float, ...]) -> tuple[float, ...]:
    return tuple(a * b for a, b in zip(t, s if isinstance(s, tuple) else (s,) * len(t)))


def shaped_spec(betas: np.ndarray, spec: HandSpec = HandSpec()) -> HandSpec:
    """The rest geometry for shape parameters `betas` (10,) (each a relative change, SHAPE_DIRECTIONS)."""
    k = 1.0 + np.asarray(betas, dtype=np.float64) * np.asarray(_SHAPE_STEP)
    size, width, flen, thick, plen, tlen, pthick, ratio, little, taper = k.tolist()
    ratio_inv = 2.0 - ratio

    def finger(f: Finger, length: float, base_scale: tuple[float, float, float]) -> Finger:
        return replace(
            f,
            base=_scale(f.base, _scale(base_scale, size)),
            lengths=_scale(f.lengths, length * size),
            radius_base=_scale(f.radius_base, thick * size),
            radius_tip=_scale(f.radius_tip, thick * taper * size),
        )

    base = (width, plen, pthick)
    extra = (ratio, 1.0, ratio_inv, little)  # index, middle, ring, little
    fingers = tuple(finger(f, flen * e, base) for f, e in zip(spec.fingers, extra))
    thumb = finger(spec.thumb, tlen, base)
    return replace(
        spec,
        fingers=fingers,
        thumb=thumb,
        thumb_start=spec.thumb_start * size,
        wrist_radius=_scale(spec.wrist_radius, (width * size, pthick * size)),
        palm_radius=_scale(spec.palm_radius, (width * size, pthick * size)),
        palm_base_y=spec.palm_base_y * plen * size,
        knuckle_height=spec.knuckle_height * pthick * size,
        blend=spec.blend * size,
    )


# ------------------------------------------------------------------ topology (shape independent)
@dataclass(frozen=True)
class _Topology:
    faces: np.ndarray  # (1538, 3)
    wrist: np.ndarray  # (16,) vertex ids
    palm: np.ndarray  # (PALM_ROWS + 1, 32) vertex ids, -1 in the thumb hole
    centre: int
    fingers: tuple[np.ndarray, ...]  # per finger (rings, 8) ids above the base, then the tip id
    tips: tuple[int, ...]  # thumb, index, middle, ring, little (MANO's fingertip order)
    hole: np.ndarray  # (10,) palm vertices around the thumb opening, in tube order
    thumb: np.ndarray  # (rings, 10)


def _finger_base(i: int) -> np.ndarray:
    """Palm-ring columns of finger i's base ring, in ring order (volar radial -> ulnar, dorsal back)."""
    volar = [4 * i + k for k in range(4)]
    dorsal = [PALM_RING - 1 - (4 * i + 3 - k) for k in range(4)]
    return np.array(volar + dorsal)


def _tube(lo: np.ndarray, hi: np.ndarray) -> list[tuple[int, int, int]]:
    """Faces joining ring `lo` to ring `hi` (same length) or to a tip vertex (`hi` of length 1)."""
    n, out = len(lo), []
    for k in range(n):
        k1 = (k + 1) % n
        if len(hi) == 1:
            out.append((lo[k], hi[0], lo[k1]))
        else:
            out += [(lo[k], hi[k], lo[k1]), (lo[k1], hi[k], hi[k1])]
    return out


def _boundary_loop(faces: list[tuple[int, int, int]], vertices: set[int]) -> list[int]:
    """The loop of directed boundary edges of `faces` among `vertices`, in the faces' direction."""
    directed = {(a, b) for f in faces for a, b in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0]))}
    nxt = {a: b for a, b in directed if (b, a) not in directed and a in vertices and b in vertices}
    loop = [min(nxt)]
    while nxt[loop[-1]] != loop[0]:
        loop.append(nxt[loop[-1]])
    return loop


@functools.lru_cache(maxsize=1)
def _topology(finger_rings: tuple[int, ...], thumb_rings: int) -> _Topology:
    counter = iter(range(10**6))
    wrist = np.array([next(counter) for _ in range(WRIST_RING)])
    palm = np.array([[-1 if (r, m) in _HOLE else next(counter) for m in range(PALM_RING)] for r in range(PALM_ROWS + 1)])
    centre = next(counter)
    faces: list[tuple[int, int, int]] = []
    for k in range(WRIST_RING):  # band: 16 -> 32
        a, a1 = wrist[k], wrist[(k + 1) % WRIST_RING]
        b0, b1, b2 = palm[0, 2 * k], palm[0, 2 * k + 1], palm[0, (2 * k + 2) % PALM_RING]
        faces += [(a, b0, b1), (a, b1, a1), (a1, b1, b2)]
    for r in range(PALM_ROWS):
        for m in range(PALM_RING):
            m1 = (m + 1) % PALM_RING
            quad = palm[r, m], palm[r, m1], palm[r + 1, m1], palm[r + 1, m]  # lo, lo1, hi1, hi
            if min(quad) < 0:
                continue
            if (r, m) == _CENTRE_QUAD:
                lo, lo1, hi1, hi = quad
                faces += [(lo1, lo, centre), (lo, hi, centre), (hi, hi1, centre), (hi1, lo1, centre)]
            else:
                faces += _tube(np.array(quad[:2]), np.array([quad[3], quad[2]]))[:2]
    top = palm[PALM_ROWS]
    for i in range(3):  # webs between neighbouring fingers
        a, b = top[4 * i + 3], top[4 * i + 4]
        c, d = top[PALM_RING - 1 - (4 * i + 4)], top[PALM_RING - 1 - (4 * i + 3)]
        faces += [(b, a, d), (b, d, c)]
    hole_vertices = {int(palm[r, m]) for r in range(4) for m in range(3) if palm[r, m] >= 0}
    hole = np.array(_boundary_loop(faces, hole_vertices))
    fingers, tips = [], []
    for i, rings in enumerate(finger_rings):
        ids = np.array([[next(counter) for _ in range(FINGER_RING)] for _ in range(rings)])
        tip = next(counter)
        chain = [top[_finger_base(i)], *ids, np.array([tip])]
        for lo, hi in zip(chain[:-1], chain[1:]):
            faces += _tube(lo, hi)
        fingers.append(ids)
        tips.append(tip)
    thumb = np.array([[next(counter) for _ in range(THUMB_RING)] for _ in range(thumb_rings)])
    thumb_tip = next(counter)
    chain = [hole, *thumb, np.array([thumb_tip])]
    for lo, hi in zip(chain[:-1], chain[1:]):
        faces += _tube(lo, hi)
    n = next(counter)
    if n != HAND_VERTICES or len(faces) != HAND_FACES:
        raise AssertionError(f"synthetic hand topology has {n} vertices and {len(faces)} faces")
    return _Topology(np.array(faces, dtype=np.int64), wrist, palm, centre, tuple(fingers), (thumb_tip, *tips), hole, thumb)


# ------------------------------------------------------------------ geometry
def _frame(direction: tuple[float, float, float], volar: np.ndarray) -> np.ndarray:
    """Anatomical frame (3, 3), columns (flexion axis a, bone direction d, volar n), a × d = n."""
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    n = volar - (volar @ d) * d
    n = n / np.linalg.norm(n)
    return np.stack([np.cross(d, n), d, n], 1)


_THUMB_VOLAR = np.array([-0.75, 0.0, 0.66])  # the thumb's pad faces across the palm


def _frames(spec: HandSpec) -> list[np.ndarray]:
    frames = [np.eye(3)] * 16
    for f in spec.fingers:
        for j in f.joints:
            frames[j] = _frame(f.direction, np.array([0.0, 0.0, 1.0]))
    for j in spec.thumb.joints:
        frames[j] = _frame(spec.thumb.direction, _THUMB_VOLAR)
    return frames


def _joints(spec: HandSpec) -> np.ndarray:
    joints = np.zeros((16, 3))
    for f in (*spec.fingers, spec.thumb):
        d = np.asarray(f.direction) / np.linalg.norm(f.direction)
        for k, j in enumerate(f.joints):
            joints[j] = np.asarray(f.base) + sum(f.lengths[:k]) * d
    return joints


def _ring_profile(f: Finger, s: np.ndarray) -> np.ndarray:
    """(len(s), 2) lateral/volar radii at arc length s: linear taper, rounded over the last tip radius."""
    total = sum(f.lengths)
    t = np.clip(s / total, 0, 1)[:, None]
    radius = (1 - t) * np.asarray(f.radius_base) + t * np.asarray(f.radius_tip)
    cap = f.radius_tip[0]
    u = np.clip((s - (total - cap)) / cap, 0, 1)
    return radius * np.sqrt(1 - u**2)[:, None]


def _ring_arcs(f: Finger, start: float = 0.0) -> np.ndarray:
    """Arc lengths of the rings above the base, evenly spaced and denser over the rounded tip."""
    total = sum(f.lengths)
    u = np.arange(1, f.rings + 1) / (f.rings + 0.5)
    return start + (total - start) * np.sin(u * np.pi / 2) ** 0.8


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0, 1)
    return x * x * (3 - 2 * x)


def _chain_weights(s: np.ndarray, bounds: list[float], ids: list[int], blend: float) -> np.ndarray:
    """(len(s), 16) skinning weights along a chain: bone ids[i] owns s in [bounds[i-1], bounds[i]],
    blended smoothly over ±blend around each boundary."""
    w = np.zeros((len(s), 16))
    steps = [_smoothstep((s - b + blend) / (2 * blend)) for b in bounds]
    cumulative = [np.ones_like(s), *steps, np.zeros_like(s)]
    for i, j in enumerate(ids):
        w[:, j] += cumulative[i] - cumulative[i + 1]
    return w


def build_geometry(spec: HandSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray, _Topology]:
    """(vertices (778, 3), joints (16, 3), skinning weights (778, 16), topology) of a rest hand."""
    topo = _topology(tuple(f.rings for f in spec.fingers), spec.thumb.rings)
    V = np.zeros((HAND_VERTICES, 3))
    W = np.zeros((HAND_VERTICES, 16))
    joints = _joints(spec)
    frames = _frames(spec)
    theta = np.pi / FINGER_RING + 2 * np.pi * np.arange(FINGER_RING) / FINGER_RING
    circle = np.stack([np.cos(theta), np.sin(theta)], 1)
    # fingers: the base ring is the top palm row; s is the arc length from the base joint
    top = np.zeros((PALM_RING, 3))
    top_weight = np.zeros((PALM_RING, 16))
    for i, f in enumerate(spec.fingers):
        a, d, n = frames[f.joints[0]].T
        base = np.asarray(f.base)
        bounds = [0.0, f.lengths[0], f.lengths[0] + f.lengths[1]]
        ids = [0, *f.joints]
        ring0 = np.array([[f.radius_base[0], spec.knuckle_height]]) * circle
        top[_finger_base(i)] = base + ring0[:, :1] * a + ring0[:, 1:] * n
        top_weight[_finger_base(i)] = _chain_weights(np.zeros(1), bounds, ids, spec.blend)
        s = _ring_arcs(f)
        radii = _ring_profile(f, s)
        for ring, (sj, r) in zip(topo.fingers[i], zip(s, radii)):
            V[ring] = base + sj * d + r[0] * circle[:, :1] * a + r[1] * circle[:, 1:] * n
            W[ring] = _chain_weights(np.array([sj]), bounds, ids, spec.blend)
        tip = topo.tips[1 + i]
        V[tip] = base + sum(f.lengths) * d
        W[tip] = _chain_weights(np.array([sum(f.lengths)]), bounds, ids, spec.blend)
    # palm: rows from a rounded cross-section up to the finger bases
    xc = np.mean([f.base[0] for f in spec.fingers])
    half_width = (top[:, 0].max() - top[:, 0].min()) / 2
    u = np.clip((top[:, 0] - xc) / half_width, -1, 1)
    p = spec.superellipse
    v = np.sign(top[:, 2]) * (1 - np.abs(u) ** p) ** (1 / p)
    for r in range(PALM_ROWS + 1):
        t = r / PALM_ROWS
        y = (1 - t) * spec.palm_base_y + t * top[:, 1]
        widen = 0.85 + 0.15 * np.sin(np.pi * min(1.0, 0.5 + t))  # widest across the middle of the palm
        section = np.stack([xc + spec.palm_radius[0] * widen * u, y, spec.palm_radius[1] * v], 1)
        mix = t**2
        row = (1 - mix) * section + mix * top
        keep = topo.palm[r] >= 0
        V[topo.palm[r, keep]] = row[keep]
        W[topo.palm[r, keep]] = (1 - mix) * np.eye(16)[0] + mix * top_weight[keep] if r < PALM_ROWS else top_weight[keep]
    wrist_row = V[topo.palm[0, ::2]]
    V[topo.wrist] = np.stack(
        [
            xc + (wrist_row[:, 0] - xc) * spec.wrist_radius[0] / spec.palm_radius[0],
            np.zeros(WRIST_RING),
            wrist_row[:, 2] * spec.wrist_radius[1] / spec.palm_radius[1],
        ],
        1,
    )
    W[topo.wrist, 0] = 1.0
    r0, m0 = _CENTRE_QUAD
    quad = topo.palm[[r0, r0, r0 + 1, r0 + 1], [m0, m0 + 1, m0 + 1, m0]]
    V[topo.centre] = V[quad].mean(0) + np.array([0, 0, 0.001])
    W[topo.centre, 0] = 1.0
    _thumb(spec, topo, frames, V, W)
    joints[0] = (xc, 0.0, 0.0)
    return V, joints, W, topo


def _thumb(spec: HandSpec, topo: _Topology, frames: list[np.ndarray], V: np.ndarray, W: np.ndarray) -> None:
    """Place the thumb tube (from the palm opening) and skin it and the thenar palm to the thumb."""
    f = spec.thumb
    a, d, n = frames[f.joints[0]].T
    base = np.asarray(f.base)
    bounds = [spec.thumb_start * 0.5, f.lengths[0], f.lengths[0] + f.lengths[1]]
    ids = [0, *f.joints]
    hole = V[topo.hole] - base
    angle0 = np.arctan2(hole[0] @ n, hole[0] @ a)
    proj = np.stack([hole @ a, hole @ n], 1)
    area = np.sum(proj[:, 0] * np.roll(proj[:, 1], -1) - np.roll(proj[:, 0], -1) * proj[:, 1])
    theta = angle0 + np.sign(area) * 2 * np.pi * np.arange(THUMB_RING) / THUMB_RING
    circle = np.stack([np.cos(theta), np.sin(theta)], 1)
    s = _ring_arcs(f, spec.thumb_start)
    radii = _ring_profile(f, s)
    for ring, sj, r in zip(topo.thumb, s, radii):
        V[ring] = base + sj * d + r[0] * circle[:, :1] * a + r[1] * circle[:, 1:] * n
        W[ring] = _chain_weights(np.array([sj]), bounds, ids, spec.blend)
    tip = topo.tips[0]
    V[tip] = base + sum(f.lengths) * d
    W[tip] = _chain_weights(np.array([sum(f.lengths)]), bounds, ids, spec.blend)
    # the thenar eminence: palm vertices near the opening follow the thumb's first bone in part
    palm_ids = topo.palm[topo.palm >= 0]
    dist = np.linalg.norm(V[palm_ids] - V[topo.hole].mean(0), axis=1)
    share = 0.5 * (1 - _smoothstep(dist / 0.03))
    W[palm_ids] = W[palm_ids] * (1 - share[:, None])
    W[palm_ids, f.joints[0]] += share


# ------------------------------------------------------------------ joint limits and the model
def pose_limits() -> np.ndarray:
    """(45, 2) lower/upper bounds (rad) of the 15 finger joints' (flexion, twist, abduction), in
    MANO's joint order (index, middle, little, ring, thumb; base to tip)."""
    finger = [
        [(-0.35, 1.6), (-0.15, 0.15), (-0.35, 0.35)],
        [(0.0, 1.9), (-0.05, 0.05), (-0.05, 0.05)],
        [(0.0, 1.4), (-0.05, 0.05), (-0.05, 0.05)],
    ]
    thumb = [[(-0.6, 1.2), (-0.7, 0.7), (-0.8, 0.8)], [(-0.3, 1.0), (-0.2, 0.2), (-0.2, 0.2)], [(-0.3, 1.4), (-0.1, 0.1), (-0.1, 0.1)]]
    return np.array([lim for joint in [*finger * 4, *thumb] for lim in joint], dtype=np.float32)


@functools.lru_cache(maxsize=1)
def synthetic_hand_data() -> dict[str, np.ndarray]:
    """The hand as data in MANO's layout: template, linear shape directions (central differences of
    `shaped_spec` per beta), joints, weights, faces, tips, joint frames (all float64)."""
    V0, J0, W, topo = build_geometry(HandSpec())
    shapedirs, joint_shapedirs = np.zeros((HAND_VERTICES, 3, 10)), np.zeros((16, 3, 10))
    for k in range(10):
        e = np.eye(10)[k]
        Vp, Jp, _, _ = build_geometry(shaped_spec(e))
        Vm, Jm, _, _ = build_geometry(shaped_spec(-e))
        shapedirs[..., k], joint_shapedirs[..., k] = (Vp - Vm) / 2, (Jp - Jm) / 2
    return {
        "v_template": V0,
        "joint_template": J0,
        "shapedirs": shapedirs,
        "joint_shapedirs": joint_shapedirs,
        "weights": W,
        "faces": topo.faces,
        "tips": np.array(topo.tips),
        "joint_frames": np.stack(_frames(HandSpec())),
        "palm_centre": np.array(topo.centre),
        "parts": _parts(topo),
    }


PARTS = ("palm", "thumb", "index", "middle", "ring", "little")


def _parts(topo: _Topology) -> np.ndarray:
    """(778,) part id per vertex, indexing PARTS: the digits' tubes and tips, the rest is palm."""
    parts = np.zeros(HAND_VERTICES, dtype=np.int64)
    parts[topo.thumb.ravel()] = 1
    parts[topo.tips[0]] = 1
    for i, ring in enumerate(topo.fingers):
        parts[ring.ravel()] = 2 + i
        parts[topo.tips[1 + i]] = 2 + i
    return parts


def load_pose_pca(path: Path = PCA_FILE) -> tuple[np.ndarray, np.ndarray]:
    """(components (45, 45), mean (45,)) of the pose PCA fitted on the hand's grasps."""
    if not path.is_file():
        raise FileNotFoundError(
            f"{path}: the synthetic hand's pose PCA is missing; regenerate it with `python -m s2contact.data.grasp.fit_pca`"
        )
    import zipfile

    from s2contact.util.safe_pickle import LoaderError

    try:
        with np.load(path, allow_pickle=False) as z:
            components, mean = z["components"], z["mean"]
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as err:
        raise LoaderError(f"{path}: not a readable pose PCA ({err}); regenerate it with `python -m s2contact.data.grasp.fit_pca`") from err
    if components.shape != (45, 45) or mean.shape != (45,) or not (np.isfinite(components).all() and np.isfinite(mean).all()):
        raise LoaderError(
            f"{path}: the pose PCA must be finite (45, 45) components and a (45,) mean, got {components.shape} and {mean.shape}; "
            "regenerate it with `python -m s2contact.data.grasp.fit_pca`"
        )
    return components, mean


class SyntheticHand(SkinnedHand):
    """The embedded articulated hand behind the `HandModel` contract (see the module docstring).

    `ncomps` PCA coefficients of its grasp-pose space (15 as ContactOpt), or None for 45 axis-angle
    values; `flat_hand_mean=False` adds the mean grasp pose, like MANO's `hands_mean`.
    """

    limits: np.ndarray
    parts: torch.Tensor  # (778,) index into PARTS
    palm_centre: int  # vertex at the centre of the palm's volar side

    def __init__(self, ncomps: int | None = 15, flat_hand_mean: bool = False):
        data = synthetic_hand_data()
        if ncomps is None and flat_hand_mean:
            components, mean = np.eye(45), np.zeros(45)
        else:
            components, mean = load_pose_pca()
        super().__init__(
            v_template=data["v_template"],
            shapedirs=data["shapedirs"],
            joint_template=data["joint_template"],
            joint_shapedirs=data["joint_shapedirs"],
            weights=data["weights"],
            parents=PARENTS,
            faces=data["faces"],
            tips=tuple(int(t) for t in data["tips"]),
            components=components,
            pose_mean=np.zeros(45) if flat_hand_mean else mean,
            ncomps=ncomps,
            joint_frames=data["joint_frames"],
        )
        self.limits = pose_limits()
        self.register_buffer("parts", torch.as_tensor(data["parts"]))
        self.palm_centre = int(data["palm_centre"])
