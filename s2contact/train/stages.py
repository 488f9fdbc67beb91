"""One run's stages, wired: supervised training (or none), an optional semi-supervised stage on top,
then evaluation with refinement on every set. `run_stages` takes the datasets, configs and model
folders already resolved (the harness, `bench.core.runner`, decides where they live) and returns the
metrics, timings and what the run recorded beside them (`RunExtra`).

Training resumes from the folder's checkpoint, under the folder's generation lock, so runs on other
workers that share a model wait for it and train it once. The semi-supervised stage trains the
pre-trained model further in place, as S2Contact's student with an EMA teacher, and exports the
pseudo labels of its last epoch into ``<semi folder>/pseudo_labels``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch

from s2contact.data import SampleDataset
from s2contact.data.fingerprint import fingerprint
from s2contact.refine.evaluate import EvalConfig, evaluate
from s2contact.train.kept_passes import PassStore
from s2contact.train.pseudo import weights_digest
from s2contact.train.semi import EMATeacher, SemiConfig, SemiSupervisedObjective
from s2contact.train.trainer import EpochLog, SupervisedObjective, TrainConfig, Trainer
from s2contact.util.io import generation_lock


@dataclass(frozen=True)
class RunExtra:
    """What a run recorded beside its metrics; a field is None where the run had no such stage."""

    params: int | None = None  # trainable parameters of the network (0: the oracle)
    history: tuple[EpochLog, ...] | None = None  # supervised training, one entry per epoch
    resumed_from_epoch: int | None = None
    semi_history: tuple[EpochLog, ...] | None = None  # the semi-supervised stage
    semi_resumed_from_epoch: int | None = None
    pseudo_labels: str | None = None  # folder of the last epoch's exported pseudo labels
    data: Mapping[str, str] | None = None  # "<dataset>/<split>" -> content fingerprint
    per_sample: Mapping[str, Mapping[str, list]] | None = None  # set -> sample ids and every metric per sample
    evaluations: Mapping[str, str] | None = None  # set -> the shared evaluation the metrics came from
    weights: str | None = None  # `weights_digest` of the evaluated network (None: the oracle, or a record made before)

    def to_json(self) -> dict[str, Any]:
        """Plain JSON data, fields that are None left out."""
        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if value is not None:
                out[f.name] = [asdict(h) for h in value] if f.name in ("history", "semi_history") else value
        return out

    @classmethod
    def from_json(cls, data: Mapping[str, Any], where: str) -> RunExtra:
        """The extra of a record back; ValueError naming `where` and the key that does not fit."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"{where}: extra has unknown key(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
        values = dict(data)
        kinds = {"params": int, "resumed_from_epoch": int, "semi_resumed_from_epoch": int, "pseudo_labels": str, "weights": str}
        for key, kind in kinds.items():
            v = values.get(key)
            if v is not None and (not isinstance(v, kind) or isinstance(v, bool) or (kind is int and v < 0)):
                raise ValueError(f"{where}: extra[{key!r}] is {v!r}, expected {'a whole number >= 0' if kind is int else 'text'} or null")
        for key in ("data", "per_sample", "evaluations"):
            if values.get(key) is not None and not isinstance(values[key], Mapping):
                raise ValueError(f"{where}: extra[{key!r}] is not a JSON object")
        for key in ("history", "semi_history"):
            if values.get(key) is not None:
                try:
                    values[key] = tuple(EpochLog(**h) for h in values[key])
                except TypeError as err:
                    raise ValueError(f"{where}: extra[{key!r}] is not a list of epoch logs ({err})") from None
        return cls(**values)


@dataclass(frozen=True)
class SetEvaluation:
    """One network evaluated on one set: its metrics (not prefixed by the set's name), the per-sample
    values (sample ids under ``"id"``) and the seconds it took."""

    metrics: Mapping[str, float]
    per_sample: Mapping[str, list]
    seconds: float


@dataclass(frozen=True)
class EvaluationOf:
    """What a kept evaluation is of: a network with `weights` (`weights_digest`; None: the oracle)
    on `dataset` (content `fingerprint`), shown as the set `set_name`, with the settings `cfg`."""

    set_name: str
    dataset: SampleDataset
    fingerprint: str
    cfg: EvalConfig
    weights: str | None


class SharedEvaluations(Protocol):
    """Where evaluations are kept so that a network evaluated on a set with given settings is
    evaluated once, whichever runs show it (`bench.core.evaluations.EvaluationStore`)."""

    def evaluate_once(self, of: EvaluationOf, compute: Callable[[Path | None], SetEvaluation]) -> tuple[SetEvaluation, str]:
        """The kept evaluation `of`, or `compute(progress)` kept (`progress`: where an interrupted
        evaluation keeps its batches so far, `s2contact.refine.evaluate`); and its id."""


@dataclass(frozen=True)
class SupervisedStage:
    """Supervised training of the run's network on `train`, validated on `val`, kept in `folder`."""

    cfg: TrainConfig
    train: SampleDataset
    val: SampleDataset
    folder: Path


@dataclass(frozen=True)
class SemiStage:
    """S2Contact's semi-supervised stage on `unlabelled` frames, kept in `folder`; `source` names
    where the frames came from in the exported pseudo labels; `passes` is where labelling passes are
    kept for every stage on the same pre-trained model (`s2contact.train.kept_passes`; None: not kept)."""

    cfg: SemiConfig
    train_cfg: TrainConfig
    unlabelled: SampleDataset
    folder: Path
    source: Mapping[str, Any]
    passes: Path | None = None


def run_stages(
    model: torch.nn.Module | None,
    seed: int,
    device: torch.device,
    supervised: SupervisedStage | None,
    semi: SemiStage | None,
    eval_sets: Mapping[str, tuple[SampleDataset, EvalConfig]],
    where: str = "run",
    shared: SharedEvaluations | None = None,
) -> tuple[dict[str, float], dict[str, float], RunExtra]:
    """Train (`supervised`, then `semi`) and evaluate `model` (None: the oracle, refinement towards
    the true contact) on every set of `eval_sets` (set name -> dataset and settings); returns the
    metrics (``<set>_<metric>``), timings in seconds and the run's `RunExtra`. With `shared`, each
    evaluation is looked up there first and kept there (its id in `RunExtra.evaluations`)."""
    if semi is not None and supervised is None:
        raise ValueError(f"{where}: a semi-supervised stage needs a pre-trained model (train is None)")
    timings: dict[str, float] = {}
    data: dict[str, str] = {}  # content fingerprint of every world the run trained or evaluated on
    extra: dict[str, Any] = {"params": 0 if model is None else sum(p.numel() for p in model.parameters())}
    if supervised is not None:
        assert model is not None, f"{where}: training needs a network"
        data |= {f"{ds.name}/{ds.split}": fingerprint(ds) for ds in (supervised.train, supervised.val)}
        t0 = time.perf_counter()
        objective = SupervisedObjective.for_training_set(supervised.train, supervised.cfg)
        with generation_lock(supervised.folder):  # runs sharing a model on other workers wait for it
            result = Trainer(model, supervised.cfg, device, seed, supervised.folder).fit(supervised.train, objective, supervised.val)
        timings["train_s"] = time.perf_counter() - t0
        extra |= {"history": tuple(result.history), "resumed_from_epoch": result.resumed_from}
        if semi is not None:
            t0 = time.perf_counter()
            data[f"{semi.unlabelled.name}/{semi.unlabelled.split}"] = fingerprint(semi.unlabelled)
            student = SemiSupervisedObjective(
                objective,
                EMATeacher(model, semi.cfg.ema_decay),
                semi.unlabelled,
                semi.cfg,
                semi.train_cfg,
                device,
                seed,
                export_dir=semi.folder / "pseudo_labels",
                source=dict(semi.source),
                kept=None if semi.passes is None else PassStore(semi.passes),
            )
            with generation_lock(semi.folder):
                result = Trainer(model, semi.train_cfg, device, seed, semi.folder).fit(supervised.train, student, supervised.val, objective)
            extra |= {
                "semi_history": tuple(result.history),
                "semi_resumed_from_epoch": result.resumed_from,
                "pseudo_labels": str(semi.folder / "pseudo_labels"),
            }
            timings["semi_s"] = time.perf_counter() - t0
    metrics: dict[str, float] = {}
    per_sample: dict[str, Mapping[str, list]] = {}
    kept: dict[str, str] = {}
    # a model folder retrained after its checkpoint was lost (on another CPU, say) may hold other
    # weights: they are part of what a kept evaluation is of, so none is shown for weights it was not
    weights = None if model is None else weights_digest(model)
    for set_name, (ds, eval_cfg) in eval_sets.items():
        data[f"{ds.name}/{ds.split}"] = fp = fingerprint(ds)
        t0 = time.perf_counter()

        def compute(progress: Path | None, ds: SampleDataset = ds, eval_cfg: EvalConfig = eval_cfg) -> SetEvaluation:
            result = evaluate(model, ds, eval_cfg, device, seed, resume=progress)
            values = {"id": result.ids} | {k: _compact(v) for k, v in result.per_sample.items()}
            return SetEvaluation(result.metrics, values, result.seconds)

        if shared is None:
            evaluation = compute(None)
        else:
            evaluation, kept[set_name] = shared.evaluate_once(EvaluationOf(set_name, ds, fp, eval_cfg, weights), compute)
        metrics |= {f"{set_name}_{k}": v for k, v in evaluation.metrics.items()}
        per_sample[set_name] = evaluation.per_sample
        timings[f"eval_{set_name}_s"] = time.perf_counter() - t0
    return metrics, timings, RunExtra(**extra, data=data, per_sample=per_sample, evaluations=kept or None, weights=weights)


def _compact(values: np.ndarray) -> list[float | None]:
    """Per-sample values for a JSON record: 6 significant digits, None where NaN (not applicable)."""
    return [None if not np.isfinite(x) else float(f"{x:.6g}") for x in values.tolist()]
