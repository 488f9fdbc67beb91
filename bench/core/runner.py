"""One run of the sweep, as the harness sees it: where its trained model lives (paths keyed by
hashes of what trains it), which datasets it reads, and the call into `s2contact.train.stages`,
which trains (or loads) the contact model, optionally trains it further semi-supervised, and
evaluates it with refinement.

Trained models live under ``<out>/models/<hash of everything that trains them>/`` with the
trainer's checkpoint, so two experiments that train the same model (Table 1's GCN-Contact and
Table 4's d = 4) train it once, and an interrupted training resumes. A semi-supervised stage lives
in ``semi-<hash of its config>/`` inside its pre-trained model's folder, with its own checkpoint
(student, optimiser, EMA teacher) and the exported pseudo labels of its last epoch
(``pseudo_labels/``, `s2contact.data.pseudo_folder`). The labelling passes of every semi-supervised
stage on one pre-trained model are kept in its ``passes/`` (`s2contact.train.kept_passes`), so
Table 5's rows, which differ in their filters only, refine their first pass once.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch

from backbones import build_contact_model, get_backbone_spec
from bench.core.evaluations import EvaluationStore
from bench.core.run_config import VAL_SPLIT, set_key
from bench.core.store import RunSpec, RunStore
from s2contact.data import SampleDataset
from s2contact.train.stages import RunExtra, SemiStage, SupervisedStage, run_stages
from s2contact.train.trainer import CHECKPOINT, load_weights


def _digest(data: dict) -> str:
    return hashlib.sha1(json.dumps(data, sort_keys=True).encode()).hexdigest()[:12]


def model_dir(out: Path, spec: RunSpec) -> Path:
    """Where the run's trained model lives: keyed by backbone, model config, data and training."""
    cfg = spec.config_json  # the folder's name is a hash of the JSON
    model = asdict(get_backbone_spec(cfg["backbone"]).make_config(**cfg["model"]))  # {} and the defaults spelled out agree
    key = {k: cfg[k] for k in ("backbone", "data_profile", "train_set", "train")} | {"model": model, "seed": spec.seed}
    key |= {"world": cfg["world"]} if "world" in cfg else {}  # a legacy-world config names none
    root = spec.config.data_roots.get(spec.config.train_set[0])
    key |= {"train_root": root} if root else {}  # real training data: the copy it was read from
    name = spec.config.train_set[0]
    key |= _sizes(spec, [spec.config.train_set, (name, VAL_SPLIT)], "train_sizes")
    return out / "models" / f"{cfg['backbone']}-{_digest(key)}"


def _sizes(spec: RunSpec, sets: list[tuple[str, str]], label: str) -> dict[str, Any]:
    """`{label: the sizes of those of `sets` that have their own}`, or {} when none has (so the
    folders of runs made before sets had sizes keep their names)."""
    sizes = spec.config_json.get("set_sizes", {})
    own = {k: sizes[k] for k in (set_key(*pair) for pair in sets) if k in sizes}
    return {label: own} if own else {}


def semi_dir(out: Path, spec: RunSpec) -> Path:
    """Where the run's semi-supervised stage lives, inside its pre-trained model's folder."""
    cfg = spec.config_json
    key = {k: cfg[k] for k in ("semi", "semi_train", "unlabelled_set")}
    key |= _sizes(spec, [spec.config.unlabelled_set] if spec.config.unlabelled_set else [], "unlabelled_size")
    return model_dir(out, spec) / f"semi-{_digest(key)}"


def trained_checkpoint(out: Path, spec: RunSpec) -> Path:
    """The checkpoint of a trained run's last stage (semi-supervised if any) under `out`."""
    return (semi_dir(out, spec) if spec.config.semi is not None else model_dir(out, spec)) / CHECKPOINT


def trained_model(out: Path, spec: RunSpec) -> torch.nn.Module:
    """The run's network as it was evaluated: its last stage's checkpoint (semi-supervised if any)."""
    cfg = spec.config
    if cfg.backbone is None:
        raise ValueError(f"run {spec.run_id} is the oracle: it has no network")
    model = build_contact_model(cfg.backbone, **cfg.model)
    if cfg.train is not None:
        load_weights(model, trained_checkpoint(out, spec))
    return model.eval()


def recorded_network(out: Path, run_id: str) -> tuple[torch.nn.Module, RunSpec]:
    """The network of the run `run_id` recorded under `out` (its runs/ and models/) as it was
    evaluated, and its spec; an untrained row's weights drawn from its seed as the sweep draws them.
    ValueError for a run that is not recorded there or has no network (the oracle)."""
    runs = RunStore(out / "runs")
    if not runs.has(run_id):
        raise ValueError(f"{run_id}: no such run recorded in {out / 'runs'}")
    spec = runs.spec(run_id)
    torch.manual_seed(spec.seed)
    return trained_model(out, spec), spec


def training_sets(spec: RunSpec) -> tuple[SampleDataset, SampleDataset]:
    """The run's labelled training set and its validation split."""
    name, split = spec.config.train_set
    return spec.config.dataset(name, split), spec.config.dataset(name, VAL_SPLIT)


def network_key(out: Path, spec: RunSpec) -> tuple[dict[str, Any], str]:
    """What identifies the run's evaluated network, and a readable label: its model folders (which
    hash everything that trained it), an untrained network's backbone and config (its weights come
    from the seed), or the oracle (no network)."""
    cfg = spec.config
    if cfg.backbone is None:
        return {"oracle": True}, "oracle"
    if cfg.train is None:
        model = asdict(get_backbone_spec(cfg.backbone).make_config(**cfg.model))
        return {"untrained": cfg.backbone, "model": model}, f"untrained-{cfg.backbone}"
    trained = model_dir(out, spec).name
    return ({"model": trained} | ({"semi": semi_dir(out, spec).name} if cfg.semi is not None else {})), trained


def execute(
    spec: RunSpec, out: Path, device: torch.device, reevaluate: str | None = None
) -> tuple[dict[str, float], dict[str, float], RunExtra]:
    """Metrics, timings and extra record (training history, per-sample values) of one run: its
    datasets and model folders resolved here, its stages run by `s2contact.train.stages`, its
    evaluations shared with every run of the same network (`bench.core.evaluations`; `reevaluate`, a
    forced sweep's token, computes those that sweep did not make again)."""
    cfg = spec.config
    torch.manual_seed(spec.seed)
    model = None if cfg.backbone is None else build_contact_model(cfg.backbone, **cfg.model)  # None: the oracle
    supervised = None if cfg.train is None else SupervisedStage(cfg.train, *training_sets(spec), model_dir(out, spec))
    semi = None
    if cfg.semi is not None:
        assert cfg.semi_train is not None and cfg.unlabelled_set is not None
        name, split = cfg.unlabelled_set
        source = {"dataset": name, "split": split, "profile": cfg.data_profile, "world": cfg.world, "run": spec.run_id}
        source |= {"root": cfg.data_roots[name]} if name in cfg.data_roots else {}
        passes = model_dir(out, spec) / "passes"  # shared by every semi-supervised stage on this model
        semi = SemiStage(cfg.semi, cfg.semi_train, cfg.dataset(name, split), semi_dir(out, spec), source, passes)
    eval_sets = {set_name: (cfg.dataset(*pair), cfg.eval_config(set_name)) for set_name, pair in cfg.eval_sets.items()}
    network, label = network_key(out, spec)
    shared = EvaluationStore(out, network, label, spec.seed, device, reevaluate)
    return run_stages(model, spec.seed, device, supervised, semi, eval_sets, where=f"run {spec.run_id}", shared=shared)
