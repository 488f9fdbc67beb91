"""``python -m bench.studies.convergence``: where training plateaus, for every backbone, under one recipe.

Each backbone trains on the sweep profile's training set (Table 1's Perturbed ContactPose) with the
profile's training config plus ``train.*`` overrides, in chunks of ``--every`` steps (one trainer
epoch each, the set repeated when one pass is shorter; constant lr after the warm-up unless
overridden). After each chunk it records the validation NLL per term and as a share of chance
(ln 10: uniform over the 10 bins) on the test split (`VAL_SPLIT`), the contact F1, and the joint
error after refining a fixed set of Perturbed test samples (the same ones for every backbone)
towards the model's contact with the profile's refinement. Writes
``<out>/convergence/<profile>/convergence.csv`` and ``figures/convergence.{png,pdf}`` (NLL, F1 and
refined error against steps), and prints, per backbone, the step where the validation NLL
plateaus (the first chunk after which it never improves by more than ``--tolerance`` of chance).
`bench.studies.data_scaling` runs the same training (`run_one`) on nested subsets of the training
grasps, validated on held-out participants.

Every (backbone, seed) trains in its own folder with the trainer's checkpoint, so an interrupted
study resumes where it stopped; a finished one is read back, not retrained. The CSV also keeps the
finished runs of earlier studies in the folder that trained with the same settings (`earlier_rows`).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import math
import re
import sys
from collections.abc import Callable, Collection, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import torch

from backbones import build_contact_model
from bench.core.cli import backbone_names, shared_parser
from bench.core.configs import set_path
from bench.core.experiments import EVAL_SETS, SWEEP_PROFILES, TRAIN_SET, SweepProfile
from bench.core.machine import cpu_model
from bench.core.run_config import VAL_SPLIT, parse_overrides
from bench.core.store import git_commit, running_commit, short_commit
from bench.report.plots import save_figure
from s2contact.data import FirstSamples, SampleDataset, build_dataset
from s2contact.data.registry import SampleSubset
from s2contact.refine.evaluate import EvalConfig, evaluate
from s2contact.train.trainer import SupervisedObjective, TrainConfig, Trainer
from s2contact.util.cli import HelpFormatter, non_negative_float, parse_with_plugins, positive_int, refuses
from s2contact.util.device import resolve_device
from s2contact.util.io import write_text_atomic
from s2contact.util.safe_pickle import LoaderError

log = logging.getLogger(__name__)
RUN_NAME = re.compile(r"(?P<backbone>\w+)-s(?P<seed>\d+)-[0-9a-f]{10}")  # `StudyRun.folder`'s names, no tags
CHANCE_NLL = math.log(10)  # class-weighted NLL of a uniform prediction over the 10 bins, per term


def study_config(profile: SweepProfile, steps: int, every: int, overrides: dict, keep_schedule: bool = False) -> TrainConfig:
    """The training config of a study: the profile's, ``steps`` steps in epochs of ``every``, at a
    constant lr after any warm-up (`keep_schedule`: the profile's schedule over the ``steps``, e.g.
    its cosine), then `overrides` (``{"lr": ...}``). A step decay's epoch is dropped either way:
    the study's epochs are its chunks, not the profile's."""
    if steps % every:
        raise ValueError(f"--steps {steps} is not a multiple of --every {every}")
    cfg = replace(profile.train, epochs=steps // every, max_steps_per_epoch=every, lr_decay_epoch=None)
    if not keep_schedule:
        cfg = replace(cfg, lr_schedule="step")
    for key, value in overrides.items():
        cfg = set_path(cfg, key, value, f"train.{key}")
    return cfg


def plateau_step(steps: Sequence[int], nll_share: Sequence[float], tolerance: float) -> int:
    """The first step after which the validation NLL (share of chance) never drops by more than
    `tolerance` below its value there."""
    values = np.asarray(nll_share, dtype=float)
    for i, step in enumerate(steps):
        if values[i:].min() >= values[i] - tolerance:
            return int(step)
    return int(steps[-1])


def in_chunks(train: SampleDataset, cfg: TrainConfig) -> SampleDataset:
    """`train` repeated in whole passes until one trainer epoch holds ``cfg.max_steps_per_epoch``
    batches, so that every chunk is that many steps however few samples the set has (a pass of
    408 samples in batches of 16 is 26 steps)."""
    need = cfg.max_steps_per_epoch * cfg.batch_size
    if not len(train):
        raise ValueError(f"{train!r} has no samples to train on")
    if len(train) >= need:
        return train
    return SampleSubset(train, list(range(len(train))) * math.ceil(need / len(train)))


def describe(ds: SampleDataset) -> dict[str, object]:
    """What names a set in a run folder's key: its dataset, split and size."""
    return {"name": ds.name, "split": ds.split, "samples": len(ds)}


