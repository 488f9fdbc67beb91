"""``python -m bench.studies.data_scaling``: where more training grasps and where more steps stop paying, per backbone.

Each backbone trains on nested subsets of the Perturbed ContactPose-like training grasps (the first
N in participant order, ``--grasps``) of a data profile (``--data-profile``, default the paper-size
world) with the sweep profile's training config (batch, object points, lr schedule over ``--steps``)
plus ``train.*`` overrides, in chunks of ``--every`` steps (`bench.studies.convergence.run_one`).
After each chunk it records, on a validation split that is not the test split (the grasps of the
last ``--val-participants`` participants of the training split that have no test grasp, in no
training subset), the NLL per term and as a share of chance (class weights of the whole pool of
training grasps, the same for every N, so the NLL compares across N), the contact F1, and the
joint error after refining a fixed set of ``--probe-samples`` Perturbed test samples (spread over
the test split, the same for every run) with the profile's refinement.

Writes ``<out>/data_scaling/<profile>-<data>-<world>/data_scaling.csv`` (one row per probe) and
``figures/data_scaling.{png,pdf}``, and prints per backbone the smallest N whose final validation
NLL is within ``--tolerance`` of chance of the largest N's (where more data stops paying) and,
per N, the step after which the NLL never improves by more than that (`convergence.plateau_step`).
Every (backbone, N, seed) trains in its own folder, so an interrupted study resumes and a finished
one is read back. The CSV also keeps the finished runs of earlier studies in the same folder that
trained with the same settings (`convergence.earlier_rows`): a study of one more backbone or size adds to it.
"""

from __future__ import annotations

import argparse
import logging
import re
import sys
from collections.abc import Collection, Sequence
from dataclasses import dataclass
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from bench.core.cli import shared_parser
from bench.core.experiments import EVAL_SETS, TRAIN_SET
from bench.report.plots import save_figure
from bench.studies.convergence import (
    StudyRun,
    add_training_arguments,
    earlier_rows,
    kept_line,
    plateau_step,
    provenance,
    run_one,
    training_setup,
)
from s2contact.data import DATA_PROFILES, SpreadSamples, build_dataset
from s2contact.data.grasp_folder import GraspFolder, PerturbedGraspDataset
from s2contact.data.registry import SampleSubset
from s2contact.train.trainer import SupervisedObjective
from s2contact.util.cli import HelpFormatter, parse_with_plugins, positive_int, refuses
from s2contact.util.device import resolve_device
from s2contact.util.io import write_text_atomic

log = logging.getLogger(__name__)
ALL = "all"  # in --grasps: every training grasp outside the validation participants
RUN_NAME = re.compile(r"(?P<backbone>\w+)-train_grasps(?P<n>\d+)-s(?P<seed>\d+)-[0-9a-f]{10}")  # `StudyRun.folder`'s names here


@dataclass(frozen=True)
class ParticipantSplit:
    """A grasp folder's training split cut by participant: `val`, the grasps of the validation
    `participants`, and `pool`, the other training grasps in participant order (the training
    subsets are its first N). Grasp ids index the folder."""

    pool: tuple[int, ...]
    val: tuple[int, ...]
    participants: tuple[int, ...]


def participant_split(folder: GraspFolder, val_participants: int) -> ParticipantSplit:
    """The last `val_participants` participants of the training split with no grasp in the test
    split (the world splits grasps at 80 %, so the test split's first participant may have
    training grasps too; it stays in the pool) hold out their grasps for validation."""
    meta = folder.index["grasps"]
    train = folder.split("train")
    in_test = {meta[g]["participant"] for g in folder.split("test")}
    order = list(dict.fromkeys(meta[g]["participant"] for g in train))
    eligible = [p for p in order if p not in in_test]
    if val_participants > len(eligible):
        raise ValueError(f"--val-participants {val_participants}: the training split has {len(eligible)} participants with no test grasp")
    held = set(eligible[len(eligible) - val_participants :])
    pool = tuple(g for g in train if meta[g]["participant"] not in held)
    if not pool:
        raise ValueError(f"--val-participants {val_participants}: no training grasp is left outside the validation participants")
    val = tuple(g for g in train if meta[g]["participant"] in held)
    return ParticipantSplit(pool, val, tuple(p for p in order if p in held))


