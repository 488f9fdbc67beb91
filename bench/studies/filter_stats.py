"""Where the pseudo-label filters' thresholds fall on a dataset: `python -m bench.studies.filter_stats`.

Scores every frame of a video split three times, at its ground-truth pose, at the estimator's
initial pose, and at that estimate refined towards the frame's true contact with the semi-supervised
stage's refinement (`SemiConfig.refine`: what a perfect teacher's pseudo label would be; the synthetic
world knows the contact of its "unlabelled" frames), with each filter of `s2contact.train.filters` (and the
SSIM filter on the whole frame too). Writes the 10th / 50th / 90th percentiles and the share each
threshold keeps to ``<out>/filter_stats.csv``, and for the refined poses whether each filter keeps
the better labels: the mean joint error (mm, unaligned) of the poses it keeps and of those it
rejects (``kept_hand_mm`` / ``rejected_hand_mm``). These are the measurements behind the units
chosen for t_dist and t_pen (README "Semi-supervised S2Contact").

With ``--teacher RUN`` the refined poses are instead the semi-supervised stage's own first labelling
pass with that run's trained network as the teacher (`s2contact.train.pseudo.make_pseudo_labels`: its
predicted contact, the stage's refinement, seed and epoch 0), the labels the filters actually judge;
their rows add the contact F1 of the kept and the rejected labels, and every refined row gives the
threshold `s2contact.train.filters.calibrated` places on those candidates (``calibrated``, ``--keep``: the
share a threshold keeps at least). The converged profile's thresholds come from this command.
"""

from __future__ import annotations

import argparse
import logging
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from bench.core.cli import shared_parser
from bench.core.experiments import SWEEP_PROFILES, SweepProfile, get_experiment
from bench.core.run_config import set_key
from bench.core.runner import model_dir, recorded_network, trained_model
from bench.core.store import git_commit, short_commit
from s2contact.data import SampleDataset, SpreadSamples, build_dataset
from s2contact.data.batch import BatchConfig, hand_faces
from s2contact.data.registry import get_dataset_spec
from s2contact.geometry.metrics import joint_error_mm
from s2contact.refine.diffcontact import RefineConfig
from s2contact.refine.pipeline import predict_and_refine
from s2contact.train.filters import FILTERS, FilterConfig, PoseCandidate, calibrated
from s2contact.train.pseudo import make_pseudo_labels
from s2contact.train.semi import SemiConfig
from s2contact.train.trainer import CHECKPOINT
from s2contact.util.cli import parse_logged, positive_int, refuses
from s2contact.util.io import write_text_atomic
from s2contact.util.logs import progress

log = logging.getLogger(__name__)


EVERY = "every filter"  # the rows of all the filters together
EVERY_CALIBRATED = "every filter, calibrated"  # the same on the refined poses at the calibrated thresholds
REFINED = "refined (true contact)"
TEACHER = "refined (teacher)"


def refined_poses(ds: SampleDataset, refine: RefineConfig, batch_cfg: BatchConfig, batch_size: int, seed: int = 0) -> list[tuple]:
    """Per frame (hand vertices (778, 3), object vertices (V, 3), hand joints (21, 3)): the initial
    estimate refined towards the frame's true contact (`hidden_contact` on splits without labels)."""
    g = torch.Generator().manual_seed(seed)
    out = []
    for start in progress(range(0, len(ds), batch_size), desc=f"refining {ds.name} {ds.split}", leave=False):
        samples = []
        for i in range(start, min(start + batch_size, len(ds))):
            s = ds[i]
            if s.hand_contact is None and hasattr(ds, "hidden_contact"):
                hand_c, obj_c = ds.hidden_contact(i)
                s = replace(s, hand_contact=hand_c, obj_contact=obj_c)
            samples.append(s)
        step = predict_and_refine(None, samples, batch_cfg, refine, torch.device("cpu"), g, seed)
        r = step.result
        for b, s in enumerate(samples):
            obj = r.move_object(b, torch.as_tensor(s.input_obj_verts)).numpy()
            out.append((r.vertices[b].numpy(), obj, r.joints[b].numpy()))
    return out


def teacher_poses(teacher: torch.nn.Module, ds: SampleDataset, semi: SemiConfig, seed: int) -> tuple[list[tuple], list[dict]]:
    """The semi-supervised stage's first labelling pass with `teacher`: per frame the refined
    (hand vertices, object vertices, hand joints) and the label's quality (`label_quality`)."""
    cpu = torch.device("cpu")
    labels = make_pseudo_labels(teacher, ds, semi.refine, semi.filters, semi.batch_config(), semi.label_batch_size, cpu, seed, 0)
    return [(p.hand_verts, p.obj_verts, p.hand_joints) for p in labels.labels], [p.quality for p in labels.labels]


