"""``python -m bench.studies.ceiling``: what limits refinement towards the true contact (the oracle).

Refines the first ``--samples`` samples of an evaluation set (default: the Perturbed ContactPose-like
test set of a sweep profile; the image-based sets with the ``image`` setting) towards their true
contact, for each named input (which parts of the perturbation are kept: `INPUTS`) and each named
refinement setting (`SETTINGS`), and reports joint
error before and after (unaligned and Procrustes-aligned, the end with its standard error over the
samples) and the final refinement loss. Comparing
the loss found with the loss *at the truth* (input ``truth``, setting ``start``) tells an objective
whose minimum is not the true pose from an optimiser that does not reach it. Writes
``<out>/ceiling/<set>-<world>-<N>pts.csv``; docs/world.md's oracle-ceiling section reads them.
"""

from __future__ import annotations

import argparse
import json
import logging
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from bench.core.cli import shared_parser
from bench.core.experiments import EVAL_SETS, SWEEP_PROFILES
from bench.report.tables import write_study
from s2contact.data import FirstSamples, HandParams, Sample, SampleDataset, build_dataset
from s2contact.refine.diffcontact import REFINE_CONFIGS, RefineConfig
from s2contact.refine.evaluate import EvalConfig, evaluate
from s2contact.refine.pipeline import hand_model_for
from s2contact.util.cli import HelpFormatter, parse_with_plugins, positive_int, refuses
from s2contact.util.device import resolve_device

log = logging.getLogger(__name__)

Fields = Callable[[Sample], dict[str, np.ndarray]]  # the input parameters to take from the truth
INPUTS: dict[str, Fields] = {
    "as is": lambda s: {},
    "truth": lambda s: {k: getattr(s.hand_params, k) for k in ("global_orient", "pose", "transl")},
    "no pose noise": lambda s: {"pose": s.hand_params.pose},
    "only pose noise": lambda s: {k: getattr(s.hand_params, k) for k in ("global_orient", "transl")},
    # the synthetic PCA's last components carry no grasp variance: keep the noise on the first 10 only
    "pose noise on 10 components": lambda s: {"pose": np.concatenate([s.init_hand_params.pose[:10], s.hand_params.pose[10:]])},
}
PAPER_REFINE = REFINE_CONFIGS["contactpose"]
SETTINGS: dict[str, RefineConfig] = {
    "paper": PAPER_REFINE,
    "start": replace(PAPER_REFINE, iterations=0, restarts=1, perturb_first=False),  # the loss at the input itself
    "unperturbed first restart": replace(PAPER_REFINE, perturb_first=False),
    "no penetration": replace(PAPER_REFINE, penetration_weight=0.0),
    "1000 iterations": replace(PAPER_REFINE, iterations=1000),
    "image": REFINE_CONFIGS["image"],  # the image-based setting (HO-3D, DexYCB): hand and object, one restart
    "10 pose components": replace(PAPER_REFINE, pose_dims=10),  # the paper setting on the components grasps use
    "fine": REFINE_CONFIGS["fine"],  # ContactOpt's ContactPose setting: refining the captured grasp
    "fine start": replace(REFINE_CONFIGS["fine"], iterations=0),  # the `fine` loss (sharpened targets, no hand term) at the input
}


def standard_error(values: np.ndarray) -> float:
    """The standard error of the mean of per-sample `values` (NaN with fewer than two)."""
    values = np.asarray(values, dtype=np.float64)
    return float(values.std(ddof=1) / np.sqrt(len(values))) if len(values) > 1 else float("nan")


class PartlyTrue(SampleDataset):
    """A perturbed set whose input hands take the fields `INPUTS[name]` names from the truth."""

    def __init__(self, base: SampleDataset, fields: Fields):
        self.base, self.fields, self.name, self.split = base, fields, base.name, base.split

    def __len__(self) -> int:
        return len(self.base)

    def __getitem__(self, index: int) -> Sample:
        s = self.base[index]
        if s.init_hand_params is None or s.hand_params is None:
            raise ValueError(f"sample {s.meta.get('id')!r} has no perturbed input hand and true hand to mix")
        params = replace(s.init_hand_params, **self.fields(s))
        out = hand_model_for(**params.model_config())(*HandParams.stack([params]))
        verts, joints = (x[0].numpy().astype(np.float32) for x in (out.vertices, out.joints))
        return replace(s, init_hand_params=params, init_hand_verts=verts, init_hand_joints=joints)


def oracle_errors(
    ds: SampleDataset, inputs: list[str], settings: list[str], device: torch.device, batch_size: int = 32, obj_points: int = 2048
) -> pd.DataFrame:
    """One row per (input, setting): errors before / after and the final loss, means over `ds`,
    with `obj_points` object points per sample."""
    rows = []
    for name in inputs:
        for setting in settings:
            t0 = time.perf_counter()
            cfg = EvalConfig(batch_size=batch_size, obj_points=obj_points, refine=SETTINGS[setting])
            data = ds if name == "as is" else PartlyTrue(ds, INPUTS[name])  # "as is" also serves sets without perturbed inputs
            result = evaluate(None, data, cfg, device)
            keys = ("before_joint_unaligned_mm", "joint_unaligned_mm", "before_joint_mm", "joint_mm", "refine_loss")
            rows.append(
                {"input": name, "setting": setting, "samples": len(ds), "obj_points": obj_points, **{k: result.metrics[k] for k in keys}}
            )
            rows[-1] |= {f"{k}_se": standard_error(result.per_sample[k]) for k in ("joint_unaligned_mm", "joint_mm")}
            rows[-1]["seconds"] = time.perf_counter() - t0
            log.info("%s", json.dumps({k: round(v, 3) if isinstance(v, float) else v for k, v in rows[-1].items()}))
    return pd.DataFrame(rows)


@refuses
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m bench.studies.ceiling",
        description=__doc__.splitlines()[0],
        formatter_class=HelpFormatter,
        parents=[shared_parser("out", "device", "world", profile={"help": "the data profile of the set"})],
    )
    ap.add_argument("--set", default="perturbed", choices=sorted(EVAL_SETS), help="an evaluation set (image sets: use --settings image)")
    ap.add_argument("--samples", type=positive_int, default=32, help="the set's first N samples")
    ap.add_argument("--obj-points", type=positive_int, default=2048, help="object points per sample (the paper's 2,048)")
    ap.add_argument("--inputs", default="as is,truth", help=f"comma-separated, of: {', '.join(INPUTS)}")
    ap.add_argument("--settings", default="paper,start", help=f"comma-separated, of: {', '.join(SETTINGS)}")
    args = parse_with_plugins(ap, argv, writes="--out")
    inputs, settings = ([w.strip() for w in text.split(",") if w.strip()] for text in (args.inputs, args.settings))
    for given, known, what in ((inputs, INPUTS, "--inputs"), (settings, SETTINGS, "--settings")):
        bad = [w for w in given if w not in known]
        if not given:
            ap.error(f"{what}: names nothing; give some of: {', '.join(known)}")
        if bad:
            ap.error(f"{what}: unknown {bad[0]!r}; known: {', '.join(known)}")
    spec = EVAL_SETS[args.set]
    ds = FirstSamples(build_dataset(spec.dataset, spec.split, profile=SWEEP_PROFILES[args.profile].data, world=args.world), args.samples)
    df = oracle_errors(ds, inputs, settings, resolve_device(args.device), obj_points=args.obj_points).assign(world=args.world)
    name = f"{args.set}-{args.world}-{args.obj_points}pts.csv"
    write_study(df, Path(args.out) / "ceiling" / name, "python -m bench.studies.ceiling", argv)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
