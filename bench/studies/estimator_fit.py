"""``python -m bench.studies.estimator_fit``: the simulated image-based estimator beside Table 2's Initial Pose row.

The estimator's magnitudes (`s2contact.data.estimator.EstimatorNoise`) are calibrated on the paper's
*before-refinement* numbers only: PA joint and mesh error, ADD-0.1D, coverage and intersection of
Hasson et al.'s estimates (Table 2, Initial Pose). This command reports those metrics for the first
world's estimator (`V1_ESTIMATOR`) and the image-based one (`EstimatorNoise()`) on the true frames of
an image-based evaluation set, the estimates redrawn `--replicates` times (fresh AR(1) draws per
sequence; mean and std over replicates, since one draw of a quick set is a handful of sequences),
and the true poses' own metrics (no error: where refinement towards the true contact would end).
Writes ``<out>/ceiling/estimator_initial-<world>.csv`` and ``<out>/ceiling/estimator_split.csv``: the share of
the world's grasp pose variance along the digits' closing paths, the rule that splits the
articulation error between the closing errors and the PCA residual (which no before-refinement
metric tells apart).

With ``--refine`` it runs the check instead (never a fitting target): the same redrawn estimates, and
each estimator's set as generated (one draw, what the sweeps evaluate), refined towards their true
contact (the oracle) with the profile's image-based setting, before and after beside Table 2's
Initial Pose and S2Contact rows, to ``<out>/ceiling/<set>_oracle-<world>.csv``.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import fields, replace
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from bench.core.cli import shared_parser
from bench.core.experiments import EVAL_SETS, SWEEP_PROFILES
from bench.report.published import published
from bench.report.tables import write_study
from s2contact.data import HandParams, Sample, SampleDataset, build_dataset
from s2contact.data.estimator import V1_ESTIMATOR, EstimatorNoise, closing_directions, draw_estimate
from s2contact.data.generate import pca_hand
from s2contact.data.video import HAND_NCOMPS, VideoDataset, generate_video
from s2contact.data.video import WORLDS as VIDEO_WORLDS
from s2contact.data.world import WorldVariant, get_world
from s2contact.hand.synthetic import PCA_FILE
from s2contact.refine.evaluate import EvalConfig, evaluate
from s2contact.util.cli import HelpFormatter, parse_with_plugins, positive_int, refuses
from s2contact.util.device import resolve_device
from s2contact.util.seeding import seed_for

ESTIMATORS: dict[str, EstimatorNoise] = {"v1": V1_ESTIMATOR, "image-based": EstimatorNoise()}
# no error at all: the true poses' own coverage and intersection, where refinement towards the true contact would end
EXACT = EstimatorNoise(**{f.name: 0.0 for f in fields(EstimatorNoise) if f.name.endswith(("_depth", "_image", "_rot", "_curl", "_pca"))})
PAPER_ROW, REFINED_ROW = "Initial Pose", "S2Contact"  # Table 2's rows: before refinement; the check's target
# evaluate()'s metric -> the paper's Table 2 column
METRICS = {
    "joint_mm": "joint",
    "mesh_mm": "mesh",
    "add_avg": "add_avg",
    "coverage": "coverage",
    "intersection_cm3": "intersection_mean",
    "intersection_cm3_sample_std": "intersection_std",
}


class Redrawn(SampleDataset):
    """The frames of a video set with the initial hand and object redrawn by `noise` (seeded per
    sequence and `replicate`), everything else as generated."""

    def __init__(self, base: SampleDataset, noise: EstimatorNoise, focal: float, replicate: int):
        self.name, self.split = base.name, base.split
        frames = [base[i] for i in range(len(base))]
        hand = pca_hand()
        self.samples: list[Sample] = []
        for seq in dict.fromkeys(s.meta["sequence"] for s in frames):
            seq_frames = [s for s in frames if s.meta["sequence"] == seq]
            rng = np.random.default_rng(seed_for(replicate, "estimator-redraw", seq))
            joints, obj_pose = np.stack([s.hand_joints for s in seq_frames]), np.stack([s.obj_pose for s in seq_frames]).astype(np.float64)
            hands, objs = draw_estimate(noise, rng, [s.hand_params for s in seq_frames], joints, obj_pose, focal)
            with torch.no_grad():
                out = hand(*HandParams.stack(hands))
            for f, s in enumerate(seq_frames):
                init = {"init_hand_params": hands[f], "init_hand_verts": out.vertices[f].numpy(), "init_hand_joints": out.joints[f].numpy()}
                self.samples.append(replace(s, **init, init_obj_pose=objs[f].astype(np.float32)))

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, index: int) -> Sample:
        return self.samples[index]


def closing_share() -> dict[str, float]:
    """The share of the grasp PCA's pose variance in the span of the digits' closing directions, and
    the residual std per coefficient (relative to `hand_curl`) that gives the articulation error that share."""
    explained = np.load(PCA_FILE)["explained"][:HAND_NCOMPS]
    directions = closing_directions(HAND_NCOMPS)
    basis = np.linalg.qr(directions.T)[0]  # (ncomps, 5) orthonormal
    share = float(np.sum(np.sum(basis**2, 1) * explained) / explained.sum())
    curl_var = float(np.sum(directions**2))  # pose variance per unit curl std, all digits
    return {"closing_share": share, "pca_over_curl": math.sqrt(curl_var * (1 - share) / (share * HAND_NCOMPS))}


def paper_row(refined: bool) -> dict[str, float]:
    """Table 2's Initial Pose row as the ``before_`` metrics, and with `refined` its S2Contact row as the after ones."""
    table = published("table2_ho3d")
    rows = [("before_", PAPER_ROW), *([("", REFINED_ROW)] if refined else [])]
    return {p + k: float(table.loc[row, c]) for p, row in rows for k, c in METRICS.items()}


