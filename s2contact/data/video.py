"""The embedded video worlds: HO-3D-like and DexYCB-like sequences of a hand holding an object.

Each sequence is one synthetic grasp (`s2contact.data.generate.label_grasps`) whose hand and object
move together in front of a camera along a smooth random trajectory; frames are rendered
(`s2contact.geometry.render`: RGB over a procedural background, hand/object mask, depth). Each frame also
carries the "initial pose estimates" of a simulated image-based estimator: its errors follow an
AR(1) process over the frames (temporally correlated) and are largest along the viewing ray (z),
the depth ambiguity of monocular estimates; hand and object errors are independent, which is what
makes initial hands float off or sink into objects.

- `synth_ho3d` (splits train / evaluation): HO-3D v2-like, the held-out YCB-like objects in train
  and the three shared ones in evaluation; the training split has no contact labels.
- `synth_dexycb` (splits s0_train / s0_test): other cameras (further, from above, another focal
  length) and table-top backgrounds, the three shared objects.

Sample frame: the camera frame, OpenCV convention (x right, y down, z forward), metres. Generated
per sequence on all cores into the cache (``$S2CONTACT_CACHE``), one folder of memory-mapped
``.npy`` arrays per sequence, each written atomically; a second run loads.
"""

from __future__ import annotations

import json
import logging
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field, replace
from functools import cached_property
from pathlib import Path

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from s2contact.data.estimator import EstimatorNoise, draw_estimate
from s2contact.data.generate import cache_root, config_key, label_grasps, pca_hand
from s2contact.data.grasp import INTENTS, GraspConfig
from s2contact.data.labels import ThermalConfig
from s2contact.data.registry import SampleDataset, register_dataset
from s2contact.data.sample import HAND, OBJECT, Camera, HandParams, Sample
from s2contact.data.transforms import reframe_hand, rt_matrix
from s2contact.data.world import DEFAULT_WORLD, WorldVariant, get_world
from s2contact.geometry.objects import ObjectMesh, list_objects, make_object
from s2contact.geometry.render import RenderConfig, join_meshes, render
from s2contact.util.io import generation_lock, may_generate, remove_stale_temporaries, write_dir_atomic
from s2contact.util.logs import progress
from s2contact.util.runtime import torch_threads
from s2contact.util.seeding import seed_for

HAND_NCOMPS = 15


log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Rig:
    """Camera and scene: focal length (px at 640 wide), object distance range (m), camera elevation
    range (rad, 0 = level), trajectory amplitudes, background style."""

    focal: float
    distance: tuple[float, float]
    elevation: tuple[float, float]
    motion: float = 0.04  # m, translation amplitude over a sequence
    turn: float = 0.5  # rad, rotation amplitude over a sequence
    background: str = "clutter"  # "clutter" (HO-3D-like) or "table" (DexYCB-like)


@dataclass(frozen=True)
class VideoProfile:
    """Sequences per split, frames per sequence and image size."""

    sequences: dict[str, int]
    frames: int
    width: int
    height: int


@dataclass(frozen=True)
class VideoWorld:
    name: str
    splits: dict[str, tuple[str, ...]]  # split -> objects
    labelled: tuple[str, ...]  # splits that carry contact labels
    rig: Rig
    profiles: dict[str, VideoProfile]
    noise: EstimatorNoise = field(default_factory=EstimatorNoise)


_SHARED = tuple(list_objects(shared=True))
WORLDS = {
    "ho3d": VideoWorld(
        "ho3d",
        {"train": tuple(list_objects("held_out")), "evaluation": _SHARED},
        ("evaluation",),
        Rig(focal=614.0, distance=(0.45, 0.65), elevation=(-0.3, 0.3), background="clutter"),
        {
            "smoke": VideoProfile({"train": 2, "evaluation": 3}, frames=2, width=64, height=48),
            "quick": VideoProfile({"train": 8, "evaluation": 6}, frames=6, width=128, height=96),
            "paper": VideoProfile({"train": 60, "evaluation": 15}, frames=40, width=320, height=240),
        },
    ),
    "dexycb": VideoWorld(
        "dexycb",
        {"s0_train": _SHARED, "s0_test": _SHARED},
        ("s0_train", "s0_test"),
        Rig(focal=640.0, distance=(0.6, 0.9), elevation=(0.5, 1.1), motion=0.06, background="table"),
        {
            "smoke": VideoProfile({"s0_train": 2, "s0_test": 3}, frames=2, width=64, height=48),
            "quick": VideoProfile({"s0_train": 6, "s0_test": 6}, frames=4, width=128, height=96),
            "paper": VideoProfile({"s0_train": 40, "s0_test": 15}, frames=30, width=320, height=240),
        },
    ),
}
_COLORS = {"hand": [(0.87, 0.68, 0.55), (0.72, 0.52, 0.4), (0.55, 0.38, 0.28), (0.93, 0.78, 0.68)]}
SEQUENCE_ARRAYS = (
    "image",
    "mask",
    "depth",
    "obj_pose",
    "init_obj_pose",
    "hand_params",
    "init_hand_params",
    "hand_verts",
    "hand_joints",
    "init_hand_verts",
    "init_hand_joints",
)


