"""The on-disk format of labelled grasps, shared by the synthetic ContactPose-like world (in the
cache) and users' own objects (`python -m s2contact.data.grasp`): ``build_dataset("folder", root=DIR)``.

Layout of DIR (``format: s2contact-grasps/1``); every array is a plain ``.npy`` (no pickle), opened
memory-mapped so that memory stays bounded however many grasps there are::

    index.json          objects {name: {mesh, diameter}}, hand {model, ncomps, flat_hand_mean},
                        grasps [{object, participant, intent}], splits {train: [ids], test: [ids]},
                        stats (grasp synthesis), config (what generated it)
    objects/<name>.ply  object mesh in its canonical frame (metres), the sample frame
    hand_params.npy     (G, 31) float32: global_orient 3 | pose (ncomps) | betas 10 | transl 3
    hand_verts.npy      (G, 778, 3)     hand_joints.npy (G, 21, 3)     hand_contact.npy (G, 778)
    obj_contact.npy     (ΣV,) per-vertex object contact of every grasp, concatenated
    obj_offsets.npy     (G + 1,) where grasp g's object contact starts and ends
    perturbed_<split>_<config hash>_seed<S>/  grasp.npy (N,) source grasp ids, params.npy (N, 31), verts.npy (N, 778, 3),
                        joints.npy (N, 21, 3): the Perturbed ContactPose protocol's inputs

A folder is written complete or not at all (built in a temporary sibling, then renamed).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
import torch

from s2contact.data.perturb import PerturbConfig, perturb_hand
from s2contact.data.registry import SampleDataset, register_dataset
from s2contact.data.sample import HandParams, Sample, split_params
from s2contact.geometry.objects import ObjectMesh, read_trimesh
from s2contact.hand import build_hand_model
from s2contact.util.io import generation_lock, may_generate, read_json_index, read_npy, remove_stale_temporaries, write_dir_atomic
from s2contact.util.safe_pickle import LoaderError

FORMAT = "s2contact-grasps/1"
ARRAYS = ("hand_params", "hand_verts", "hand_joints", "hand_contact", "obj_contact", "obj_offsets")


@dataclass
class GraspRecords:
    """Labelled grasps in memory, in the order of `meta` (one dict per grasp)."""

    meta: list[dict[str, str | int]]
    hand_params: np.ndarray  # (G, 31)
    hand_verts: np.ndarray
    hand_joints: np.ndarray
    hand_contact: np.ndarray
    obj_contact: list[np.ndarray]  # G arrays (V_object,)


def write_grasp_folder(
    root: str | Path,
    records: GraspRecords,
    objects: dict[str, ObjectMesh],
    splits: dict[str, list[int]],
    hand: dict[str, object],
    stats: dict[str, object],
    config: dict[str, object],
) -> Path:
    """Write `records` as a grasp folder at `root` (atomically: complete or absent)."""
    with write_dir_atomic(root) as tmp:
        (tmp / "objects").mkdir()
        for name, obj in objects.items():
            obj.mesh.export(tmp / "objects" / f"{name}.ply")
        sizes = [len(c) for c in records.obj_contact]
        arrays = {
            "hand_params": records.hand_params,
            "hand_verts": records.hand_verts,
            "hand_joints": records.hand_joints,
            "hand_contact": records.hand_contact,
            "obj_contact": np.concatenate(records.obj_contact) if sizes else np.zeros(0),
            "obj_offsets": np.concatenate([[0], np.cumsum(sizes)]),
        }
        for name, arr in arrays.items():
            np.save(tmp / f"{name}.npy", np.asarray(arr, dtype=np.int64 if name == "obj_offsets" else np.float32))
        index = {
            "format": FORMAT,
            "objects": {n: {"mesh": f"objects/{n}.ply", "diameter": o.diameter} for n, o in objects.items()},
            "hand": hand,
            "grasps": records.meta,
            "splits": splits,
            "stats": stats,
            "config": config,
        }
        (tmp / "index.json").write_text(json.dumps(index, indent=1, default=str))
    return Path(root)


def _check_index(index: dict, index_file: Path, root: Path) -> None:
    """index.json's fields of the types the folder's readers expect; each object's mesh a file inside
    the folder. LoaderError naming the file and the field."""

    def bad(field: str, want: str) -> LoaderError:
        value = json.dumps(index.get(field))
        return LoaderError(f"{index_file}: field {field!r} is {value[:60]}, expected {want}")

    if not isinstance(index["objects"], dict) or not index["objects"]:
        raise bad("objects", "an object {name: {mesh, diameter}}")
    for name, info in index["objects"].items():
        if not isinstance(info, dict) or not isinstance(info.get("mesh"), str) or isinstance(info.get("diameter"), bool):
            raise bad("objects", f"{{mesh: file name, diameter: number}} for {name!r}")
        if not isinstance(info["diameter"], (int, float)) or not 0 < info["diameter"] < 10:
            raise bad("objects", f"a diameter in metres (0..10) for {name!r}")
        mesh = (root / info["mesh"]).resolve()
        if not mesh.is_relative_to(root.resolve()) or not mesh.is_file():
            raise LoaderError(f"{index_file}: object {name!r} names mesh {info['mesh']!r}, which is not a file in {root}")
    hand = index["hand"]
    if not isinstance(hand, dict) or not {"model", "ncomps", "flat_hand_mean"} <= set(hand):
        raise bad("hand", "an object {model, ncomps, flat_hand_mean}")
    ncomps = hand["ncomps"]
    if ncomps is not None and (type(ncomps) is not int or not 1 <= ncomps <= 45):
        raise bad("hand", "ncomps a whole number 1..45 or null")
    if not isinstance(index["grasps"], list) or not all(isinstance(g, dict) for g in index["grasps"]):
        raise bad("grasps", "a list of objects")
    if not isinstance(index["splits"], dict) or not all(isinstance(v, list) for v in index["splits"].values()):
        raise bad("splits", "an object {split: [grasp ids]}")


class GraspFolder:
    """Read access to a grasp folder: the index, memory-mapped arrays, object meshes."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        index_file = self.root / "index.json"
        self.index = read_json_index(index_file, "not a grasp folder (no index.json); write one with `python -m s2contact.data.grasp`")
        for key in ("format", "objects", "hand", "grasps", "splits"):
            if key not in self.index:
                raise LoaderError(f"{index_file}: missing field {key!r}")
        if self.index["format"] != FORMAT:
            raise LoaderError(f"{index_file}: format {self.index['format']!r}, expected {FORMAT!r}")
        _check_index(self.index, index_file, self.root)
        self.arrays = {name: self._load(name) for name in ARRAYS}
        G = len(self.index["grasps"])
        hand = self.index["hand"]
        width = 3 + (hand["ncomps"] or 45) + 10 + 3
        for name, shape in (
            ("hand_params", (G, width)),
            ("hand_verts", (G, 778, 3)),
            ("hand_joints", (G, 21, 3)),
            ("hand_contact", (G, 778)),
            ("obj_offsets", (G + 1,)),
        ):
            if self.arrays[name].shape != shape:
                raise LoaderError(f"{self.root / (name + '.npy')}: shape {self.arrays[name].shape}, expected {shape}")
        for split, ids in self.index["splits"].items():
            bad = [i for i in ids if isinstance(i, bool) or not isinstance(i, int) or not 0 <= i < G]
            if bad:
                raise LoaderError(f"{index_file}: split {split!r} lists grasp ids {bad[:5]} outside 0..{G - 1}")
        unknown = sorted({g.get("object") for g in self.index["grasps"]} - set(self.index["objects"]), key=str)
        if unknown:
            raise LoaderError(f"{index_file}: grasps name objects {unknown} that the folder does not have")
        if self.arrays["obj_offsets"][-1] != len(self.arrays["obj_contact"]):
            raise LoaderError(
                f"{self.root / 'obj_offsets.npy'}: offsets end at {self.arrays['obj_offsets'][-1]}, "
                f"obj_contact has {len(self.arrays['obj_contact'])} values"
            )

    def _load(self, name: str, folder: Path | None = None) -> np.ndarray:
        return read_npy((folder or self.root) / f"{name}.npy", "grasp folder")

    @cached_property
    def hand_model(self) -> torch.nn.Module:
        h = self.index["hand"]
        return build_hand_model(**h)

    def object(self, name: str) -> ObjectMesh:
        return self._objects[name]

    @cached_property
    def _objects(self) -> dict[str, ObjectMesh]:
        out = {}
        for name, info in self.index["objects"].items():
            mesh = read_trimesh(self.root / info["mesh"], f"mesh file (object {name!r} of the grasp folder)")
            out[name] = ObjectMesh(name, mesh, float(info["diameter"]))
        return out

    def split(self, split: str) -> list[int]:
        try:
            return list(self.index["splits"][split])
        except KeyError:
            raise ValueError(f"{self.root}: no split {split!r}; it has {', '.join(self.index['splits'])}") from None

    def hand_params(self, g: int) -> HandParams:
        """Grasp `g`'s true hand, from its row of ``hand_params`` (orientation, pose, shape, translation)."""
        return HandParams.from_row(self.arrays["hand_params"][g], **self.index["hand"])

    def sample(self, g: int, **extra: object) -> Sample:
        meta = self.index["grasps"][g]
        obj = self.object(meta["object"])
        a, b = self.arrays["obj_offsets"][g], self.arrays["obj_offsets"][g + 1]
        verts = np.asarray(self.arrays["hand_verts"][g])
        if not np.isfinite(verts).all():
            raise LoaderError(f"{self.root / 'hand_verts.npy'}: grasp {g} has NaN or infinite vertices")
        return Sample(
            object_name=obj.name,
            obj_verts=np.asarray(obj.mesh.vertices, dtype=np.float32),
            obj_faces=np.asarray(obj.mesh.faces, dtype=np.int64),
            obj_diameter=obj.diameter,
            obj_pose=np.eye(4, dtype=np.float32),
            hand_verts=verts,
            hand_joints=np.asarray(self.arrays["hand_joints"][g]),
            hand_params=self.hand_params(g),
            obj_contact=np.asarray(self.arrays["obj_contact"][a:b]),
            hand_contact=np.asarray(self.arrays["hand_contact"][g]),
            meta={**meta, "id": f"grasp{g}"},
            **extra,
        )

    def perturbed_folder(self, split: str, cfg: PerturbConfig, seed: int) -> Path:
        """Where the split's perturbed inputs for `cfg` and `seed` live (keyed by a hash of `cfg`)."""
        key = hashlib.sha1(json.dumps(asdict(cfg), sort_keys=True).encode()).hexdigest()[:10]
        return self.root / f"perturbed_{split}_{key}_seed{seed}"

    def perturbed(self, split: str, cfg: PerturbConfig, seed: int) -> dict[str, np.ndarray]:
        """The split's perturbed inputs, written once into the folder (one process at a time: two
        torchrun ranks that both miss it wait for each other), then memory-mapped."""
        folder = self.perturbed_folder(split, cfg, seed)
        if not (folder / "joints.npy").is_file():
            may_generate(folder)
            with generation_lock(folder):
                if not (folder / "joints.npy").is_file():
                    remove_stale_temporaries(folder)
                    self._write_perturbed(folder, split, cfg, seed)
        return {name: self._load(name, folder) for name in ("grasp", "params", "verts", "joints")}

    def _write_perturbed(self, folder: Path, split: str, cfg: PerturbConfig, seed: int) -> None:
        ids = np.array(self.split(split), dtype=np.int64)
        h = self.index["hand"]
        width = h["ncomps"] or 45
        params = np.asarray(self.arrays["hand_params"][ids])
        go, pose, betas, transl = (torch.as_tensor(np.ascontiguousarray(a)) for a in split_params(params, width))
        g = torch.Generator().manual_seed(seed)
        protocol = "train" if split == "train" else "test"
        go_p, pose_p, transl_p = perturb_hand(go, pose, transl, protocol, cfg, g)
        n = cfg.per_train if protocol == "train" else cfg.per_test
        betas_p = betas.repeat_interleave(n, 0)
        verts, joints = [], []
        with torch.no_grad():
            for s in range(0, len(go_p), 1024):
                out = self.hand_model(go_p[s : s + 1024], pose_p[s : s + 1024], betas_p[s : s + 1024], transl_p[s : s + 1024])
                verts.append(out.vertices)
                joints.append(out.joints)
        arrays = {
            "grasp": np.repeat(ids, n),
            "params": torch.cat([go_p, pose_p, betas_p, transl_p], 1).numpy(),
            "verts": torch.cat(verts).numpy() if verts else np.zeros((0, 778, 3)),
            "joints": torch.cat(joints).numpy() if joints else np.zeros((0, 21, 3)),
        }
        with write_dir_atomic(folder) as tmp:
            for name, arr in arrays.items():
                np.save(tmp / f"{name}.npy", arr.astype(np.int64 if name == "grasp" else np.float32))