def filter_stats(
    dataset: str,
    split: str,
    profile: str,
    cfg: FilterConfig = FilterConfig(),
    root: Path | None = None,
    semi: SemiConfig = SemiConfig(),
    teacher: torch.nn.Module | None = None,
    seed: int = 0,
    keep: float = 0.5,
    frames: int | None = None,
) -> pd.DataFrame:
    """One row per (filter, pose): percentiles of the score, the share kept by its threshold and, on
    refined poses, the hand error of the kept and the rejected ones and the threshold calibrated to
    keep at least `keep` of them (`root`: a real dataset's folder or a synthetic cache; `semi`: the
    refinement and teacher input of the semi-supervised stage; `teacher`: refine towards its
    predicted contact, as that stage does, instead of the true contact; `frames`: that many frames
    spread over the split, None: all). The rows of the filters together (``every filter``) give the
    share of the refined poses that all of `cfg`'s thresholds keep: the stage's acceptance rate; the
    row ``every filter, calibrated`` the share that the calibrated thresholds keep together."""
    ds = build_dataset(dataset, split, profile=profile, root=root)
    ds = ds if frames is None else SpreadSamples(ds, frames)
    full = FilterConfig(**{**cfg.__dict__, "ssim_crop": False})
    refined_name = REFINED if teacher is None else TEACHER
    quality: list[dict] = []
    if teacher is None:
        refined = refined_poses(ds, semi.refine, semi.batch_config(), semi.label_batch_size)
    else:
        refined, quality = teacher_poses(teacher, ds, replace(semi, filters=cfg), seed)
    rows: dict[tuple[str, str], list[float]] = {}
    errors: list[float] = []  # refined poses' joint error, frame by frame
    for i in progress(range(len(ds)), desc=f"scoring {dataset} {split}"):
        s = ds[i]
        faces = hand_faces((s.init_hand_params or s.hand_params).model).numpy()
        hand_r, obj_r, joints_r = refined[i]
        poses = {
            "ground truth": (s.hand_verts, s.obj_verts),
            "initial estimate": (s.input_hand[0], s.input_obj_verts),
            refined_name: (hand_r, obj_r),
        }
        if s.hand_joints is not None:
            errors.append(float(joint_error_mm(joints_r[None], s.hand_joints[None], aligned=False)[0]))
        for pose, (hand, obj) in poses.items():
            c = PoseCandidate(s, hand, faces, obj)
            for f in FILTERS.values():
                rows.setdefault((f.name, pose), []).append(f.score(c, cfg))
            rows.setdefault(("ssim full frame", pose), []).append(FILTERS["ssim"].score(c, full))
    per_frame = {"hand_mm": np.asarray(errors)}
    if quality and all("contact_f1" in q for q in quality):
        per_frame["contact_f1"] = np.asarray([q["contact_f1"] for q in quality])
    every = replace(cfg, **{f.enabled: True for f in FILTERS.values()})  # every filter is scored here
    cal = calibrated(every, {name: rows[(name, refined_name)] for name in FILTERS}, keep)
    out = []
    for (name, pose), values in rows.items():
        f, v = FILTERS[name.split()[0]], np.asarray(values)
        threshold = getattr(cfg, f.threshold)
        kept = v <= threshold
        p10, p50, p90 = np.percentile(v, [10, 50, 90])
        row = {"filter": name, "unit": f.unit, "pose": pose, "frames": len(v), "p10": p10, "p50": p50, "p90": p90}
        row |= {"threshold": threshold, "kept_pct": float(np.mean(kept) * 100)}
        if pose == refined_name:
            row["calibrated"] = getattr(cal, f.threshold) if name in FILTERS else np.nan
            row |= kept_and_rejected(per_frame, kept)
        out.append(row)
    together = [(EVERY, pose, cfg) for pose in dict.fromkeys(p for _, p in rows)] + [(EVERY_CALIBRATED, refined_name, cal)]
    for name, pose, thresholds in together:
        kept = np.logical_and.reduce([np.asarray(rows[(n, pose)]) <= getattr(thresholds, FILTERS[n].threshold) for n in FILTERS])
        row = {"filter": name, "unit": "", "pose": pose, "frames": len(kept), "kept_pct": float(np.mean(kept) * 100)}
        out.append(row | (kept_and_rejected(per_frame, kept) if pose == refined_name else {}))
    return pd.DataFrame(out)


def kept_and_rejected(per_frame: dict[str, np.ndarray], kept: np.ndarray) -> dict[str, float]:
    """The mean of each per-frame quality over the kept and over the rejected frames (NaN: none)."""
    out = {}
    for key, e in per_frame.items():
        if len(e) == len(kept):
            out |= {f"kept_{key}": float(e[kept].mean()) if kept.any() else np.nan}
            out |= {f"rejected_{key}": float(e[~kept].mean()) if (~kept).any() else np.nan}
    return out


