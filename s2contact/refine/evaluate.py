"""Evaluate a contact model the way the paper does: predict contact, refine the input hand with
DiffContact towards it, and measure the refined hand against the truth.

Hand errors are reported after Procrustes alignment (the paper's convention, `joint_mm`,
`mesh_mm`) and without (ContactOpt's, `*_unaligned_mm`); the same for the input hand before
refinement (`before_*`). The predicted contact itself is scored against the labels (bin accuracy,
precision/recall/F1 at contact >= 0.5) where the dataset has labels.

With `hand_object_metrics` (the image-based tables, where the object pose is an estimate and may
be refined too) it adds, before and after refinement: object ADD-0.1D per object
(``add_<object>``, %) and their mean over objects (``add_avg``, as the paper's "avg"), contact
coverage (%) and the intersection volume of the closed hand with the object (cm³, mean and its
spread over samples, ``intersection_cm3_sample_std``).

A long evaluation can be resumed: with a `resume` file, the values so far, the random generator's
state and the seconds spent are kept there after every batch (atomically), and a later call with
the same file goes on from the next batch with the same draws, so its result equals an
uninterrupted evaluation's.
"""

from __future__ import annotations

import base64
import json
import logging
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import trimesh

from s2contact.data.batch import BatchConfig
from s2contact.data.registry import SampleDataset
from s2contact.data.sample import Sample
from s2contact.geometry.contact import contact_to_class
from s2contact.geometry.metrics import add_01d, contact_coverage, contact_prf, intersection_volume, joint_error_mm, mesh_error_mm
from s2contact.refine.diffcontact import RefineConfig
from s2contact.refine.pipeline import predict_and_refine
from s2contact.util.io import write_text_atomic
from s2contact.util.logs import progress
from s2contact.util.seeding import seed_for

log = logging.getLogger(__name__)
PARTIAL_FORMAT = "s2contact-eval-partial/1"


@dataclass(frozen=True)
class EvalConfig:
    """Batch size, the refinement settings and the network input at test time (ContactOpt turns
    the frame randomly at test time too)."""

    batch_size: int = 16
    refine: RefineConfig = field(default_factory=RefineConfig)
    obj_points: int = 2048
    random_rotation: bool = True
    hand_object_metrics: bool = False  # ADD-0.1D, coverage, intersection volume (slower: meshes)

    def batch_config(self) -> BatchConfig:
        """The network input at test time: no object jitter."""
        return BatchConfig.of(self.obj_points, self.random_rotation)


@dataclass
class Evaluation:
    """Mean metrics over a test set and the values behind them, per sample in the set's order
    (`ids`: each sample's ``meta["id"]``; NaN where a metric does not apply, e.g. the ADD of
    another object): what paired comparisons and bootstrap intervals need (`bench.report.claims`)."""

    metrics: dict[str, float]
    per_sample: dict[str, np.ndarray]  # metric -> (N,) float64
    ids: list[str]
    seconds: float = 0.0  # the batches' wall time, with the part an interrupted call kept (`resume`)


@dataclass
class _Progress:
    """An evaluation part-way: the next batch's first sample, the values so far, the generator
    state before that batch and the seconds spent; `check` says what it is an evaluation of."""

    check: dict[str, Any]
    next: int = 0
    ids: list[str] = field(default_factory=list)
    rows: dict[str, dict[int, float]] = field(default_factory=dict)  # metric -> sample index -> value
    seconds: float = 0.0

    def save(self, path: Path, g: torch.Generator) -> None:
        state = base64.b64encode(g.get_state().numpy().tobytes()).decode()
        rows = {k: [[i, x] for i, x in v.items()] for k, v in self.rows.items()}
        data = {"format": PARTIAL_FORMAT, "check": self.check, "next": self.next, "ids": self.ids, "rows": rows}
        write_text_atomic(path, json.dumps(data | {"seconds": self.seconds, "generator": state}))

    @classmethod
    def load(cls, path: Path | None, check: dict[str, Any], g: torch.Generator) -> _Progress:
        """The progress kept at `path` with `g` set to its state, or a fresh start (no file, or one
        that is unreadable or of another evaluation: said in the log, since only time is lost)."""
        if path is None or not path.is_file():
            return cls(check)
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
            if data.get("format") != PARTIAL_FORMAT or data.get("check") != check:
                raise ValueError("it is of another evaluation")
            rows = {k: {int(i): float(x) for i, x in v} for k, v in data["rows"].items()}
            kept = cls(check, int(data["next"]), [str(i) for i in data["ids"]], rows, float(data["seconds"]))
            g.set_state(torch.frombuffer(bytearray(base64.b64decode(data["generator"])), dtype=torch.uint8))
        except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError, RuntimeError) as err:
            log.warning("%s: evaluating from the start (the kept progress cannot be used: %s)", path, err)
            return cls(check)
        log.info("%s: resuming the evaluation at sample %d of %d", path, kept.next, check["samples"])
        return kept