class GraspDataset(SampleDataset):
    """Grasps of a folder's split, unperturbed (the network sees the true hand)."""

    def __init__(self, folder: GraspFolder, split: str, name: str = "folder"):
        self.folder, self.split, self.name = folder, split, name
        self.ids = folder.split(split)

    def __len__(self) -> int:
        return len(self.ids)

    def __getitem__(self, index: int) -> Sample:
        return self.folder.sample(self.ids[index])


class PerturbedGraspDataset(SampleDataset):
    """Perturbed ContactPose protocol on a folder's split: each grasp `per_train` (train) or
    `per_test` (test) times, the network's input hand perturbed (`init_hand_*`)."""

    def __init__(self, folder: GraspFolder, split: str, cfg: PerturbConfig = PerturbConfig(), seed: int = 0, name: str = "folder"):
        self.folder, self.split, self.name = folder, split, name
        self.cfg = cfg
        self.data = folder.perturbed(split, cfg, seed)

    def __len__(self) -> int:
        return len(self.data["grasp"])

    def __getitem__(self, index: int) -> Sample:
        g = int(self.data["grasp"][index])
        sample = self.folder.sample(
            g,
            init_hand_verts=np.asarray(self.data["verts"][index]),
            init_hand_joints=np.asarray(self.data["joints"][index]),
            init_hand_params=HandParams.from_row(self.data["params"][index], **self.folder.index["hand"]),
        )
        return sample.replace(meta={**sample.meta, "id": f"grasp{g}-p{index}"})


@register_dataset(
    "folder",
    splits=("train", "test"),
    kind="real",
    summary="labelled grasps written by `python -m s2contact.data.grasp` (or any grasp folder)",
)
def _build_folder(split: str, profile: str, root: Path, perturbed: bool = False, seed: int = 0, **cfg: object) -> SampleDataset:
    folder = GraspFolder(root)
    if perturbed:
        return PerturbedGraspDataset(folder, split, PerturbConfig(**cfg), seed)
    if cfg:
        raise TypeError(f"unexpected options for an unperturbed folder dataset: {', '.join(cfg)}")
    return GraspDataset(folder, split)
