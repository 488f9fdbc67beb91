"""The semi-supervised stage of S2Contact: an EMA teacher, pseudo labels, the contact-consistency
loss, as one `Objective` of the trainer (`s2contact.train.trainer.Trainer`).

After pre-training on the labelled set, the model is cloned: the trainer's model is the learnable
student, `EMATeacher` holds the teacher (θ_t ← α θ_t + (1 − α) θ_s after every student step,
buffers copied). At the start of every epoch the teacher labels the whole unlabelled set
(`s2contact.train.pseudo.make_pseudo_labels`: contact, image-based refinement, filters) and the accepted
labels are exported. Each step then adds, to the supervised loss of a labelled batch, a batch of
unlabelled frames: the student sees them under a random transformation T (flip, rotation,
scaling) and is trained

    L = L_sup + w_unsup · L_unsup + λ_c · L_cont

with L_unsup the class-weighted NLL of the student's prediction against the accepted pseudo
labels of the batch (contact is per point, so T leaves the targets unchanged) and L_cont the
contact-consistency loss: the L1 distance between the student's per-point bin distribution on
T(x) and the teacher's on x, averaged over points (the points are the same, so "the same
transformation" applied to the teacher's map is the identity on it). The paper names both contact
losses binary cross-entropy; here they are the supervised stage's 10-bin NLL, so the two stages
optimise the same quantity.
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import torch
import torch.nn.functional as F

from s2contact.data.batch import BatchConfig, ContactBatch, make_batch
from s2contact.data.registry import SampleDataset
from s2contact.hand.lbs import rodrigues
from s2contact.refine.diffcontact import IMAGE_REFINE, RefineConfig
from s2contact.train.filters import FilterConfig
from s2contact.train.pseudo import KeptPasses, LabellingPassDataset, export_pseudo_labels, make_pseudo_labels
from s2contact.train.trainer import SupervisedObjective, TrainConfig
from s2contact.util.seeding import seed_for


@dataclass(frozen=True)
class ConsistencyConfig:
    """The random transformation T of the student's input: a flip of one random axis with
    probability `flip_prob`, a rotation by an angle uniform in ±`rotation_deg` about a uniformly
    random axis, and a uniform scale in [1 − `scale`, 1 + `scale`] (the paper: ±180°, ±20 %)."""

    flip_prob: float = 0.5
    rotation_deg: float = 180.0
    scale: float = 0.2


@dataclass(frozen=True)
class SemiConfig:
    """Semi-supervised stage options (defaults: the paper's where it gives them).

    `ema_decay` α of the teacher; `unsup_weight` of L_unsup and `consistency_weight` λ_c (the paper
    leaves λ_c unstated: 1); `refine` the image-based refinement that makes the pseudo poses,
    `filters` the pseudo-label filters, `obj_points` the object points the teacher sees.
    """

    ema_decay: float = 0.99
    unsup_weight: float = 1.0
    consistency_weight: float = 1.0
    consistency: ConsistencyConfig = field(default_factory=ConsistencyConfig)
    refine: RefineConfig = IMAGE_REFINE
    filters: FilterConfig = field(default_factory=FilterConfig)
    obj_points: int = 2048
    label_batch_size: int = 32

    def batch_config(self) -> BatchConfig:
        """The teacher's network input when it labels a frame (random frame, no jitter)."""
        return BatchConfig.of(self.obj_points)


class EMATeacher:
    """An exponential-moving-average copy of a student network (gradient-free, eval mode)."""

    def __init__(self, student: torch.nn.Module, decay: float):
        if not 0.0 <= decay <= 1.0:
            raise ValueError(f"EMA decay must lie in [0, 1], got {decay}")
        self.decay = decay
        self.model = copy.deepcopy(student).eval()
        for p in self.model.parameters():
            p.requires_grad_(False)

    @torch.no_grad()
    def update(self, student: torch.nn.Module) -> None:
        """θ_t ← α θ_t + (1 − α) θ_s for parameters; buffers (e.g. BatchNorm statistics) copied."""
        for t, s in zip(self.model.parameters(), student.parameters()):
            t.mul_(self.decay).add_(s.detach(), alpha=1.0 - self.decay)
        for t, s in zip(self.model.buffers(), student.buffers()):
            t.copy_(s)


def random_transforms(batch: int, cfg: ConsistencyConfig, generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """(linear maps (B, 3, 3), scales (B,)) of T: rotation · flip, and the scale factor."""
    axis = F.normalize(torch.randn(batch, 3, generator=generator), dim=-1)
    angle = (torch.rand(batch, 1, generator=generator) * 2 - 1) * math.radians(cfg.rotation_deg)
    flip = torch.ones(batch, 3)
    which = torch.randint(3, (batch,), generator=generator)
    flipped = torch.rand(batch, generator=generator) < cfg.flip_prob
    flip[torch.arange(batch)[flipped], which[flipped]] = -1.0
    maps = rodrigues(axis * angle) @ torch.diag_embed(flip)
    scale = 1.0 + (torch.rand(batch, generator=generator) * 2 - 1) * cfg.scale
    return maps, scale


def transform_input(pos: torch.Tensor, feat: torch.Tensor, maps: torch.Tensor, scale: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """T applied to a network input: positions (B, N, 3) mapped and scaled; of the 25 features
    the flag stays and the 24 lengths scale (they are invariant to rotations and flips)."""
    s = scale.to(pos)[:, None, None]
    pos = pos @ maps.to(pos).transpose(1, 2) * s
    return pos, torch.cat([feat[..., :1], feat[..., 1:] * s], -1)


def consistency_loss(student_logits: torch.Tensor, teacher_logits: torch.Tensor) -> torch.Tensor:
    """Mean over points of the L1 distance between bin distributions (B, N, 10) (in [0, 2])."""
    return (student_logits.softmax(-1) - teacher_logits.softmax(-1)).abs().sum(-1).mean()


class SemiSupervisedObjective:
    """L_sup + w·L_unsup + λ_c·L_cont with an EMA teacher that relabels every epoch (see module)."""

    def __init__(
        self,
        supervised: SupervisedObjective,
        teacher: EMATeacher,
        unlabelled: SampleDataset,
        cfg: SemiConfig,
        train: TrainConfig,
        device: torch.device,
        seed: int = 0,
        export_dir: Path | None = None,
        source: dict[str, str] | None = None,
        kept: KeptPasses | None = None,
    ):
        if len(unlabelled) == 0:
            raise ValueError(f"{unlabelled!r}: the unlabelled set is empty")
        self.supervised, self.teacher, self.unlabelled, self.cfg, self.train = supervised, teacher, unlabelled, cfg, train
        self.device, self.seed, self.export_dir, self.kept = device, seed, export_dir, kept
        self.source = source or {"dataset": unlabelled.name, "split": unlabelled.split}
        self.teacher.model.to(device)
        self.pseudo: LabellingPassDataset | None = None

    # ------------------------------------------------------------------ per epoch
    def start_epoch(self, model: torch.nn.Module, epoch: int) -> dict[str, float]:
        """Relabel the unlabelled set with the teacher, export the accepted labels, reset the streams."""
        t0 = time.perf_counter()
        labels = make_pseudo_labels(
            self.teacher.model,
            self.unlabelled,
            self.cfg.refine,
            self.cfg.filters,
            self.cfg.batch_config(),
            self.cfg.label_batch_size,
            self.device,
            self.seed,
            epoch,
            self.kept,
        )
        self.pseudo = LabellingPassDataset(labels, self.unlabelled)
        if self.export_dir is not None:
            export_pseudo_labels(labels, self.export_dir, self.source)
        self._order = torch.randperm(len(self.pseudo), generator=torch.Generator().manual_seed(seed_for("unlabelled", self.seed, epoch)))
        self._g = torch.Generator().manual_seed(seed_for("unlabelled-batch", self.seed, epoch))
        self._step = 0
        return {**labels.stats(), "label_s": time.perf_counter() - t0, "labels_reused": float(labels.reused)}

    def unlabelled_batch(self) -> tuple[ContactBatch, torch.Tensor]:
        """The next batch of pseudo-labelled frames (cycling through the epoch's order) and its
        accepted mask (B,)."""
        if self.pseudo is None:
            raise RuntimeError("start_epoch must label the unlabelled set first")
        n, size = len(self.pseudo), self.train.batch_size
        idx = [int(self._order[(self._step * size + k) % n]) for k in range(min(size, n))]
        self._step += 1
        batch = make_batch([self.pseudo[i] for i in idx], self.train.batch_config(True), self._g).to(self.device)
        return batch, self.pseudo.accepted[idx].to(self.device)

    # ------------------------------------------------------------------ per step
    def losses(self, model: torch.nn.Module, batch: ContactBatch) -> dict[str, torch.Tensor]:
        terms = self.supervised.losses(model, batch)
        u, accepted = self.unlabelled_batch()
        with torch.no_grad():
            teacher_logits = self.teacher.model(u.pos, u.feat)
        maps, scale = random_transforms(u.pos.shape[0], self.cfg.consistency, self._g)
        student_logits = model(*transform_input(u.pos, u.feat, maps.to(u.pos.device), scale.to(u.pos.device)))
        if bool(accepted.any()):
            unsup = self.supervised.contact_terms(student_logits[accepted], u.hand_contact[accepted], u.obj_contact[accepted])
        else:  # nothing accepted in this batch: the term is zero but keeps the graph's shape
            unsup = {k: student_logits.sum() * 0.0 for k in ("hand_nll", "obj_nll")}
        terms |= {f"unsup_{k}": self.cfg.unsup_weight * v for k, v in unsup.items()}
        terms["consistency"] = self.cfg.consistency_weight * consistency_loss(student_logits, teacher_logits)
        return terms

    def shard_losses(self, model: torch.nn.Module, batch: ContactBatch, rank: int, world: int) -> dict[str, torch.Tensor]:
        raise ValueError(
            "the semi-supervised stage trains in one process (its pseudo-labelling and EMA teacher are not "
            "sharded): run it without torchrun"
        )

    def after_step(self, model: torch.nn.Module) -> None:
        self.teacher.update(model)

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict[str, dict[str, torch.Tensor]]:
        return {"teacher": self.teacher.model.state_dict()}

    def load_state_dict(self, state: dict[str, dict[str, torch.Tensor]]) -> None:
        if "teacher" not in state:
            raise ValueError("the checkpoint has no teacher: it was written by another training stage")
        self.teacher.model.load_state_dict(state["teacher"])