@dataclass(frozen=True, eq=False)
class StudyRun:
    """One training of a study: `backbone` at `seed` trained on `train` with `cfg`, validated on
    `val` (with `val_objective`, default the training one) and probed by refining `probe_set` with
    `eval_cfg`; `key` names what else selects the sets (data profile, world, selection), `tags` are
    the study's own columns (e.g. ``{"train_grasps": 400}``)."""

    backbone: str
    seed: int
    cfg: TrainConfig
    eval_cfg: EvalConfig
    train: SampleDataset
    val: SampleDataset
    probe_set: SampleDataset
    key: Mapping[str, object]
    tags: Mapping[str, object] = field(default_factory=dict)
    val_objective: SupervisedObjective | None = None

    def folder(self, root: Path) -> Path:
        """Where under `root` it trains: named by the backbone, the tags, the seed and a hash of
        everything else, so two folders hold the same settings exactly when their names are equal."""
        ident = {
            "backbone": self.backbone,
            "seed": self.seed,
            "train": asdict(self.cfg),
            "eval": asdict(self.eval_cfg),
            "sets": {"train": describe(self.train), "val": describe(self.val), "probe": describe(self.probe_set)},
            "val_weights": None if self.val_objective is None else self.val_objective.weights.tolist(),
            **self.key,
            **self.tags,
        }
        digest = hashlib.sha1(json.dumps(ident, sort_keys=True, default=str).encode()).hexdigest()[:10]
        return root / "-".join([self.backbone, *(f"{k}{v}" for k, v in self.tags.items()), f"s{self.seed}", digest])


def run_one(run: StudyRun, root: Path, device: torch.device) -> list[dict]:
    """Train `run` in chunks of ``cfg.max_steps_per_epoch`` steps (class weights from its training
    set), validating and refining its probe set after each: one row per chunk, its tags as columns
    after the backbone. It trains in ``run.folder(root)``, so an interrupted run resumes from its
    checkpoint and a finished one is read back, not retrained."""
    cfg, seed = run.cfg, run.seed
    folder = run.folder(root)
    done = folder / "rows.json"
    if done.is_file():
        return finished_rows(done)
    folder.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(seed)
    model = build_contact_model(run.backbone)

    def probe(net: torch.nn.Module, epoch: int) -> dict[str, float]:
        m = evaluate(net, run.probe_set, run.eval_cfg, device, seed).metrics
        net.train()
        return {k: m[k] for k in ("joint_unaligned_mm", "joint_mm", "before_joint_unaligned_mm", "before_joint_mm")}

    objective = SupervisedObjective.for_training_set(run.train, cfg)
    result = Trainer(model, cfg, device, seed, folder).fit(in_chunks(run.train, cfg), objective, run.val, run.val_objective, probe=probe)
    rows = []
    for h in result.history:
        v = h.val
        rows.append(
            {
                "backbone": run.backbone,
                **run.tags,
                "seed": seed,
                "step": (h.epoch + 1) * cfg.max_steps_per_epoch,
                "train_loss": h.train["loss"],
                "val_hand_nll": v["hand_nll"],
                "val_obj_nll": v["obj_nll"],
                "val_nll_share_of_chance": (v["hand_nll"] + v["obj_nll"]) / (2 * CHANCE_NLL),
                "val_nll_median_share_of_chance": v["loss_median"] / (2 * CHANCE_NLL),  # robust to one exploding sample
                "val_bin_accuracy": v["bin_accuracy"],
                "val_contact_f1": v["contact_f1"],
                **{f"refined_{k}": v[k] for k in ("joint_unaligned_mm", "joint_mm")},
                **{k: v[k] for k in ("before_joint_unaligned_mm", "before_joint_mm")},
                "seconds": h.seconds,
                "commit": running_commit(),
                "cpu": cpu_model(),
            }
        )
    write_text_atomic(done, json.dumps(rows, indent=1))
    return rows