def row_network(store: Path, row: str, profile: SweepProfile) -> torch.nn.Module:
    """The trained model of ``EXPERIMENT:ROW`` at `profile`, seed 0, from `store`'s models/ (trained
    by a sweep or ``bench.train_row``); ValueError naming what is missing."""
    experiment, sep, name = row.partition(":")
    if not sep:
        raise ValueError(f"{row!r} is not EXPERIMENT:ROW (e.g. 'ho3d:GCN-Contact w/o semi')")
    try:
        specs = {s.name: s for s in get_experiment(experiment).specs(profile, 1)}
    except KeyError as err:
        raise ValueError(str(err.args[0])) from None
    if name not in specs or specs[name].config.train is None:
        trained = ", ".join(n for n, s in specs.items() if s.config.train)
        raise ValueError(f"{experiment} has no trained row {name!r}; its trained rows: {trained}")
    spec = specs[name]
    if spec.config.semi is not None:
        raise ValueError(f"{name!r} is semi-supervised: the teacher of its stage is its pre-trained row")
    path = model_dir(store, spec) / CHECKPOINT
    if not path.is_file():
        how = f"python -m bench.train_row {experiment} --row '{name}' --profile {profile.name} --out {store}"
        raise ValueError(f"{path} does not exist: train it first ({how})")
    return trained_model(store, spec)


@refuses
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m bench.studies.filter_stats",
        description=__doc__.splitlines()[0],
        parents=[shared_parser("out", "store", profile={"help": "sweep profile: data size and refinement"})],
    )
    ap.add_argument("--dataset", default="synth_ho3d")
    ap.add_argument("--split", default="train")
    ap.add_argument(
        "--teacher",
        metavar="RUN",
        help="a trained run of the store (e.g. ho3d/GCN-Contact-w-o-semi-s0-2dfbd6ae77): "
        "refine towards its predicted contact, as the semi-supervised stage's first labelling pass does",
    )
    ap.add_argument(
        "--teacher-row",
        metavar="EXPERIMENT:ROW",
        help="the trained model of a row at --profile, seed 0, from the store's models/ (e.g. 'ho3d:GCN-Contact w/o semi' "
        "after python -m bench.train_row), without a run record",
    )
    ap.add_argument("--frames", type=positive_int, help="that many frames spread over the split (default: all)")
    ap.add_argument("--keep", type=float, default=0.5, help="calibrated thresholds keep at least this share of the refined candidates")
    args = parse_logged(ap, argv, writes="--out")
    if not 0.0 < args.keep <= 1.0:
        ap.error(f"--keep must lie in (0, 1], got {args.keep}")
    try:
        spec = get_dataset_spec(args.dataset)
    except KeyError as err:
        ap.error(f"--dataset: {err.args[0]}")
    if args.split not in spec.splits:
        ap.error(f"--split {args.split!r}: {args.dataset} has the splits {', '.join(spec.splits)}")
    profile = SWEEP_PROFILES[args.profile]
    semi = profile.semi  # the sweep profile's refinement, teacher input and thresholds
    teacher, seed, stem = None, 0, "filter_stats"
    if args.teacher is not None and args.teacher_row is not None:
        ap.error("--teacher and --teacher-row name one teacher each: give one")
    if args.teacher is not None:
        try:
            teacher, spec = recorded_network(args.store, args.teacher)
        except ValueError as err:
            ap.error(f"--teacher: {err}")
        seed, stem = spec.seed, f"filter_stats_{args.profile}_teacher"
    if args.teacher_row is not None:
        try:
            teacher = row_network(args.store, args.teacher_row, profile)
        except ValueError as err:
            ap.error(f"--teacher-row: {err}")
        stem = f"filter_stats_{args.profile}_teacher"
    size = profile.sets.get(set_key(args.dataset, args.split))  # the profile's own size of the set, as its runs read it
    data_profile = size.profile if size is not None and size.profile else profile.data
    frames = args.frames or (size.samples if size is not None else None)
    df = filter_stats(
        args.dataset, args.split, data_profile, semi.filters, semi=semi, teacher=teacher, seed=seed, keep=args.keep, frames=frames
    )
    df = df.assign(teacher=args.teacher or args.teacher_row or "", data_profile=data_profile, commit=short_commit(git_commit()))
    path = write_text_atomic(args.out / f"{stem}.csv", df.to_csv(index=False))
    print(df.to_string(index=False, float_format=lambda x: f"{x:.3f}"))
    log.info("wrote %s", path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
