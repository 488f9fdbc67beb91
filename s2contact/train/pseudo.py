"""Pseudo labels of S2Contact: the teacher's contact map for an unlabelled frame plus the pose it
refines to, judged by the filters; exported to disk and loaded back as a dataset.

A pseudo label is the *pre-filter* contact map C̃ the teacher predicts on the frame's input (the
image-based estimates of hand and object) and the refined hand–object pose P̃_ref that
DiffContact (image-based settings) reaches from it. The object's per-vertex map gives each object
vertex the prediction of its nearest point among those the network saw. As a training `Sample`
(`PseudoLabel.to_sample`) the input stays the estimate (``init_*``, what the network sees at test
time), the contact maps are the targets, and the refined pose takes the place of the truth.

The folder format is `s2contact.data.pseudo_folder`'s; ``build_dataset("pseudo_labels", "train",
root=DIR)`` reads an export back.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch

from backbones.ops import knn
from s2contact.data.batch import BatchConfig
from s2contact.data.fingerprint import fingerprint
from s2contact.data.pseudo_folder import pseudo_meta, write_pseudo_folder
from s2contact.data.registry import SampleDataset
from s2contact.data.sample import HandParams, Sample
from s2contact.geometry.metrics import contact_prf, joint_error_mm
from s2contact.refine.diffcontact import RefineConfig
from s2contact.refine.pipeline import predict_and_refine
from s2contact.train.filters import FILTERS, FilterConfig, PoseCandidate, Verdict, filter_scores, verdict
from s2contact.util.logs import progress
from s2contact.util.seeding import seed_for

UNJUDGED = Verdict({}, ())  # a label's verdict before `PseudoLabel.rejudged`


@dataclass(frozen=True)
class PseudoLabel:
    """The teacher's label of one unlabelled frame and the filters' verdict on it."""

    source: Sample
    hand_contact: np.ndarray  # (778,) pre-filter contact map, hand
    obj_contact: np.ndarray  # (V,) pre-filter contact map, object vertices
    hand_params: HandParams  # refined
    hand_verts: np.ndarray  # (778, 3) refined
    hand_joints: np.ndarray  # (21, 3) refined
    obj_pose: np.ndarray  # (4, 4) refined object pose
    obj_verts: np.ndarray  # (V, 3) refined object vertices
    verdict: Verdict
    scores: dict[str, float] = field(default_factory=dict)  # every filter's score, enabled or not (`rejudged`)
    quality: dict[str, float] = field(default_factory=dict)  # against the truth the world knows (`label_quality`)

    def rejudged(self, filters: FilterConfig) -> PseudoLabel:
        """The same label with the verdict of `filters` (from its kept scores: no filter runs again)."""
        return replace(self, verdict=verdict(self.scores, filters))

    def to_sample(self) -> Sample:
        """The label as a training sample (see the module docstring)."""
        s = self.source
        init_params = s.init_hand_params or s.hand_params
        in_verts, in_joints = s.input_hand
        return Sample(
            object_name=s.object_name,
            obj_verts=self.obj_verts,
            obj_faces=s.obj_faces,
            obj_diameter=s.obj_diameter,
            obj_pose=self.obj_pose,
            hand_verts=self.hand_verts,
            hand_joints=self.hand_joints,
            hand_params=self.hand_params,
            obj_contact=self.obj_contact,
            hand_contact=self.hand_contact,
            init_hand_verts=in_verts,
            init_hand_joints=in_joints,
            init_hand_params=init_params,
            init_obj_pose=s.init_obj_pose if s.init_obj_pose is not None else s.obj_pose,
            meta=pseudo_meta(str(s.meta.get("id", s.object_name)), self.verdict.scores),
        )


@dataclass
class LabellingPass:
    """All candidates of one labelling pass, accepted or not."""

    labels: list[PseudoLabel]
    epoch: int
    filters: FilterConfig
    reused: bool = False  # read back from a kept pass (`KeptPasses`), not computed

    @property
    def accepted(self) -> list[PseudoLabel]:
        return [p for p in self.labels if p.verdict.accepted]

    def stats(self) -> dict[str, float]:
        """Candidates, accepted, acceptance rate and how many each enabled filter rejected; and the
        mean quality (`label_quality`) of the accepted and the rejected labels, and of the labels each
        filter passes and rejects, where there are any: does a filter keep the better labels?"""
        n, a = len(self.labels), len(self.accepted)
        out: dict[str, float] = {"pseudo_candidates": n, "pseudo_accepted": a, "acceptance_rate": a / n if n else 0.0}
        groups = {
            "accepted": [p for p in self.labels if p.verdict.accepted],
            "rejected": [p for p in self.labels if not p.verdict.accepted],
        }
        for f in FILTERS.values():
            if getattr(self.filters, f.enabled):
                rejected = [p for p in self.labels if f.name in p.verdict.rejected_by]
                out[f"rejected_{f.name}"] = len(rejected)
                groups[f"{f.name}_rejected"] = rejected
                groups[f"{f.name}_passed"] = [p for p in self.labels if f.name not in p.verdict.rejected_by]
        for group, labels in groups.items():
            for key in sorted({k for p in labels for k in p.quality}):
                values = [p.quality[key] for p in labels if key in p.quality]
                out[f"{group}_{key}"] = float(np.mean(values))
        return out


class KeptPasses(Protocol):
    """Where labelling passes are kept so that a pass is computed once for every stage that would
    compute the same one (`s2contact.train.kept_passes.PassStore`): Table 5's rows differ in their
    filters only, and their first pass starts from the same pre-trained teacher."""

    def label_once(
        self, key: Mapping[str, Any], unlabelled: SampleDataset, compute: Callable[[], list[PseudoLabel]]
    ) -> tuple[list[PseudoLabel], bool]:
        """The kept pass of `key` (labels in `unlabelled`'s order), or `compute()` kept; and whether
        it was kept before."""


def weights_digest(model: torch.nn.Module) -> str:
    """SHA-1 of a network's state (names, dtypes, shapes and bytes of every parameter and buffer)."""
    h = hashlib.sha1()
    for name, t in model.state_dict().items():
        t = t.detach().cpu().contiguous()
        h.update(f"{name}:{t.dtype}:{tuple(t.shape)};".encode())
        h.update(t.view(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    return h.hexdigest()


@dataclass(frozen=True)
class PassSettings:
    """What a labelling pass runs with besides its teacher and frames: the refinement, the filters,
    the teacher's input (`batch_cfg`), the frames per batch, the device, the seed and the epoch."""

    refine: RefineConfig
    filters: FilterConfig
    batch_cfg: BatchConfig
    batch_size: int
    device: torch.device
    seed: int
    epoch: int


def pass_key(teacher: torch.nn.Module, unlabelled: SampleDataset, settings: PassSettings) -> dict[str, Any]:
    """Everything a labelling pass's candidates depend on: the teacher's weights, the frames, the
    refinement, the teacher's input, the batching (restarts are drawn per batch), the device, the seed
    and epoch, and the filters' scoring options; not the thresholds or which filters are on (the
    verdict is taken from the kept scores)."""
    return {
        "teacher": weights_digest(teacher),
        "set": [unlabelled.name, unlabelled.split],
        "fingerprint": fingerprint(unlabelled),
        "refine": asdict(settings.refine),
        "batch": asdict(settings.batch_cfg),
        "batch_size": settings.batch_size,
        "device": settings.device.type,
        "seed": settings.seed,
        "epoch": settings.epoch,
        "ssim_crop": settings.filters.ssim_crop,
    }


@torch.no_grad()
def make_pseudo_labels(
    teacher: torch.nn.Module,
    unlabelled: SampleDataset,
    refine_cfg: RefineConfig,
    filters: FilterConfig,
    batch_cfg: BatchConfig,
    batch_size: int,
    device: torch.device,
    seed: int,
    epoch: int,
    kept: KeptPasses | None = None,
) -> LabellingPass:
    """Label every frame of `unlabelled` with `teacher` + refinement and judge each with the
    filters; deterministic in (seed, epoch). With `kept`, a pass already computed with the same
    teacher weights, frames and settings (`pass_key`) is read back and judged by `filters`."""
    teacher.eval()
    settings = PassSettings(refine_cfg, filters, batch_cfg, batch_size, device, seed, epoch)
    if kept is None:
        labels, reused = _label(teacher, unlabelled, settings), False
    else:
        labels, reused = kept.label_once(pass_key(teacher, unlabelled, settings), unlabelled, lambda: _label(teacher, unlabelled, settings))
    return LabellingPass([p.rejudged(filters) for p in labels], epoch, filters, reused)


def _label(teacher: torch.nn.Module, unlabelled: SampleDataset, settings: PassSettings) -> list[PseudoLabel]:
    """The pass itself: contact, refinement and every filter's score of each frame, not yet judged."""
    seed, epoch, device, batch_size = settings.seed, settings.epoch, settings.device, settings.batch_size
    g = torch.Generator().manual_seed(seed_for("pseudo", seed, epoch))
    labels: list[PseudoLabel] = []
    for start in progress(range(0, len(unlabelled), batch_size), desc=f"pseudo labels {unlabelled.name} {unlabelled.split}", leave=False):
        samples = [unlabelled[i] for i in range(start, min(start + batch_size, len(unlabelled)))]
        step = predict_and_refine(
            teacher, samples, settings.batch_cfg, settings.refine, device, g, seed_for("pseudo-network", seed, epoch, start)
        )
        r = step.result
        faces = step.hand.closed_faces.cpu().numpy()
        for b, s in enumerate(samples):
            verts_in = torch.as_tensor(s.input_obj_verts, device=device)
            nearest = knn(verts_in[None], step.batch.obj_points[b : b + 1], 1)[1][0, :, 0]
            obj_verts = r.move_object(b, verts_in).cpu().numpy()
            start_pose = s.init_obj_pose if s.init_obj_pose is not None else s.obj_pose
            params = s.init_hand_params or s.hand_params
            refined = params.moved(r.global_orient[b].cpu().numpy(), r.transl[b].cpu().numpy(), r.pose[b].cpu().numpy())
            hand_verts = r.vertices[b].cpu().numpy()
            scores = filter_scores(PoseCandidate(s, hand_verts, faces, obj_verts), settings.filters)
            labels.append(
                PseudoLabel(
                    source=s,
                    hand_contact=step.target_hand[b].cpu().numpy().astype(np.float32),
                    obj_contact=step.target_obj[b, nearest].cpu().numpy().astype(np.float32),
                    hand_params=refined,
                    hand_verts=hand_verts,
                    hand_joints=r.joints[b].cpu().numpy(),
                    obj_pose=(r.obj_transform[b].cpu().double().numpy() @ start_pose.astype(np.float64)).astype(np.float32),
                    obj_verts=obj_verts,
                    verdict=UNJUDGED,  # judged by the caller, from the scores
                    scores=scores,
                    quality=label_quality(
                        s,
                        unlabelled.hidden_contact(start + b) if hasattr(unlabelled, "hidden_contact") else None,
                        r.joints[b].cpu().numpy(),
                        step.target_hand[b].cpu().numpy(),
                        step.target_obj[b, nearest].cpu().numpy(),
                    ),
                )
            )
    return labels


def label_quality(
    s: Sample, truth: tuple[np.ndarray, np.ndarray] | None, joints: np.ndarray, hand_contact: np.ndarray, obj_contact: np.ndarray
) -> dict[str, float]:
    """How good one pseudo label of frame `s` is, where the truth is known: ``hand_mm`` (mean joint
    error of the refined hand, mm, unaligned) when the frame has its true hand, ``contact_f1`` (hand
    and object contact against the true contact `truth`, `s2contact.geometry.metrics.contact_prf`) when the
    dataset knows it (the synthetic worlds' `hidden_contact`)."""
    out: dict[str, float] = {}
    if s.hand_joints is not None:
        out["hand_mm"] = float(joint_error_mm(joints[None], s.hand_joints[None], aligned=False)[0])
    if truth is not None:
        out["contact_f1"] = float(contact_prf(np.concatenate([hand_contact, obj_contact]), np.concatenate(truth))[2])
    return out


def export_pseudo_labels(labels: LabellingPass, root: str | Path, source: dict[str, str]) -> Path:
    """Write the accepted labels of `labels` as a pseudo-label folder at `root` (atomically)."""
    header = {"source": source, "epoch": labels.epoch, "filters": asdict(labels.filters), "stats": labels.stats()}
    return write_pseudo_folder(root, [p.to_sample() for p in labels.accepted], header)


class LabellingPassDataset(SampleDataset):
    """Labels of one pass in memory as a dataset (the student's unlabelled stream)."""

    def __init__(self, labels: LabellingPass, source: SampleDataset):
        self.labels, self.name, self.split = labels, f"pseudo:{source.name}", source.split
        self.samples = [p.to_sample() for p in labels.labels]
        self.accepted = torch.tensor([p.verdict.accepted for p in labels.labels], dtype=torch.bool)

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, i: int) -> Sample:
        return self.samples[i]
