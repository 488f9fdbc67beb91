"""The on-disk format of exported S2Contact pseudo labels, read back as a dataset.

Folder format (``format: s2contact-pseudo-labels/1``; plain ``.npy``, no pickle; written complete
or not at all)::

    index.json            source (dataset, split, profile), epoch, filters (config), hand
                          {model, ncomps, flat_hand_mean}, objects {name: {faces, diameter}},
                          labels [{id, source, object, scores {filter: value}}], stats
    objects/<k>.npy       (F, 3) int64 faces of object k (as named in index.json)
    hand_params.npy       (S, W) refined: global_orient 3 | pose | betas 10 | transl 3
    init_hand_params.npy  (S, W) the input estimate
    hand_verts.npy (S, 778, 3)  hand_joints.npy (S, 21, 3)  refined; init_hand_verts/joints.npy the input
    hand_contact.npy      (S, 778) pseudo hand contact in [0, 1]
    obj_pose.npy          (S, 4, 4) refined object pose; init_obj_pose.npy (S, 4, 4) the input
    obj_verts.npy         (ΣV, 3) refined object vertices, all labels concatenated
    obj_contact.npy       (ΣV,) pseudo object contact;  obj_offsets.npy (S + 1,) where each label's start

Only accepted labels are written; `stats` counts the candidates and each filter's rejections.
``build_dataset("pseudo_labels", "train", root=DIR)`` reads a folder back (`s2contact.train.pseudo`
writes them).
"""

from __future__ import annotations

import json
from functools import cached_property
from pathlib import Path

import numpy as np

from s2contact.data.registry import SampleDataset, register_dataset
from s2contact.data.sample import HandParams, Sample
from s2contact.util.io import read_json_index, read_npy, write_dir_atomic
from s2contact.util.safe_pickle import LoaderError

FORMAT = "s2contact-pseudo-labels/1"
_PER_LABEL = (
    "hand_params",
    "init_hand_params",
    "hand_verts",
    "hand_joints",
    "init_hand_verts",
    "init_hand_joints",
    "hand_contact",
    "obj_pose",
    "init_obj_pose",
)
_PER_VERTEX = ("obj_verts", "obj_contact")


def pseudo_meta(source_id: str, scores: dict[str, float]) -> dict[str, str | int | float]:
    """A pseudo label's `Sample.meta`: its id, the frame it came from, the filters' scores."""
    return {"id": f"pseudo/{source_id}", "source": source_id, **{f"score_{k}": float(v) for k, v in scores.items()}}


def write_pseudo_folder(root: str | Path, samples: list[Sample], header: dict[str, object]) -> Path:
    """Write pseudo-labelled `samples` (`PseudoLabel.to_sample()`s) at `root`, atomically; `header`
    (source, epoch, filters, stats) goes into index.json."""
    with write_dir_atomic(root) as tmp:
        (tmp / "objects").mkdir()
        objects: dict[str, dict[str, object]] = {}
        for s in samples:
            if s.object_name not in objects:
                file = f"objects/{len(objects)}.npy"
                np.save(tmp / file, s.obj_faces)
                objects[s.object_name] = {"faces": file, "diameter": s.obj_diameter}
        columns = {
            "hand_params": lambda s: s.hand_params.to_row(),
            "init_hand_params": lambda s: s.init_hand_params.to_row(),
            **{k: (lambda s, k=k: getattr(s, k)) for k in _PER_LABEL if not k.endswith("_params")},
        }
        for name, get in columns.items():
            np.save(tmp / f"{name}.npy", np.stack([get(s) for s in samples]).astype(np.float32) if samples else np.zeros(0, np.float32))
        for name in _PER_VERTEX:
            np.save(tmp / f"{name}.npy", np.concatenate([getattr(s, name) for s in samples]) if samples else np.zeros(0, np.float32))
        np.save(tmp / "obj_offsets.npy", np.concatenate([[0], np.cumsum([len(s.obj_verts) for s in samples])]).astype(np.int64))
        p = samples[0].hand_params if samples else None
        index = {
            "format": FORMAT,
            **header,
            "hand": p.model_config() if p else None,
            "objects": objects,
            "labels": [
                {
                    "id": s.meta["id"],
                    "source": s.meta["source"],
                    "object": s.object_name,
                    "scores": {k[len("score_") :]: v for k, v in s.meta.items() if k.startswith("score_")},
                }
                for s in samples
            ],
        }
        (tmp / "index.json").write_text(json.dumps(index, indent=1))
    return Path(root)