def measure(ds: SampleDataset, cfg: EvalConfig, device: torch.device, refine: bool) -> dict[str, float]:
    """The metrics (`METRICS`) of `ds`'s initial estimates (``before_``) and, with `refine`, of the
    estimates refined towards the true contact with `cfg`'s setting."""
    cfg = cfg if refine else replace(cfg, refine=replace(cfg.refine, iterations=0))
    m = evaluate(None, ds, cfg, device).metrics
    return {p + k: m[p + k] for p in ("before_", *([""] if refine else [])) for k in METRICS}


def variant_with(world: WorldVariant, name: str, noise: EstimatorNoise) -> WorldVariant:
    """`world` with estimator `noise` (itself when it already has it: its folders are reused)."""
    return world if world.estimator == noise else replace(world, name=f"{world.name}+{name}-estimator", estimator=noise)


def generated_set(set_name: str, profile: str, world: WorldVariant) -> VideoDataset:
    """`set_name`'s set as generated in `world` (one draw of its estimator: what the sweeps evaluate)."""
    spec = EVAL_SETS[set_name]
    video = VIDEO_WORLDS[spec.dataset.removeprefix("synth_")]
    return VideoDataset(generate_video(video, spec.split, profile, variant=world), replace(video, noise=world.estimator), spec.split)


@refuses
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m bench.studies.estimator_fit",
        description=__doc__.splitlines()[0],
        formatter_class=HelpFormatter,
        parents=[shared_parser("out", "device", "world", profile={"default": "converged", "help": "sweep profile (data, image setting)"})],
    )
    image_sets = sorted(k for k, s in EVAL_SETS.items() if s.image)
    ap.add_argument("--set", default="ho3d", choices=image_sets, help="an image-based evaluation set")
    ap.add_argument("--replicates", type=positive_int, default=8, help="independent estimator draws of the set's true frames")
    ap.add_argument("--refine", action="store_true", help="refine towards the true contact instead: the check")
    args = parse_with_plugins(ap, argv, writes="--out")
    profile, spec, device = SWEEP_PROFILES[args.profile], EVAL_SETS[args.set], resolve_device(args.device)
    command = " ".join(["python -m bench.studies.estimator_fit", *(sys.argv[1:] if argv is None else argv)])
    truth = build_dataset(spec.dataset, spec.split, profile=profile.data, world=args.world)
    focal = VIDEO_WORLDS[spec.dataset.removeprefix("synth_")].rig.focal
    world = get_world(args.world)
    rows = [{"estimator": "paper", "replicate": "-", **paper_row(args.refine)}]
    if not args.refine:
        exact = measure(Redrawn(truth, EXACT, focal, 0), profile.image_eval, device, False)
        rows.append({"estimator": "none (the truth)", "replicate": "-", **exact})
    for name, noise in ESTIMATORS.items():
        draws = [measure(Redrawn(truth, noise, focal, r), profile.image_eval, device, args.refine) for r in range(args.replicates)]
        rows += [{"estimator": name, "replicate": stat, **getattr(pd.DataFrame(draws), stat)().to_dict()} for stat in ("mean", "std")]
        if args.refine:
            generated = generated_set(args.set, profile.data, variant_with(world, name, noise))
            rows.append({"estimator": name, "replicate": "generated", **measure(generated, profile.image_eval, device, True)})
    out = Path(args.out) / "ceiling"
    write_study(pd.DataFrame([closing_share()]).assign(command=command), out / "estimator_split.csv", command, [], digits=4)
    name = f"{args.set}_oracle-{args.world}.csv" if args.refine else f"estimator_initial-{args.world}.csv"
    write_study(pd.DataFrame(rows).assign(set=args.set, world=args.world, command=command), out / name, command, [])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