def grasp_samples(ds: PerturbedGraspDataset, grasps: Collection[int], per_grasp: int | None = None) -> SampleSubset:
    """The samples of `ds` whose source grasp is in `grasps`, in `ds`'s order: all their
    perturbations, or the first `per_grasp` of each; selected from the grasp ids alone, no sample
    loaded."""
    source = np.asarray(ds.data["grasp"])
    indices = np.flatnonzero(np.isin(source, np.fromiter(grasps, dtype=np.int64)))
    if per_grasp is not None:
        ids = source[indices]
        order = np.argsort(ids, kind="stable")
        rank = np.empty(len(ids), dtype=np.int64)
        rank[order] = np.arange(len(ids)) - np.searchsorted(ids[order], ids[order])  # place among its grasp's samples
        indices = indices[rank < per_grasp]
    return SampleSubset(ds, indices)


def grasp_sizes(text: str, available: int) -> list[int]:
    """``"102,400,all"`` -> ``[102, 400, available]``, sorted and distinct; a size above `available`
    (the training grasps outside the validation participants) or below 1 is refused."""
    sizes = set()
    for word in (w.strip() for w in text.split(",")):
        if word == ALL:
            sizes.add(available)
            continue
        try:
            n = int(word)
        except ValueError:
            raise ValueError(f"--grasps {text}: {word!r} is not a whole number or {ALL!r}") from None
        if not 1 <= n <= available:
            raise ValueError(f"--grasps {text}: {n} is outside 1..{available}, the training grasps outside the validation participants")
        sizes.add(n)
    return sorted(sizes)


def data_plateau(sizes: Sequence[int], final_nll: Sequence[float], tolerance: float) -> int:
    """The smallest training size whose final validation NLL (share of chance) is within
    `tolerance` of the largest size's: past it, more data stops paying."""
    values = np.asarray(final_nll, dtype=float)
    return int(next(n for n, v in zip(sizes, values) if v <= values[-1] + tolerance))


def plot(df: pd.DataFrame, path: Path, provenance: str) -> Path:
    """Validation NLL / chance against steps (one line per backbone and N), and the final NLL /
    chance, contact F1 and refined joint error against N; means over seeds."""
    fig, axes = plt.subplots(1, 4, figsize=(14, 3.3), layout="constrained")
    sizes = sorted(df["train_grasps"].unique())
    styles = dict(zip(sizes, ["-", "--", "-.", ":", (0, (1, 3)), (0, (5, 1))] * len(sizes)))
    colours = {b: f"C{i}" for i, b in enumerate(df["backbone"].unique())}
    mean = df.groupby(["backbone", "train_grasps", "step"], sort=False).mean(numeric_only=True).reset_index()
    for (backbone, n), part in mean.groupby(["backbone", "train_grasps"], sort=False):
        axes[0].plot(part["step"], part["val_nll_share_of_chance"], color=colours[backbone], ls=styles[n], label=f"{backbone}, N={n}")
    axes[0].set(xlabel="training steps", ylabel="validation NLL / chance")
    final = mean[mean["step"] == mean["step"].max()]
    panels = (
        ("val_nll_share_of_chance", "final validation NLL / chance"),
        ("val_contact_f1", "final validation contact F1"),
        ("refined_joint_unaligned_mm", "refined joint error (mm, unaligned)"),
    )
    for (col, label), ax in zip(panels, axes[1:]):
        for backbone, part in final.groupby("backbone", sort=False):
            ax.plot(part["train_grasps"], part[col], color=colours[backbone], marker="o", label=backbone)
        ax.set(xlabel="training grasps N", ylabel=label, xscale="log")
        ax.set_xticks(sizes, [str(n) for n in sizes], minor=False)
        ax.minorticks_off()
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].axhline(1.0, color="grey", lw=0.6, ls="--")
    axes[3].axhline(df["before_joint_unaligned_mm"].iloc[0], color="grey", lw=0.6, ls="--")
    axes[0].legend(fontsize=5, ncol=2)
    axes[1].legend(fontsize=6)
    return save_figure(fig, path, provenance)


