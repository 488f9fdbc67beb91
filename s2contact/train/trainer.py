"""One trainer for every backbone: supervised contact estimation, and the semi-supervised stage
(`s2contact.train.semi.SemiSupervisedObjective`) as another `Objective` of the same loop.

Loss: negative log-likelihood over the 10 contact bins with class weights from the training set's
bin histogram (`s2contact.geometry.contact.class_weights`), hand and object terms summed (weight 1 each).
Adam; the paper's settings by default (lr 1e-3, 100 epochs at paper scale), ContactOpt's as the
named preset ``"contactopt"`` (lr 0.01, × 0.1 after epoch 10). Augmentation: the random rotation
about X of the contact frame and the 0.5 mm object jitter (`s2contact.data.features`).

Every epoch ends with a validation pass and an atomic checkpoint (model, optimiser, epoch, config,
history, the objective's state such as the semi-supervised stage's EMA teacher) loaded back with
``torch.load(weights_only=True)``; a killed training resumes from its last checkpoint and, because
every epoch's shuffling, point draws and dropout are seeded from (seed, epoch), ends exactly where an uninterrupted one would.
"""

from __future__ import annotations

import io
import logging
import math
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Protocol

import numpy as np
import torch
import torch.nn.functional as F

from backbones import CONTACT_BINS
from s2contact.data.batch import BatchConfig, ContactBatch, make_batch
from s2contact.data.registry import SampleDataset
from s2contact.geometry.contact import class_to_contact, class_weights, contact_to_class, histogram
from s2contact.geometry.metrics import contact_prf
from s2contact.train.schedules import LR_SCHEDULES, lr_at
from s2contact.util.io import write_bytes_atomic
from s2contact.util.logs import progress
from s2contact.util.safe_pickle import LoaderError
from s2contact.util.seeding import seed_for, seeded_global_rng

log = logging.getLogger(__name__)

CHECKPOINT = "checkpoint.pt"


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation and data options; defaults are the S2Contact paper's (Adam, lr 1e-3, 100 epochs)."""

    epochs: int = 100
    batch_size: int = 32
    lr: float = 1e-3
    lr_schedule: str = "step"  # `s2contact.train.schedules.LR_SCHEDULES`
    lr_decay_epoch: int | None = None  # "step": multiply the lr by `lr_decay` from this epoch on
    lr_decay: float = 0.1
    warmup_steps: int = 0  # linear warm-up from lr / warmup_steps
    min_lr_ratio: float = 0.01  # "cosine": the last step's lr / lr
    obj_points: int = 2048
    random_rotation: bool = True
    object_jitter: float = 0.0005  # m, training only
    hand_weight: float = 1.0
    obj_weight: float = 1.0
    max_steps_per_epoch: int | None = None  # cap for small profiles; None = the whole set

    def __post_init__(self) -> None:
        if self.lr_schedule not in LR_SCHEDULES:
            raise ValueError(f"TrainConfig.lr_schedule must be one of {', '.join(LR_SCHEDULES)}, got {self.lr_schedule!r}")
        if self.warmup_steps < 0 or not 0.0 <= self.min_lr_ratio <= 1.0:
            raise ValueError(
                f"TrainConfig needs warmup_steps >= 0 and 0 <= min_lr_ratio <= 1, got {self.warmup_steps}, {self.min_lr_ratio}"
            )
        # epochs 0 is the untrained network (its rows have train=None); a trained row asks for one at least
        counts = {"epochs": self.epochs, "batch_size": self.batch_size, "obj_points": self.obj_points}
        low = {k: v for k, v in counts.items() if v < 1} | (
            {"max_steps_per_epoch": self.max_steps_per_epoch}
            if self.max_steps_per_epoch is not None and self.max_steps_per_epoch < 1
            else {}
        )
        if low:
            raise ValueError(f"TrainConfig needs {', '.join(low)} >= 1, got {', '.join(f'{k}={v}' for k, v in low.items())}")
        rates = {"lr": self.lr, "lr_decay": self.lr_decay}
        bad = {k: v for k, v in rates.items() if not (math.isfinite(v) and v > 0)}
        if bad:
            raise ValueError(f"TrainConfig needs {', '.join(bad)} > 0 (finite), got {', '.join(f'{k}={v}' for k, v in bad.items())}")

    def batch_config(self, train: bool) -> BatchConfig:
        jitter = self.object_jitter if train else 0.0
        return BatchConfig.of(self.obj_points, self.random_rotation, jitter)


