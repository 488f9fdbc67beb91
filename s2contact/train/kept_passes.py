"""Labelling passes kept on disk, so that stages which would compute the same pass compute it once.

Table 5's semi-supervised rows (w/ semi, w/o L_Cham, w/o L_SDF, w/o L_SSIM, the recalibrated
thresholds) differ only in their filters, and each starts from the same pre-trained model: their first
labelling pass refines the same frames with the same teacher, and only the verdicts differ. A pass
is kept with every filter's score of every candidate (`s2contact.train.pseudo.PseudoLabel.scores`),
so a stage with other thresholds or other filters switched off reads it back and judges it again
without refining or rendering anything.

Layout: ``<root>/<hash of the pass's key>.npz`` (`s2contact.train.pseudo.pass_key`), one array per
label field stacked over the frames (object arrays, whose length varies by object, concatenated with
offsets), the key's JSON stored inside and checked on reading. Read with ``allow_pickle=False``;
written atomically under the file's lock, so two workers that need one pass compute it once.
"""

from __future__ import annotations

import hashlib
import io
import json
import zipfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from s2contact.data.registry import SampleDataset
from s2contact.train.pseudo import UNJUDGED, PseudoLabel
from s2contact.util.io import generation_lock, write_bytes_atomic
from s2contact.util.safe_pickle import LoaderError

FORMAT = "s2contact-pass/1"
_STACKED = ("hand_contact", "hand_verts", "hand_joints", "obj_pose")  # the same shape in every frame
_RAGGED = ("obj_contact", "obj_verts")  # one row per object vertex
_PER_FRAME = (*_STACKED, "global_orient", "transl", "pose")  # one entry per label


class PassStore:
    """Labelling passes under `root` (`s2contact.train.pseudo.KeptPasses`)."""

    def __init__(self, root: Path):
        self.root = Path(root)

    def path(self, key: Mapping[str, Any]) -> Path:
        return self.root / f"{hashlib.sha1(_key_json(key).encode()).hexdigest()[:16]}.npz"

    def label_once(
        self, key: Mapping[str, Any], unlabelled: SampleDataset, compute: Callable[[], list[PseudoLabel]]
    ) -> tuple[list[PseudoLabel], bool]:
        """The kept pass of `key` read back over `unlabelled`'s frames, or `compute()` written first;
        and whether it was kept before."""
        path = self.path(key)
        with generation_lock(path):
            if path.is_file():
                return read_pass(path, key, unlabelled), True
            labels = compute()
            write_bytes_atomic(path, pass_bytes(labels, key))
            return labels, False


def _key_json(key: Mapping[str, Any]) -> str:
    return json.dumps(key, sort_keys=True)


def pass_bytes(labels: list[PseudoLabel], key: Mapping[str, Any]) -> bytes:
    """One pass as the bytes of an ``.npz`` file (uncompressed: the arrays are float noise)."""
    if not labels:
        raise ValueError("a labelling pass with no labels is not kept")
    filters = sorted(labels[0].scores)
    quality = sorted({k for p in labels for k in p.quality})
    arrays: dict[str, np.ndarray] = {
        "format": np.array(FORMAT),
        "key": np.array(_key_json(key)),
        "filters": np.array(filters),
        "quality_keys": np.array(quality),
        "scores": _table([[p.scores[f] for f in filters] for p in labels], len(filters)),
        "quality": _table([[p.quality.get(k, np.nan) for k in quality] for p in labels], len(quality)),
        "global_orient": np.stack([p.hand_params.global_orient for p in labels]),
        "transl": np.stack([p.hand_params.transl for p in labels]),
        "pose": np.stack([p.hand_params.pose for p in labels]),
        "offsets": np.cumsum([0] + [len(p.obj_verts) for p in labels]),
    }
    arrays |= {name: np.stack([getattr(p, name) for p in labels]) for name in _STACKED}
    arrays |= {name: np.concatenate([getattr(p, name) for p in labels]) for name in _RAGGED}
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


def _table(rows: list[list[float]], width: int) -> np.ndarray:
    """(frames, width) float64, also when `width` is 0."""
    return np.array(rows, dtype=np.float64).reshape(len(rows), width)


def read_pass(path: Path, key: Mapping[str, Any], unlabelled: SampleDataset) -> list[PseudoLabel]:
    """The labels kept in `path` with their frames from `unlabelled`; verdicts are empty until judged
    (`PseudoLabel.rejudged`). `LoaderError` naming the file when it is not the pass of `key` over
    these frames; a frame that cannot be read raises its own error, which names the frame's file."""
    n = len(unlabelled)
    a = _read_arrays(path, key, n)
    filters, quality, offsets = [str(f) for f in a["filters"]], [str(k) for k in a["quality_keys"]], a["offsets"]
    labels = []
    for i in range(n):
        s = unlabelled[i]
        lo, hi = int(offsets[i]), int(offsets[i + 1])
        if hi - lo != len(s.input_obj_verts):
            raise _corrupt(path, f"label {i} has {hi - lo} object vertices, its frame {len(s.input_obj_verts)}")
        params = s.init_hand_params or s.hand_params
        labels.append(
            PseudoLabel(
                source=s,
                hand_contact=a["hand_contact"][i],
                obj_contact=a["obj_contact"][lo:hi],
                hand_params=params.moved(a["global_orient"][i], a["transl"][i], a["pose"][i]),
                hand_verts=a["hand_verts"][i],
                hand_joints=a["hand_joints"][i],
                obj_pose=a["obj_pose"][i],
                obj_verts=a["obj_verts"][lo:hi],
                verdict=UNJUDGED,
                scores={f: float(v) for f, v in zip(filters, a["scores"][i], strict=True)},
                quality={k: float(v) for k, v in zip(quality, a["quality"][i], strict=True) if not np.isnan(v)},
            )
        )
    return labels


def _read_arrays(path: Path, key: Mapping[str, Any], frames: int) -> dict[str, np.ndarray]:
    """The arrays of the pass file `path`, checked to be the pass of `key` over `frames` frames with
    every field of every label."""
    try:
        with np.load(path, allow_pickle=False) as z:
            a = {name: z[name] for name in z.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as err:
        raise _corrupt(path, f"not a readable .npz ({err})") from None
    missing = sorted({"format", "key", "filters", "quality_keys", "scores", "quality", "offsets", *_PER_FRAME, *_RAGGED} - set(a))
    if missing:
        raise _corrupt(path, f"field(s) {', '.join(missing)} missing")
    if str(a["format"]) != FORMAT:
        raise _corrupt(path, f"format {str(a['format'])!r}, expected {FORMAT!r}")
    if str(a["key"]) != _key_json(key):
        raise _corrupt(path, "it holds another pass (its key differs)")
    offsets = a["offsets"]
    if offsets.ndim != 1 or len(offsets) != frames + 1 or offsets[0] != 0 or np.any(np.diff(offsets) < 0):
        raise _corrupt(path, f"{len(offsets) - 1} labels for the {frames} frames")
    short = [name for name in _PER_FRAME if len(a[name]) != frames] + [name for name in _RAGGED if len(a[name]) != offsets[-1]]
    widths = {"scores": len(a["filters"]), "quality": len(a["quality_keys"])}
    short += [name for name, width in widths.items() if a[name].shape != (frames, width)]
    if short:
        raise _corrupt(path, f"field(s) {', '.join(short)} do not hold one entry per label")
    return a


def _corrupt(path: Path, why: str) -> LoaderError:
    return LoaderError(f"corrupt labelling pass {path}: {why}; delete it to label again")