def summary(df: pd.DataFrame, tolerance: float) -> list[str]:
    """Per backbone: the final metrics per N, the step plateau per N, and the smallest N within
    `tolerance` of the largest N's final NLL."""
    lines = []
    for backbone, part in df.groupby("backbone", sort=False):
        mean = part.groupby(["train_grasps", "step"]).mean(numeric_only=True)
        sizes = sorted(part["train_grasps"].unique())
        finals = [mean.loc[n].iloc[-1] for n in sizes]
        for n, last in zip(sizes, finals):
            curve = mean.loc[n]
            step = plateau_step(list(curve.index), list(curve["val_nll_share_of_chance"]), tolerance)
            lines.append(
                f"{backbone} N={n}: NLL/chance {last['val_nll_share_of_chance']:.3f}, F1 {last['val_contact_f1']:.3f}, "
                f"refined {last['refined_joint_unaligned_mm']:.1f} mm (before {last['before_joint_unaligned_mm']:.1f}) "
                f"after {int(curve.index[-1])} steps; plateau at {step} steps"
            )
        enough = data_plateau(sizes, [f["val_nll_share_of_chance"] for f in finals], tolerance)
        lines.append(f"{backbone}: more data stops paying at N={enough} (final NLL/chance within {tolerance} of N={sizes[-1]}'s)")
    return lines


@refuses
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m bench.studies.data_scaling",
        description=__doc__.splitlines()[0],
        formatter_class=HelpFormatter,
        parents=[shared_parser("out", "profile", "world", "seeds", "device", "backbones", profile={"default": "converged"})],
    )
    add_training_arguments(
        ap,
        "training overrides, e.g. train.lr_schedule=step train.lr=0.003",
        "training steps per run",
        "plateaus: later gains of the NLL share below this",
    )
    ap.add_argument(
        "--data-profile", default="paper", choices=DATA_PROFILES, help="the world's size: paper (1,414 training grasps), quick (102), smoke"
    )
    ap.add_argument(
        "--grasps", default=f"102,200,400,800,{ALL}", help=f"training subset sizes N, comma-separated ({ALL}: every pool grasp)"
    )
    ap.add_argument("--val-participants", type=positive_int, default=5, help="last training participants held out for validation")
    args = parse_with_plugins(ap, argv, intermixed=True, writes="--out")
    try:
        profile, cfg, backbones = training_setup(args, keep_schedule=True)
        perturbed = build_dataset(*TRAIN_SET, profile=args.data_profile, world=args.world)
        if not isinstance(perturbed, PerturbedGraspDataset):
            raise ValueError(f"{perturbed!r} is not a grasp folder's Perturbed set: no participants to split by")
        split = participant_split(perturbed.folder, args.val_participants)
        sizes = grasp_sizes(args.grasps, len(split.pool))
    except (KeyError, ValueError) as err:
        ap.error(str(err.args[0]))
    device = resolve_device(args.device)
    root = args.out / "data_scaling" / f"{profile.name}-{args.data_profile}-{args.world}"
    test = EVAL_SETS["perturbed"]
    probe_set = SpreadSamples(build_dataset(test.dataset, test.split, profile=args.data_profile, world=args.world), args.probe_samples)
    val = grasp_samples(perturbed, split.val, perturbed.cfg.per_test)  # as many perturbations as a test grasp has
    # a grasp's perturbations share its labels: one each gives the pool's class weights
    val_objective = SupervisedObjective.for_training_set(grasp_samples(perturbed, split.pool, 1), cfg)
    key = {"data": args.data_profile, "world": args.world, "val_participants": split.participants, "probe": probe_set.indices}
    log.info("validation: participants %s, %d grasps; pool %d grasps", split.participants, len(split.val), len(split.pool))

    def study_run(backbone: str, n: int, seed: int) -> StudyRun:
        train = grasp_samples(perturbed, split.pool[:n])
        return StudyRun(backbone, seed, cfg, profile.eval, train, val, probe_set, key, {"train_grasps": n}, val_objective)

    def run_for(name: str) -> StudyRun | None:
        m = RUN_NAME.fullmatch(name)
        return None if m is None or int(m["n"]) > len(split.pool) else study_run(m["backbone"], int(m["n"]), int(m["seed"]))

    runs = [study_run(backbone, n, seed) for backbone in backbones for n in sizes for seed in range(args.seeds)]
    rows = []
    for run in runs:
        log.info("%s N=%d seed %d: %d steps", run.backbone, run.tags["train_grasps"], run.seed, args.steps)
        rows += run_one(run, root, device)
    kept, earlier = earlier_rows(root, runs, run_for)
    rows += kept
    df = pd.DataFrame(rows)
    write_text_atomic(root / "data_scaling.csv", df.to_csv(index=False))
    command = "python -m bench.studies.data_scaling " + " ".join(sys.argv[1:] if argv is None else argv)
    plot(df, root / "figures" / "data_scaling.png", provenance(command, earlier))
    print("\n".join(summary(df, args.tolerance)))
    if earlier:
        print(kept_line(earlier))
    print(f"wrote {root / 'data_scaling.csv'} and {root / 'figures' / 'data_scaling.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