def _background(rng: np.random.Generator, style: str, h: int, w: int) -> np.ndarray:
    """(h, w, 3) float image: a few smooth random colour fields (clutter) or a lit table top."""
    y, x = np.mgrid[0:h, 0:w] / max(h, w)
    if style == "table":
        base = rng.uniform(0.35, 0.7, 3) * np.array([1.0, 0.85, 0.7])
        img = base * (0.7 + 0.5 * y[..., None]) + 0.03 * np.sin(2 * np.pi * (rng.uniform(8, 16) * x + rng.uniform(0, 1)))[..., None]
    else:
        img = np.full((h, w, 3), rng.uniform(0.2, 0.5))
        for _ in range(6):
            c, s = rng.uniform(0, 1, 2), rng.uniform(0.1, 0.4)
            img = img + rng.uniform(-0.35, 0.35, 3) * np.exp(-((x - c[0]) ** 2 + (y - c[1]) ** 2) / (2 * s * s))[..., None]
    return np.clip(img + rng.normal(0, 0.01, img.shape), 0, 1)


def _look_at(elevation: float, azimuth: float) -> np.ndarray:
    """Rotation (3, 3) turning world directions into a camera looking at the object from `elevation`."""
    return Rotation.from_euler("xy", [elevation, azimuth]).as_matrix()


def render_sequence(
    world: VideoWorld, profile: VideoProfile, split: str, index: int, seed: int, cfg: GraspConfig, thermal: ThermalConfig
) -> dict[str, np.ndarray] | None:
    """All arrays of one sequence (object contact labelled by `thermal`), or None when no grasp was found for it."""
    objects = world.splits[split]
    name = objects[index % len(objects)]
    participant = 1000 * (list(world.splits).index(split) + 1) + index  # disjoint hands per split
    intent = INTENTS[index % 2]
    arrays, _ = label_grasps((name, participant, [{"intent": intent, "repeat": 0}], seed_for(seed, world.name, split), cfg, thermal))
    if len(arrays["hand_params"]) == 0:
        return None
    rng = np.random.default_rng(seed_for(seed, world.name, split, index))
    hand = pca_hand()
    obj = make_object(name)
    F, rig, noise = profile.frames, world.rig, world.noise
    # trajectory: object (with the hand) in the camera frame
    view = _look_at(rng.uniform(*rig.elevation), rng.uniform(-np.pi, np.pi))
    start = Rotation.random(random_state=rng.integers(2**31)).as_matrix()
    t = np.linspace(0, 1, F)[:, None]
    phase = rng.uniform(0, 2 * np.pi, (2, 3))
    spin = rig.turn * np.sin(2 * np.pi * t * 0.5 + phase[0])
    centre = np.array([0.0, 0.0, rng.uniform(*rig.distance)]) + rig.motion * np.sin(2 * np.pi * t * 0.5 + phase[1]) * [1, 1, 0.5]
    obj_pose = np.stack([rt_matrix(view @ Rotation.from_rotvec(spin[f]).as_matrix() @ start, centre[f]) for f in range(F)])
    # the grasp in each frame, and the estimator's errors
    grasp = HandParams.from_row(arrays["hand_params"][0], "synthetic", HAND_NCOMPS, False)
    wrist = arrays["hand_joints"][0, 0]
    hand_params = [reframe_hand(grasp, obj_pose[f], wrist) for f in range(F)]
    with torch.no_grad():
        gt = hand(*HandParams.stack(hand_params))
        init_params, init_obj = draw_estimate(noise, rng, hand_params, gt.joints.numpy(), obj_pose, rig.focal)
        init = hand(*HandParams.stack(init_params))
        verts_o = torch.as_tensor(obj.mesh.vertices, dtype=torch.float32)
        R, c = torch.as_tensor(obj_pose[:, :3, :3], dtype=torch.float32), torch.as_tensor(obj_pose[:, :3, 3], dtype=torch.float32)
        obj_cam = verts_o @ R.transpose(1, 2) + c[:, None]
        v, f_, labels = join_meshes([(gt.vertices, hand.faces, HAND), (obj_cam, torch.as_tensor(obj.mesh.faces), OBJECT)])
        scale = profile.width / 640
        K = np.array([[rig.focal * scale, 0, profile.width / 2], [0, rig.focal * scale, profile.height / 2], [0, 0, 1]], dtype=np.float32)
        colors = torch.tensor([_COLORS["hand"][rng.integers(len(_COLORS["hand"]))], tuple(rng.uniform(0.2, 0.95, 3))], dtype=torch.float32)
        shot = render(v, f_, torch.as_tensor(K), profile.width, profile.height, labels, colors, RenderConfig())
    background = _background(rng, rig.background, profile.height, profile.width)
    rgb = torch.where(shot.mask[..., None] > 0, shot.rgb, torch.as_tensor(background, dtype=torch.float32)).numpy()
    image = np.clip(rgb + rng.normal(0, 0.01, rgb.shape), 0, 1)
    flat = lambda ps: np.stack([p.to_row() for p in ps])  # noqa: E731
    return {
        "image": (image * 255).round().astype(np.uint8),
        "mask": shot.mask.numpy(),
        "depth": shot.depth.numpy(),
        "obj_pose": obj_pose.astype(np.float32),
        "init_obj_pose": init_obj.astype(np.float32),
        "hand_params": flat(hand_params),
        "init_hand_params": flat(init_params),
        "hand_verts": gt.vertices.numpy(),
        "hand_joints": gt.joints.numpy(),
        "init_hand_verts": init.vertices.numpy(),
        "init_hand_joints": init.joints.numpy(),
        "obj_contact": arrays["obj_contact"].astype(np.float32),
        "hand_contact": arrays["hand_contact"][0].astype(np.float32),
        "K": K,
        "info": np.frombuffer(json.dumps({"object": name, "participant": participant, "intent": intent}).encode(), dtype=np.uint8),
    }