TRAIN_PRESETS = {
    "s2contact": TrainConfig(),
    "contactopt": TrainConfig(lr=0.01, lr_decay_epoch=10),
}


def training_histogram(dataset: SampleDataset, obj_points: int = 2048) -> torch.Tensor:
    """Expected bin counts over a training set's network inputs: 778 hand vertices plus
    `obj_points` object vertices drawn uniformly per sample (float64, (10,))."""
    h = torch.zeros(CONTACT_BINS, dtype=torch.float64)
    for i in progress(range(len(dataset)), desc="class weights", leave=False):
        s = dataset[i]
        if s.hand_contact is None or s.obj_contact is None:
            raise ValueError(f"{dataset!r}: sample {i} has no contact labels; class weights need a labelled set")
        h += histogram(torch.as_tensor(s.hand_contact)).double()
        h += histogram(torch.as_tensor(s.obj_contact)).double() * (obj_points / len(s.obj_contact))
    return h


def contact_nll(logits: torch.Tensor, target: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """Class-weighted NLL of `logits` (B, N, 10) against contact values `target` (B, N) in [0, 1]."""
    return F.nll_loss(F.log_softmax(logits, -1).reshape(-1, CONTACT_BINS), contact_to_class(target).reshape(-1), weight=weights)


def _require_labels(batch: ContactBatch) -> None:
    if batch.hand_contact is None or batch.obj_contact is None:
        raise ValueError("supervised training needs contact labels in every sample")


class Objective(Protocol):
    """What a training stage optimises: the loss terms of one batch, hooks around steps and
    epochs (`start_epoch` returns the stage's record of the epoch, e.g. pseudo-label counts), and
    the stage's own state for checkpoints (e.g. an EMA teacher)."""

    def losses(self, model: torch.nn.Module, batch: ContactBatch) -> dict[str, torch.Tensor]: ...

    def shard_losses(self, model: torch.nn.Module, batch: ContactBatch, rank: int, world: int) -> dict[str, torch.Tensor]: ...

    def start_epoch(self, model: torch.nn.Module, epoch: int) -> dict[str, float]: ...

    def after_step(self, model: torch.nn.Module) -> None: ...

    def state_dict(self) -> dict[str, dict[str, torch.Tensor]]: ...

    def load_state_dict(self, state: dict[str, dict[str, torch.Tensor]]) -> None: ...


@dataclass
class SupervisedObjective:
    """Weighted NLL on hand and object points (the supervised stage)."""

    weights: torch.Tensor
    hand_weight: float = 1.0
    obj_weight: float = 1.0

    @classmethod
    def for_training_set(cls, dataset: SampleDataset, cfg: TrainConfig) -> SupervisedObjective:
        """The objective with class weights from `dataset`'s expected bin histogram (docs/reference.md)."""
        return cls(class_weights(training_histogram(dataset, cfg.obj_points)), cfg.hand_weight, cfg.obj_weight)

    def losses(self, model: torch.nn.Module, batch: ContactBatch) -> dict[str, torch.Tensor]:
        return self.terms(model(batch.pos, batch.feat), batch)

    def terms(self, logits: torch.Tensor, batch: ContactBatch) -> dict[str, torch.Tensor]:
        """The loss terms of given `logits` (B, 778 + M, 10) against the batch's labels."""
        _require_labels(batch)
        return self.contact_terms(logits, batch.hand_contact, batch.obj_contact)

    def shard_losses(self, model: torch.nn.Module, batch: ContactBatch, rank: int, world: int) -> dict[str, torch.Tensor]:
        """This process's share of the loss of the whole `batch` under DistributedDataParallel: the
        network sees rows ``rank·B/W .. (rank+1)·B/W``, and each term is W · Σ_shard w·nll / Σ_batch w,
        so the gradient average over the W processes is exactly the whole batch's gradient."""
        B = len(batch.samples)
        if B % world:
            raise ValueError(f"a batch of {B} does not split over {world} processes: use a batch size divisible by the world size")
        _require_labels(batch)
        rows = slice(rank * B // world, (rank + 1) * B // world)
        logits = model(batch.pos[rows], batch.feat[rows])
        local = self.contact_terms(logits, batch.hand_contact[rows], batch.obj_contact[rows])  # Σ_shard w·nll / Σ_shard w
        w = self.weights.to(logits.device)
        share = lambda target: world * w[contact_to_class(target[rows])].sum() / w[contact_to_class(target)].sum()  # noqa: E731
        return {"hand_nll": local["hand_nll"] * share(batch.hand_contact), "obj_nll": local["obj_nll"] * share(batch.obj_contact)}

    def contact_terms(self, logits: torch.Tensor, hand_contact: torch.Tensor, obj_contact: torch.Tensor) -> dict[str, torch.Tensor]:
        """Weighted hand and object NLL of `logits` (B, 778 + M, 10) against targets (B, 778), (B, M)."""
        w = self.weights.to(logits.device)
        hand_logits, obj_logits = ContactBatch.split(logits)
        hand = contact_nll(hand_logits, hand_contact, w)
        obj = contact_nll(obj_logits, obj_contact, w)
        return {"hand_nll": self.hand_weight * hand, "obj_nll": self.obj_weight * obj}

    def start_epoch(self, model: torch.nn.Module, epoch: int) -> dict[str, float]:
        return {}

    def after_step(self, model: torch.nn.Module) -> None:
        return None

    def state_dict(self) -> dict[str, dict[str, torch.Tensor]]:
        return {}

    def load_state_dict(self, state: dict[str, dict[str, torch.Tensor]]) -> None:
        return None


@dataclass
class EpochLog:
    epoch: int
    train: dict[str, float]
    val: dict[str, float]
    seconds: float
    stage: dict[str, float] = field(default_factory=dict)  # the objective's record (pseudo-label counts...)


@dataclass
class TrainResult:
    history: list[EpochLog] = field(default_factory=list)
    resumed_from: int = 0  # epochs loaded from a checkpoint


def steps_per_epoch(samples: int, cfg: TrainConfig) -> int:
    """Training steps of one epoch over `samples` samples: every batch, capped at `cfg.max_steps_per_epoch`."""
    steps = math.ceil(samples / cfg.batch_size)
    return steps if cfg.max_steps_per_epoch is None else min(steps, cfg.max_steps_per_epoch)


def _batches(dataset: SampleDataset, cfg: TrainConfig, seed: int, epoch: int, train: bool, device: torch.device) -> Iterator[ContactBatch]:
    g = torch.Generator().manual_seed(seed_for("order", seed, epoch) if train else seed_for("val", seed))
    order = torch.randperm(len(dataset), generator=g) if train else torch.arange(len(dataset))
    steps = steps_per_epoch(len(dataset), cfg) if train else math.ceil(len(dataset) / cfg.batch_size)
    for k in range(steps):
        idx = order[k * cfg.batch_size : (k + 1) * cfg.batch_size].tolist()
        if not idx:
            break
        yield make_batch([dataset[i] for i in idx], cfg.batch_config(train), g).to(device)


def world() -> tuple[int, int]:
    """(rank, world size) of the torch.distributed process group, (0, 1) without one."""
    if torch.distributed.is_available() and torch.distributed.is_initialized():
        return torch.distributed.get_rank(), torch.distributed.get_world_size()
    return 0, 1


class Trainer:
    """Trains `model` on a dataset with an `Objective`, validating and checkpointing each epoch.

    Inside a torch.distributed process group (``torchrun``) it trains with DistributedDataParallel:
    every process builds the same global batch and trains on its rows (`Objective.shard_losses`),
    gradients are averaged, rank 0 writes the checkpoints. BatchNorm statistics are per process
    (SyncBatchNorm on CUDA) and dropout masks differ from one process's, so only networks without
    either match a single process exactly (tests/test_ddp.py).
    """

    def __init__(self, model: torch.nn.Module, cfg: TrainConfig, device: torch.device, seed: int = 0, checkpoint_dir: Path | None = None):
        self.model, self.cfg, self.device, self.seed = model.to(device), cfg, device, seed
        self.checkpoint_dir = checkpoint_dir
        self.rank, self.world = world()
        if self.world > 1:
            if device.type == "cuda":
                self.model = torch.nn.SyncBatchNorm.convert_sync_batchnorm(self.model)
            self.net = torch.nn.parallel.DistributedDataParallel(self.model, device_ids=[device.index] if device.type == "cuda" else None)
        else:
            self.net = self.model
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=cfg.lr)

    def fit(
        self,
        train: SampleDataset,
        objective: Objective,
        val: SampleDataset | None = None,
        val_objective: SupervisedObjective | None = None,
        probe: Callable[[torch.nn.Module, int], dict[str, float]] | None = None,
    ) -> TrainResult:
        """Train for the configured epochs (resuming from a checkpoint), validating on `val` with
        `val_objective` (default: `objective`, which must then be supervised). `probe(model, epoch)`,
        if given, runs after each epoch's validation and its values join the epoch's `val` record
        (e.g. the refined hand error of a convergence study, `bench.studies.convergence`)."""
        if val is not None and val_objective is None:
            if not isinstance(objective, SupervisedObjective):
                raise ValueError("validation needs a SupervisedObjective: pass val_objective")
            val_objective = objective
        result = TrainResult()
        start = self._resume(result, objective)
        per_epoch = steps_per_epoch(len(train), self.cfg)
        total = per_epoch * self.cfg.epochs
        for epoch in range(start, self.cfg.epochs):
            t0 = time.perf_counter()
            stage = objective.start_epoch(self.model, epoch)
            torch.manual_seed(seed_for("dropout", self.seed, epoch))
            self.model.train()
            sums: dict[str, float] = {}
            steps = 0
            bar = progress(
                _batches(train, self.cfg, self.seed, epoch, True, self.device),
                desc=f"epoch {epoch + 1}/{self.cfg.epochs}",
                leave=False,
                total=per_epoch,
            )
            for batch in bar:
                for group in self.optimizer.param_groups:
                    group["lr"] = lr_at(self.cfg, epoch * per_epoch + steps, per_epoch, total)
                terms = (
                    objective.losses(self.net, batch) if self.world == 1 else objective.shard_losses(self.net, batch, self.rank, self.world)
                )
                loss = sum(terms.values())
                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                self.optimizer.step()
                objective.after_step(self.model)
                for k, v in {"loss": loss, **terms}.items():
                    sums[k] = sums.get(k, 0.0) + self._mean_over_processes(v.detach())
                steps += 1
                bar.set_postfix(loss=f"{loss.item():.4f}")
            entry = EpochLog(
                epoch,
                {k: v / max(steps, 1) for k, v in sums.items()},
                self.validate(val, val_objective) if val is not None else {},
                time.perf_counter() - t0,
                stage,
            )
            if probe is not None:
                entry.val.update(probe(self.model, epoch))
            result.history.append(entry)
            if self.rank == 0:
                val_text = f", val loss {entry.val['loss']:.4f}" if "loss" in entry.val else ""
                log.info(
                    "epoch %d/%d: train loss %.4f%s (%.1f s)",
                    epoch + 1,
                    self.cfg.epochs,
                    entry.train.get("loss", math.nan),
                    val_text,
                    entry.seconds,
                )
            self._save(epoch, result.history, objective)
        return result

    def _mean_over_processes(self, value: torch.Tensor) -> float:
        if self.world > 1:
            value = value.clone()
            torch.distributed.all_reduce(value)
            value /= self.world
        return float(value)

    @torch.no_grad()
    def validate(self, dataset: SampleDataset, objective: SupervisedObjective) -> dict[str, float]:
        """Mean loss terms, contact-bin accuracy and contact F1 (argmax bin centres, per sample, as
        `s2contact.refine.evaluate` scores it) on `dataset` (fixed draws and network randomness: comparable
        epochs, the caller's global RNG untouched), and
        ``loss_median``, the median over samples of each sample's own loss: one sample whose logits
        explode (a BatchNorm far outside its training range) can move the mean by tens of times chance."""
        self.model.eval()
        sums: dict[str, float] = {}
        n = 0
        per_sample: list[float] = []
        for i, batch in enumerate(_batches(dataset, replace(self.cfg, max_steps_per_epoch=None), self.seed, 0, False, self.device)):
            with seeded_global_rng(seed_for("val network", self.seed, i), self.device):  # PointNet++'s FPS start
                logits = self.model(batch.pos, batch.feat)
            terms = objective.terms(logits, batch)
            per_sample += [
                float(sum(objective.contact_terms(logits[j : j + 1], batch.hand_contact[j : j + 1], batch.obj_contact[j : j + 1]).values()))
                for j in range(len(batch.samples))
            ]
            pred = logits.argmax(-1)
            true = torch.cat([batch.hand_contact, batch.obj_contact], 1)
            f1 = [contact_prf(p, t)[2] for p, t in zip(class_to_contact(pred).cpu().numpy(), true.cpu().numpy())]
            values = {
                "loss": float(sum(terms.values())),
                **{k: float(v) for k, v in terms.items()},
                "bin_accuracy": float((pred == contact_to_class(true)).float().mean()),
                "contact_f1": float(np.mean(f1)),
            }
            for k, v in values.items():
                sums[k] = sums.get(k, 0.0) + v * len(batch.samples)
            n += len(batch.samples)
        return {k: v / max(n, 1) for k, v in sums.items()} | {"loss_median": float(np.median(per_sample)) if per_sample else math.nan}

    # ---------------------------------------------------------------- checkpoints
    def _save(self, epoch: int, history: list[EpochLog], objective: Objective) -> None:
        if self.checkpoint_dir is None or self.rank != 0:
            return
        state = {
            "model": self.model.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "epoch": epoch,
            "config": asdict(self.cfg),
            "history": [asdict(h) for h in history],
            "objective": objective.state_dict(),
        }
        buf = io.BytesIO()
        torch.save(state, buf)
        write_bytes_atomic(Path(self.checkpoint_dir) / CHECKPOINT, buf.getvalue())

    def _resume(self, result: TrainResult, objective: Objective) -> int:
        path = None if self.checkpoint_dir is None else Path(self.checkpoint_dir) / CHECKPOINT
        if path is None or not path.is_file():
            return 0
        state = load_checkpoint(path)
        if state["config"] != asdict(self.cfg):
            raise LoaderError(f"{path}: the checkpoint was made with another training config; remove it or use its config")
        load_weights(self.model, path, state)
        self.optimizer.load_state_dict(state["optimizer"])
        objective.load_state_dict(state.get("objective", {}))  # checkpoints of supervised runs before the semi stage have none
        result.history = [EpochLog(**h) for h in state["history"]]
        result.resumed_from = state["epoch"] + 1
        return result.resumed_from


def load_checkpoint(path: str | Path) -> dict:
    """A checkpoint's dict, read with ``weights_only=True`` (no code in the file can run)."""
    path = Path(path)
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises several types for truncated or foreign files
        raise LoaderError(f"{path}: not a readable checkpoint ({err})") from err
    if not isinstance(state, dict):
        raise LoaderError(f"{path}: not a checkpoint (holds a {type(state).__name__}, not a dict)")
    missing = {"model", "optimizer", "epoch", "config", "history"} - set(state)
    if missing:
        raise LoaderError(f"{path}: checkpoint misses {', '.join(sorted(missing))}")
    weights = state["model"]
    if not isinstance(weights, dict) or not all(isinstance(v, torch.Tensor) for v in weights.values()):
        raise LoaderError(f"{path}: the checkpoint's 'model' is not a state dict of tensors")
    broken = [k for k, v in weights.items() if v.is_floating_point() and not bool(torch.isfinite(v).all())]
    if broken:  # a diverged training: evaluating it would record finite metrics of a broken model
        raise LoaderError(f"{path}: weights {', '.join(broken[:5])} hold NaN or infinite values (a diverged training?)")
    return state


def load_weights(model: torch.nn.Module, path: str | Path, state: dict | None = None, advice: str = "delete it to train again") -> dict:
    """`load_checkpoint(path)` (or its `state`, already read) with its weights loaded into `model`;
    weights of other names or shapes raise LoaderError naming the file, the first misfits and what
    to do (`advice`: a checkpoint of another model in a store is deleted and trained again)."""
    state = load_checkpoint(path) if state is None else state
    own, weights = model.state_dict(), state["model"]
    shapes = {k: (tuple(weights[k].shape), tuple(v.shape)) for k, v in own.items() if k in weights}
    misfits = [f"{k} {theirs}, the model's {ours}" for k, (theirs, ours) in shapes.items() if theirs != ours]
    misfits += [f"{k} missing" for k in own if k not in weights] + [f"{k} not in the model" for k in weights if k not in own]
    if misfits:
        more = f" and {len(misfits) - 3} more" if len(misfits) > 3 else ""
        raise LoaderError(
            f"{path}: the checkpoint's weights do not fit the model ({'; '.join(misfits[:3])}{more}): "
            f"it was made for another model; {advice}"
        )
    model.load_state_dict(weights)
    return state