def earlier_rows(root: Path, runs: Collection[StudyRun], run_for: Callable[[str], StudyRun | None]) -> tuple[list[dict], list[str]]:
    """The rows and folder names of the finished runs under `root` that are not `runs` (this study's
    own) but trained with its settings: `run_for(name)` is the run these settings give for the
    backbone, tags and seed a folder's name spells (None: it spells none), and a folder counts when
    that run's folder is it. A run with other settings (steps, probes, overrides) hashes to another
    name and stays out, so a study of one more backbone or size adds to its CSV instead of replacing it."""
    own = {run.folder(root) for run in runs}
    found = []
    for folder in root.iterdir() if root.is_dir() else ():
        if folder in own or not (folder / "rows.json").is_file():
            continue
        run = run_for(folder.name)
        if run is not None and run.folder(root) == folder:
            found.append(((run.backbone, *run.tags.values(), run.seed), folder))
    found.sort(key=lambda item: item[0])  # by backbone, tags (e.g. N as a number) and seed
    return [row for _, f in found for row in finished_rows(f / "rows.json")], [f.name for _, f in found]


def kept_line(names: Sequence[str]) -> str:
    """What a study prints of the earlier runs its CSV keeps (`earlier_rows`)."""
    return f"kept {len(names)} finished runs of earlier studies with these settings: {', '.join(names)}"


def provenance(command: str, earlier: Sequence[str]) -> str:
    """A study figure's footer: the command, HEAD's commit and how many earlier runs it shows beside them."""
    kept = f"; with {len(earlier)} finished runs of earlier studies with these settings" if earlier else ""
    return f"{command}; commit {short_commit(git_commit())}{kept}"


def finished_rows(done: Path) -> list[dict]:
    """The rows a finished run kept in `done`; `LoaderError` naming the file when they are not a
    list of rows (a hand edit, a foreign file), which is deleted to run it again."""
    try:
        rows = json.loads(done.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise LoaderError(f"{done}: not a readable list of rows ({err}); delete it to run this training again") from None
    if not isinstance(rows, list) or not rows or not all(isinstance(r, dict) and "step" in r for r in rows):
        raise LoaderError(f"{done}: not a list of rows with a 'step' each; delete it to run this training again")
    return rows


def plot(df: pd.DataFrame, path: Path, provenance: str) -> Path:
    """Validation NLL (share of chance), contact F1 and refined joint error against steps."""
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.2))
    panels = (
        ("val_nll_share_of_chance", "validation NLL / chance"),
        ("val_contact_f1", "validation contact F1"),
        ("refined_joint_unaligned_mm", "refined joint error (mm, unaligned)"),
    )
    for (col, label), ax in zip(panels, axes):
        for backbone, part in df.groupby("backbone", sort=False):
            mean = part.groupby("step")[col].mean()
            ax.plot(mean.index, mean.values, marker=".", label=backbone)
        ax.set(xlabel="training steps", ylabel=label)
        ax.grid(alpha=0.3)
    axes[0].axhline(1.0, color="grey", lw=0.6, ls="--")
    axes[2].axhline(df["before_joint_unaligned_mm"].iloc[0], color="grey", lw=0.6, ls="--")
    axes[0].legend(fontsize=6)
    return save_figure(fig, path, provenance)


def add_training_arguments(ap: argparse.ArgumentParser, overrides_help: str, steps_help: str, tolerance_help: str) -> None:
    """The training study flags: ``train.*`` overrides, backbones, steps, probes and the plateau tolerance."""
    ap.add_argument("overrides", nargs="*", metavar="train.KEY=VALUE", help=overrides_help)
    ap.add_argument("--steps", type=positive_int, default=1200, help=steps_help)
    ap.add_argument("--every", type=positive_int, default=100, help="steps between probes")
    ap.add_argument("--probe-samples", type=positive_int, default=16, help="Perturbed test samples refined at each probe")
    ap.add_argument("--tolerance", type=non_negative_float, default=0.02, help=tolerance_help)


