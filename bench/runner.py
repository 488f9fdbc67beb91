"""Execute one run of the sweep: train (or load) the contact model, evaluate it with refinement.

Trained models live under ``<out>/models/<hash of everything that trains them>/`` with the
trainer's checkpoint, so two experiments that train the same model (Table 1's GCN-Contact and
Table 4's d = 4) train it once, and an interrupted training resumes.
"""
from __future__ import annotations

import hashlib
import json
import time
from dataclasses import asdict
from pathlib import Path

import torch

from backbones import build_contact_model, get_backbone_spec
from s2contact.contact import Capsule, class_weights
from s2contact.data import build_dataset
from s2contact.evaluate import EvalConfig, evaluate
from s2contact.refine import RefineConfig
from s2contact.train import SupervisedObjective, TrainConfig, Trainer, training_histogram

from .store import RunSpec

VAL_SPLIT = "test"  # validated each epoch on the training set's test split, as ContactOpt does


def _eval_config(d: dict) -> EvalConfig:
    """The evaluation config back from a run config's JSON (nested dataclasses rebuilt)."""
    refine = d["refine"]
    return EvalConfig(**{**d, "refine": RefineConfig(**{**refine, "capsule": Capsule(**refine["capsule"])})})


def model_dir(out: Path, spec: RunSpec) -> Path:
    """Where the run's trained model lives: keyed by backbone, model config, data and training."""
    cfg = spec.config
    model = asdict(get_backbone_spec(cfg["backbone"]).make_config(**cfg["model"]))  # {} and the defaults spelled out agree
    key = {k: cfg[k] for k in ("backbone", "data_profile", "train_set", "train")} | {"model": model, "seed": spec.seed}
    digest = hashlib.sha1(json.dumps(key, sort_keys=True).encode()).hexdigest()[:12]
    return out / "models" / f"{cfg['backbone']}-{digest}"


def execute(spec: RunSpec, out: Path, device: torch.device) -> tuple[dict[str, float], dict[str, float], dict]:
    """Metrics, timings and extra info (training history) of one run."""
    cfg = spec.config
    torch.manual_seed(spec.seed)
    model = build_contact_model(cfg["backbone"], **cfg["model"])
    timings: dict[str, float] = {}
    extra: dict = {"params": sum(p.numel() for p in model.parameters())}
    if cfg["train"] is not None:
        train_cfg = TrainConfig(**cfg["train"])
        name, split = cfg["train_set"]
        train = build_dataset(name, split, profile=cfg["data_profile"])
        val = build_dataset(name, VAL_SPLIT, profile=cfg["data_profile"])
        t0 = time.perf_counter()
        weights = class_weights(training_histogram(train, train_cfg.obj_points))
        trainer = Trainer(model, train_cfg, device, spec.seed, model_dir(out, spec))
        result = trainer.fit(train, SupervisedObjective(weights, train_cfg.hand_weight, train_cfg.obj_weight), val)
        timings["train_s"] = time.perf_counter() - t0
        extra["history"] = [asdict(h) for h in result.history]
        extra["resumed_from_epoch"] = result.resumed_from
    metrics: dict[str, float] = {}
    eval_cfg = _eval_config(cfg["eval"])
    for set_name, (name, split) in cfg["eval_sets"].items():
        ds = build_dataset(name, split, profile=cfg["data_profile"])
        t0 = time.perf_counter()
        for k, v in evaluate(model, ds, eval_cfg, device, spec.seed).items():
            metrics[f"{set_name}_{k}"] = v
        timings[f"eval_{set_name}_s"] = time.perf_counter() - t0
    return metrics, timings, extra