class PseudoLabelFolder(SampleDataset):
    """The pseudo labels of a folder written by `write_pseudo_folder`, as the `Sample`s written."""

    def __init__(self, root: str | Path):
        self.root, self.name, self.split = Path(root), "pseudo_labels", "train"
        index_file = self.root / "index.json"
        self.index = read_json_index(index_file, "not a pseudo-label folder (no index.json)")
        if self.index.get("format") != FORMAT:
            raise LoaderError(f"{index_file}: format {self.index.get('format')!r}, expected {FORMAT!r}")
        labels, objects = self.index.get("labels"), self.index.get("objects")
        if not isinstance(labels, list) or not all(isinstance(x, dict) and {"id", "source", "object", "scores"} <= set(x) for x in labels):
            raise LoaderError(f"{index_file}: field 'labels' is not a list of {{id, source, object, scores}} objects")
        if not isinstance(objects, dict) or not all(isinstance(o, dict) and isinstance(o.get("faces"), str) for o in objects.values()):
            raise LoaderError(f"{index_file}: field 'objects' is not an object {{name: {{faces, diameter}}}}")
        missing = sorted({x["object"] for x in labels} - set(objects), key=str)
        if missing:
            raise LoaderError(f"{index_file}: labels name objects {missing} that field 'objects' does not have")
        for name, o in objects.items():
            faces = (self.root / o["faces"]).resolve()
            if not faces.is_relative_to(self.root.resolve()) or not faces.is_file():
                raise LoaderError(f"{index_file}: object {name!r} names faces {o['faces']!r}, which is not a file in {self.root}")
        self.arrays = {}
        for name in (*_PER_LABEL, *_PER_VERTEX, "obj_offsets"):
            self.arrays[name] = read_npy(self.root / f"{name}.npy", "pseudo-label folder")
        S = len(self.index["labels"])
        offsets = np.asarray(self.arrays["obj_offsets"])
        if offsets.ndim != 1 or len(offsets) == 0 or offsets[0] != 0 or (np.diff(offsets) < 0).any():
            raise LoaderError(f"{self.root / 'obj_offsets.npy'}: offsets must start at 0 and never decrease")
        vertices = int(self.arrays["obj_offsets"][-1])
        for name, arr in self.arrays.items():
            want = S + 1 if name == "obj_offsets" else vertices if name in _PER_VERTEX else S
            if len(arr) != want:
                raise LoaderError(f"{self.root / (name + '.npy')}: {len(arr)} rows, expected {want} for {S} labels")

    @cached_property
    def _faces(self) -> dict[str, np.ndarray]:
        return {n: read_npy(self.root / o["faces"], "pseudo-label folder", mmap=False) for n, o in self.index["objects"].items()}

    def __len__(self) -> int:
        return len(self.index["labels"])

    def _params(self, name: str, i: int) -> HandParams:
        return HandParams.from_row(self.arrays[name][i], **self.index["hand"])

    def __getitem__(self, i: int) -> Sample:
        if not 0 <= i < len(self):
            raise IndexError(f"{self.root}: label {i} of {len(self)}")
        info, a = self.index["labels"][i], self.arrays
        lo, hi = int(a["obj_offsets"][i]), int(a["obj_offsets"][i + 1])
        row = {k: np.asarray(a[k][i]) for k in _PER_LABEL if not k.endswith("_params")}
        return Sample(
            object_name=info["object"],
            obj_verts=np.asarray(a["obj_verts"][lo:hi]),
            obj_faces=self._faces[info["object"]],
            obj_diameter=float(self.index["objects"][info["object"]]["diameter"]),
            obj_contact=np.asarray(a["obj_contact"][lo:hi]),
            hand_params=self._params("hand_params", i),
            init_hand_params=self._params("init_hand_params", i),
            meta=pseudo_meta(info["source"], info["scores"]),
            **row,
        )


@register_dataset(
    "pseudo_labels", splits=("train",), kind="real", summary="accepted S2Contact pseudo labels exported by the semi-supervised stage"
)
def _build_pseudo(split: str, profile: str, root: Path) -> SampleDataset:
    return PseudoLabelFolder(root)