def training_setup(args: argparse.Namespace, keep_schedule: bool = False) -> tuple[SweepProfile, TrainConfig, list[str]]:
    """The profile, the study's training config and the backbones of `add_training_arguments`'
    flags; ValueError naming the bad override or backbone. Fixes the commit its rows name
    (`running_commit`) now, before any world is generated or run trained: a commit made while the
    study runs is not claimed by rows of code loaded before it."""
    running_commit()
    words = parse_overrides(args.overrides)
    bad = [k for k in words if not k.startswith("train.")]
    if bad:
        raise ValueError(f"{bad[0]}: the study takes train.* overrides only")
    profile = SWEEP_PROFILES[args.profile]
    overrides = {k.removeprefix("train."): v for k, v in words.items()}
    cfg = study_config(profile, args.steps, args.every, overrides, keep_schedule=keep_schedule)
    return profile, cfg, backbone_names(args.backbones)


@refuses
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m bench.studies.convergence",
        description=__doc__.splitlines()[0],
        formatter_class=HelpFormatter,
        parents=[shared_parser("out", "profile", "world", "seeds", "device", "backbones")],
    )
    add_training_arguments(
        ap,
        "training overrides, e.g. train.lr=0.003 train.warmup_steps=50",
        "training steps per backbone",
        "plateau: later improvement of the NLL share below this",
    )
    args = parse_with_plugins(ap, argv, intermixed=True, writes="--out")
    try:
        profile, cfg, backbones = training_setup(args)
    except (KeyError, ValueError) as err:
        ap.error(str(err.args[0]))
    device = resolve_device(args.device)
    root = args.out / "convergence" / profile.name
    perturbed = EVAL_SETS["perturbed"]
    train = build_dataset(*TRAIN_SET, profile=profile.data, world=args.world)
    val = build_dataset(TRAIN_SET[0], VAL_SPLIT, profile=profile.data, world=args.world)
    probe_set = FirstSamples(build_dataset(perturbed.dataset, perturbed.split, profile=profile.data, world=args.world), args.probe_samples)
    key = {"data": profile.data, "world": args.world}

    def run_for(name: str) -> StudyRun | None:
        m = RUN_NAME.fullmatch(name)
        return None if m is None else StudyRun(m["backbone"], int(m["seed"]), cfg, profile.eval, train, val, probe_set, key)

    runs = [StudyRun(backbone, seed, cfg, profile.eval, train, val, probe_set, key) for backbone in backbones for seed in range(args.seeds)]
    rows = []
    for run in runs:
        log.info("%s seed %d: %d steps", run.backbone, run.seed, args.steps)
        rows += run_one(run, root, device)
    kept, earlier = earlier_rows(root, runs, run_for)
    df = pd.DataFrame(rows + kept)
    write_text_atomic(root / "convergence.csv", df.to_csv(index=False))
    command = "python -m bench.studies.convergence " + " ".join(sys.argv[1:] if argv is None else argv)
    plot(df, root / "figures" / "convergence.png", provenance(command, earlier))
    for backbone, part in df.groupby("backbone", sort=False):
        mean = part.groupby("step").mean(numeric_only=True)
        last = mean.iloc[-1]
        step = plateau_step(list(mean.index), list(mean["val_nll_share_of_chance"]), args.tolerance)
        print(
            f"{backbone}: NLL/chance {last['val_nll_share_of_chance']:.3f}, F1 {last['val_contact_f1']:.3f}, "
            f"refined {last['refined_joint_unaligned_mm']:.1f} mm (before {last['before_joint_unaligned_mm']:.1f}) "
            f"after {int(mean.index[-1])} steps; plateau at {step} steps"
        )
    if earlier:
        print(kept_line(earlier))
    print(f"wrote {root / 'convergence.csv'} and {root / 'figures' / 'convergence.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