def _task(args: tuple[VideoWorld, VideoProfile, str, int, int, GraspConfig, ThermalConfig, str]) -> tuple[int, bool]:
    world, profile, split, index, seed, cfg, thermal, out = args
    with torch_threads(1):  # one per worker; restored when the serial path runs in the caller's process
        arrays = render_sequence(world, profile, split, index, seed, cfg, thermal)
    with write_dir_atomic(Path(out) / f"{index:05d}") as tmp:
        if arrays is None:
            (tmp / "FAILED").write_text("no grasp found for this sequence")
        else:
            for k, a in arrays.items():
                np.save(tmp / f"{k}.npy", a)
    return index, arrays is not None


def generate_video(
    world: VideoWorld,
    split: str,
    profile: str,
    seed: int = 0,
    cfg: GraspConfig = GraspConfig(),
    workers: int | None = None,
    root: Path | None = None,
    variant: WorldVariant = get_world(DEFAULT_WORLD),
) -> Path:
    """The folder of `split`'s sequences in world variant `variant` (its labels and estimator), generated
    (resuming finished ones) or loaded."""
    prof, world = world.profiles[profile], replace(world, noise=variant.estimator)
    payload = {"world": asdict(world) | {"profiles": None}, "profile": asdict(prof), "split": split, "seed": seed, "grasp": asdict(cfg)}
    payload |= variant.payload()
    folder = (root or cache_root()) / config_key(f"{world.name}-{split}", payload)
    count = prof.sequences[split]
    missing = lambda: [i for i in range(count) if not (folder / f"{i:05d}").is_dir()]  # noqa: E731
    if not missing():
        return folder
    may_generate(folder)
    with generation_lock(folder):  # one process renders; the others wait and load
        folder.mkdir(parents=True, exist_ok=True)
        for i in missing():  # what a render worker killed mid-sequence left (its arrays, not a sequence)
            remove_stale_temporaries(folder / f"{i:05d}")
        tasks = [(world, prof, split, i, seed, cfg, variant.thermal, str(folder)) for i in missing()]
        workers = min(workers or os.cpu_count() or 1, max(len(tasks), 1))
        with progress(total=count, initial=count - len(tasks), desc=f"rendering synth_{world.name} {split}", unit="seq") as bar:
            pool = ProcessPoolExecutor(workers) if workers > 1 else None
            try:
                for _ in pool.map(_task, tasks) if pool else map(_task, tasks):
                    bar.update(1)
            finally:
                if pool:
                    pool.shutdown()
    return folder