@torch.no_grad()
def evaluate(
    model: torch.nn.Module | None, dataset: SampleDataset, cfg: EvalConfig, device: torch.device, seed: int = 0, resume: Path | None = None
) -> Evaluation:
    """Metrics of `model` + refinement over `dataset`, mean and per sample (deterministic in `seed`);
    `model=None` refines towards the true contact (the oracle, `s2contact.refine.pipeline.oracle_targets`).
    `resume`: where the progress is kept batch by batch and read back on a later call (the caller
    names a file per network, set and settings; it is left in place, for the caller to delete)."""
    if model is not None:
        model.eval().to(device)
    g = torch.Generator().manual_seed(seed_for("eval", seed))
    batch_cfg = cfg.batch_config()
    check = {"set": [dataset.name, dataset.split], "samples": len(dataset), "seed": seed, "eval": json.loads(json.dumps(asdict(cfg)))}
    kept = _Progress.load(resume, check, g)
    rows, ids = kept.rows, kept.ids  # metric -> sample index -> value, in sample order; the samples' ids
    starts = range(kept.next, len(dataset), cfg.batch_size)
    for start in progress(starts, desc=f"evaluating {dataset.name} {dataset.split}", leave=False):
        t0 = time.perf_counter()
        samples = [dataset[i] for i in range(start, min(start + cfg.batch_size, len(dataset)))]
        ids += [str(s.meta.get("id", start + b)) for b, s in enumerate(samples)]

        def add(k: str, v: object, first: int = start) -> None:
            """Values of consecutive samples from index `first` (one value: that sample's)."""
            for i, x in enumerate(np.atleast_1d(np.asarray(v, dtype=np.float64))):
                rows.setdefault(k, {})[first + i] = float(x)

        step = predict_and_refine(model, samples, batch_cfg, cfg.refine, device, g, seed_for("eval-network", seed, start))
        batch, hand, result = step.batch, step.hand, step.result
        target_hand, target_obj = step.target_hand, step.target_obj
        if all(s.hand_joints is not None for s in samples):
            gt_j = np.stack([s.hand_joints for s in samples])
            gt_v = np.stack([s.hand_verts for s in samples])
            in_j = np.stack([s.input_hand[1] for s in samples])
            in_v = np.stack([s.input_hand[0] for s in samples])
            out_j, out_v = result.joints.cpu().numpy(), result.vertices.cpu().numpy()
            for aligned, suffix in ((True, ""), (False, "_unaligned")):
                add(f"joint{suffix}_mm", joint_error_mm(out_j, gt_j, aligned))
                add(f"mesh{suffix}_mm", mesh_error_mm(out_v, gt_v, aligned))
                add(f"before_joint{suffix}_mm", joint_error_mm(in_j, gt_j, aligned))
                add(f"before_mesh{suffix}_mm", mesh_error_mm(in_v, gt_v, aligned))
        if batch.hand_contact is not None:
            pred = torch.cat([target_hand, target_obj], 1).cpu()
            true = torch.cat([batch.hand_contact, batch.obj_contact], 1).cpu()
            add("contact_bin_accuracy", (contact_to_class(pred) == contact_to_class(true)).double().mean(1).numpy())
            for b, (p, t) in enumerate(zip(pred.numpy(), true.numpy())):
                precision, recall, f1 = contact_prf(p, t)
                add("contact_precision", precision, start + b)
                add("contact_recall", recall, start + b)
                add("contact_f1", f1, start + b)
        add("refine_loss", result.loss.cpu().numpy())
        if cfg.hand_object_metrics:
            faces = hand.closed_faces.cpu().numpy()
            out_v, in_v = result.vertices.cpu().numpy(), np.stack([s.input_hand[0] for s in samples])
            for b, s in enumerate(samples):
                refined_obj = result.move_object(b, torch.as_tensor(s.input_obj_verts, device=device)).cpu().numpy()
                for prefix, hand_v, obj_v in (("", out_v[b], refined_obj), ("before_", in_v[b], s.input_obj_verts)):
                    for k, v in _hand_object_scores(s, hand_v, faces, obj_v).items():
                        add(f"{prefix}{k}", v, start + b)
        kept.next, kept.seconds = start + len(samples), kept.seconds + time.perf_counter() - t0
        if resume is not None:
            kept.save(resume, g)
    metrics = {k: float(np.mean(list(v.values()))) for k, v in rows.items()}
    for prefix in ("", "before_") if cfg.hand_object_metrics else ():
        per_object = [v for k, v in metrics.items() if k.startswith(f"{prefix}add_")]
        metrics[f"{prefix}add_avg"] = float(np.mean(per_object))
        metrics[f"{prefix}intersection_cm3_sample_std"] = float(np.std(list(rows[f"{prefix}intersection_cm3"].values())))
    per_sample = {k: np.array([v.get(i, np.nan) for i in range(len(ids))]) for k, v in rows.items()}
    return Evaluation(metrics, per_sample, ids, kept.seconds)


def _hand_object_scores(s: Sample, hand_verts: np.ndarray, hand_faces: np.ndarray, obj_verts: np.ndarray) -> dict[str, float]:
    """ADD-0.1D of the object (keyed by its name), coverage and intersection of one hand-object pair."""
    obj = trimesh.Trimesh(obj_verts, s.obj_faces, process=False)
    hand = trimesh.Trimesh(hand_verts, hand_faces, process=False)
    return {
        f"add_{s.object_name}": add_01d(obj_verts[None], s.obj_verts[None], s.obj_diameter),
        "coverage": contact_coverage(hand_verts, obj),
        "intersection_cm3": intersection_volume(hand, obj),
    }