class VideoDataset(SampleDataset):
    """Frames of a generated video world split (see the module docstring)."""

    def __init__(self, folder: Path, world: VideoWorld, split: str):
        self.folder, self.world, self.split, self.name = folder, world, split, f"synth_{world.name}"
        self.sequences = sorted(p for p in folder.iterdir() if p.is_dir() and not p.name.startswith("."))
        self.failed = [p.name for p in self.sequences if (p / "FAILED").is_file()]
        if self.failed:
            log.warning(
                "%s %s: %d of %d sequences found no grasp and are left out: %s",
                self.name,
                split,
                len(self.failed),
                len(self.sequences),
                ", ".join(self.failed),
            )
        self.sequences = [p for p in self.sequences if not (p / "FAILED").is_file()]
        self.frames = [(s, f) for s in range(len(self.sequences)) for f in range(self._seq(s)["obj_pose"].shape[0])]

    def _seq(self, s: int) -> dict[str, np.ndarray]:
        return self._arrays[s]

    @cached_property
    def _arrays(self) -> list[dict[str, np.ndarray]]:
        names = (*SEQUENCE_ARRAYS, "obj_contact", "hand_contact", "K", "info")
        return [{k: np.load(p / f"{k}.npy", mmap_mode="r", allow_pickle=False) for k in names} for p in self.sequences]

    @cached_property
    def _object(self) -> dict[str, ObjectMesh]:
        return {n: make_object(n) for objs in self.world.splits.values() for n in objs}

    def __len__(self) -> int:
        return len(self.frames)

    def hidden_contact(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """The true contact of frame `index`, hand (778,) and object vertices (V,), also on a split
        without labels: the synthetic world knows it. For judging pseudo labels, never for training."""
        a = self._seq(self.frames[index][0])
        return np.asarray(a["hand_contact"], dtype=np.float32), np.asarray(a["obj_contact"], dtype=np.float32)

    def __getitem__(self, index: int) -> Sample:
        s, f = self.frames[index]
        a = self._seq(s)
        info = json.loads(bytes(a["info"]).decode())
        obj = self._object[info["object"]]
        pose = np.asarray(a["obj_pose"][f], dtype=np.float64)

        def params(key: str) -> HandParams:
            return HandParams.from_row(a[key][f], "synthetic", HAND_NCOMPS, False)

        labelled = self.split in self.world.labelled
        prof_w, prof_h = a["image"].shape[2], a["image"].shape[1]
        return Sample(
            object_name=obj.name,
            obj_verts=(obj.mesh.vertices @ pose[:3, :3].T + pose[:3, 3]).astype(np.float32),
            obj_faces=np.asarray(obj.mesh.faces, dtype=np.int64),
            obj_diameter=obj.diameter,
            obj_pose=pose.astype(np.float32),
            hand_verts=np.asarray(a["hand_verts"][f]),
            hand_joints=np.asarray(a["hand_joints"][f]),
            hand_params=params("hand_params"),
            obj_contact=np.asarray(a["obj_contact"]) if labelled else None,
            hand_contact=np.asarray(a["hand_contact"]) if labelled else None,
            init_hand_verts=np.asarray(a["init_hand_verts"][f]),
            init_hand_joints=np.asarray(a["init_hand_joints"][f]),
            init_hand_params=params("init_hand_params"),
            init_obj_pose=np.asarray(a["init_obj_pose"][f]),
            camera=Camera(np.asarray(a["K"]), prof_w, prof_h),
            image=np.asarray(a["image"][f]),
            mask=np.asarray(a["mask"][f]),
            depth=np.asarray(a["depth"][f]),
            meta={**info, "sequence": self.sequences[s].name, "frame": f, "id": f"{self.name}/{self.split}/{self.sequences[s].name}/{f}"},
        )


def _register(video: VideoWorld, summary: str) -> None:
    @register_dataset(f"synth_{video.name}", splits=tuple(video.splits), kind="synthetic", summary=summary, stands_in_for=video.name)
    def build(split: str, profile: str, root: Path | None, world: WorldVariant, seed: int = 0, workers: int | None = None) -> SampleDataset:
        folder = generate_video(video, split, profile, seed, workers=workers, root=root, variant=world)
        return VideoDataset(folder, replace(video, noise=world.estimator), split)


_register(
    WORLDS["ho3d"],
    "HO-3D v2-like videos: rendered frames, masks, depth, temporally correlated initial estimates; no contact labels in train",
)
_register(WORLDS["dexycb"], "DexYCB-like videos: other cameras and table-top backgrounds, the three shared objects")
