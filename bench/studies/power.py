"""``python -m bench.studies.power``: what each claim could resolve at other test-set sizes and seed counts, against the hours it costs.

For every claim with a target (its MDD at most a third of the paper's effect, `bench.report.claims`),
the records at ``--profile`` give its paired-bootstrap interval, and `Interval.mdd_at` carries that
spread to ``--samples`` test samples and ``--seed-counts`` seeds (the seeds' part of the variance
scales as 1 / seeds, the samples' part as 1 / samples). A semi-supervised row without records is
stood in for by the supervised row it starts from (`PROXIES`, named in the output): the same
network class on the same samples, so a spread of the same order. Before a profile has records of its
own (its training settings changed), ``--borrow-spread`` takes the spread from records trained
otherwise, and the output names each difference.

The cost is the sweep's work (`bench.core.work.sweep_work`: the networks ``bench.sweep all`` trains and the
evaluations it makes, counted as the sweep shares them) times unit costs measured here on this
machine (`measure_units`): seconds per training step of each backbone, per labelled frame of the
semi-supervised stage, per semi-supervised step, and per evaluated sample of each set (the oracle's
refinement at the set's evaluation settings). Writes ``<out>/power/<profile>/tradeoff.csv`` (one row
per claim, seed count and size: the MDD, the target, the hours of that set's evaluations and of the
whole sweep with that set at that size), ``units.csv`` and ``figures/tradeoff.{png,pdf}``, and prints
per test set the size each target needs and the sweep's hours with every set at its size.
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from pathlib import Path

import matplotlib.pyplot as plt
import pandas as pd
import torch

from backbones import build_contact_model
from bench.core.cli import shared_parser
from bench.core.experiments import EXPERIMENTS, SWEEP_PROFILES, SweepProfile
from bench.core.machine import cpu_model
from bench.core.recorded import EVALUATION_KEYS, TRAINING_KEYS, Recorded, records_of
from bench.core.runner import training_sets
from bench.core.store import RunStore, git_commit, short_commit
from bench.core.work import Work, sweep_hours, sweep_parts, sweep_work, units_file
from bench.report.bootstrap import Interval
from bench.report.claims.measured import claim_interval
from bench.report.claims.paper import CLAIMS, Claim, paper_effect, paper_margin
from bench.report.claims.power import MDD_TARGET_SHARE
from bench.report.claims.verdicts import NotTestable
from bench.report.plots import save_figure
from s2contact.data import SampleDataset, SpreadSamples
from s2contact.refine.evaluate import evaluate
from s2contact.train.pseudo import make_pseudo_labels
from s2contact.train.semi import EMATeacher, SemiSupervisedObjective
from s2contact.train.trainer import Objective, SupervisedObjective, TrainConfig, Trainer
from s2contact.util.cli import HelpFormatter, parse_with_plugins, positive_int, refuses
from s2contact.util.device import resolve_device
from s2contact.util.io import write_text_atomic

log = logging.getLogger(__name__)

# a semi-supervised row -> the supervised row it is pre-trained as (its stand-in where it has no records)
PROXIES = {"S2Contact": "GCN-Contact w/o semi", "semi-supervised": "w/o semi-supervised", "w/ semi": "w/o semi"}
# issue 26's MDD targets: GCN-Contact against the Baseline on Perturbed joints, S2Contact against
# ContactOpt on HO-3D-like joints, and an ADD-0.1D comparison (Table 4c's K* = 10 against K = 5: both rows
# supervised, so measured without a stand-in)
HEADLINE = {"t1-baseline:perturbed_joint_unaligned_mm": 1.2, "t2-contactopt:ho3d_joint_mm": 0.35, "t4c-lower-bound:ho3d_add_avg": 4.0}


def _timed(fn: Callable[[], object]) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def measure_units(work: Work, profile: SweepProfile, samples: int, steps: int, device: torch.device) -> dict[str, float]:
    """Seconds per unit of work on this machine, each after an untimed warm-up of the same code on
    one unit (first calls import and compile: seconds that a sweep pays once): a training step of
    each backbone (`steps` steps of the profile's training), a validated sample of each backbone
    (`samples` samples spread over the validation split), a labelled frame and a step of the
    semi-supervised stage (a labelling pass over `samples` frames, then `steps` steps), and an
    evaluated sample of each set (the oracle's refinement of `samples` samples spread over the set
    at its evaluation settings, in the evaluation's batches; the networks' forward passes are a
    small part of it)."""
    units: dict[str, float] = {}
    torch.manual_seed(0)
    train_spec = next(s for s in work.spec.values() if s.config.train is not None)
    train_set, val_set = training_sets(train_spec)
    train, val = SpreadSamples(train_set, steps * profile.train.batch_size), SpreadSamples(val_set, samples)

    def fit(model: torch.nn.Module, cfg: TrainConfig, n: int, objective: Callable[[TrainConfig], Objective]) -> float:
        one = replace(cfg, epochs=1, max_steps_per_epoch=n, warmup_steps=0)
        return _timed(lambda: Trainer(model, one, device).fit(train, objective(one)))

    for backbone in work.train_steps:
        model = build_contact_model(backbone)
        fit(model, profile.train, 1, lambda c: SupervisedObjective.for_training_set(train, c))  # warm-up
        units[f"train step {backbone}"] = fit(model, profile.train, steps, lambda c: SupervisedObjective.for_training_set(train, c)) / steps
        trainer, objective = Trainer(model, profile.train, device), SupervisedObjective.for_training_set(train, profile.train)
        trainer.validate(SpreadSamples(val_set, 1), objective)  # warm-up
        units[f"val sample {backbone}"] = _timed(lambda t=trainer, o=objective: t.validate(val, o)) / len(val)
        step, val_sample = units[f"train step {backbone}"], units[f"val sample {backbone}"]
        log.info("%s: %.2f s per training step, %.3f s per validated sample", backbone, step, val_sample)
    if work.semi_spec is not None:
        c = work.semi_spec.config
        assert c.backbone is not None and c.semi is not None and c.semi_train is not None and c.unlabelled_set is not None
        semi, pool = c.semi, c.dataset(*c.unlabelled_set)
        teacher = build_contact_model(c.backbone, **c.model).to(device)

        def label(frames: SampleDataset) -> float:
            cfg = semi.batch_config()
            return _timed(lambda: make_pseudo_labels(teacher, frames, semi.refine, semi.filters, cfg, semi.label_batch_size, device, 0, 0))

        label(SpreadSamples(pool, 1))  # warm-up
        frames = SpreadSamples(pool, samples)
        units["label frame"] = label(frames) / len(frames)
        student = build_contact_model(c.backbone, **c.model)

        def semi_objective(cfg: TrainConfig) -> Objective:
            supervised = SupervisedObjective.for_training_set(train, cfg)
            return SemiSupervisedObjective(supervised, EMATeacher(student, semi.ema_decay), frames, semi, cfg, device)

        seconds = fit(student, c.semi_train, steps, semi_objective)  # its epoch starts with a labelling pass of the frames
        units["semi step"] = max(seconds - units["label frame"] * len(frames), 0.0) / steps
        log.info("semi-supervised stage: %.2f s per labelled frame, %.2f s per step", units["label frame"], units["semi step"])
    for set_name, s in work.spec.items():
        full, cfg = s.config.dataset(*s.config.eval_sets[set_name]), s.config.eval_config(set_name)
        evaluate(None, SpreadSamples(full, 1), cfg, device, 0)  # warm-up
        ds = SpreadSamples(full, samples)
        units[f"eval sample {set_name}"] = _timed(lambda d=ds, e=cfg: evaluate(None, d, e, device, 0)) / len(ds)
        log.info("%s: %.2f s per evaluated sample", set_name, units[f"eval sample {set_name}"])
    return units


def target_of(claim: Claim) -> float:
    """The claim's MDD target: a third of the paper's effect beyond its bound (NaN where none)."""
    return paper_margin(claim, paper_effect(claim)) * MDD_TARGET_SHARE


def _trained_otherwise(recorded: Callable[[str], Recorded], claim: Claim) -> str:
    """The training settings in which the records `claim` reads differ from the profile's ('' where none)."""
    experiments = {claim.experiment, claim.b_experiment or claim.experiment}
    diffs = sorted(
        {
            f"{k} {held} (profile {want})"
            for e in experiments
            for k, pairs in recorded(e).changed.items()
            if k.startswith(TRAINING_KEYS)
            for held, want in pairs
        }
    )
    return f"borrowed from records trained with {', '.join(diffs)}" if diffs else ""


def intervals(store: RunStore, profile: SweepProfile, seeds: int, borrow: bool = False) -> list[tuple[Claim, Interval, str]]:
    """(claim, interval, stand-in note) of every claim with a target that the records can measure,
    a semi-supervised row without records stood in for by its `PROXIES` row; with `borrow`, records
    that differ from the profile in training settings (`TRAINING_KEYS`) give the spread, and the
    note names the differences."""
    recorded = records_of(store, profile, seeds, EVALUATION_KEYS + TRAINING_KEYS if borrow else EVALUATION_KEYS)
    out = []
    for claim in CLAIMS:
        if claim.untestable or not target_of(claim) > 0:
            continue
        borrowed = _trained_otherwise(recorded, claim)
        try:
            out.append((claim, claim_interval(claim, recorded)[0], borrowed))
            continue
        except NotTestable as why:
            a, b = (replace(side, row=PROXIES.get(side.row, side.row)) for side in (claim.a, claim.b))
            if (a.row, b.row) == (claim.a.row, claim.b.row) or (a.row, a.metric) == (b.row, b.metric):
                log.info("%s: %s", claim.key, why)
                continue
        try:
            iv = claim_interval(replace(claim, a=a, b=b, needs_pseudo_labels=False), recorded)[0]
        except NotTestable as why:
            log.info("%s: %s", claim.key, why)
            continue
        out.append((claim, iv, "; ".join(filter(None, (f"the spread of {a.row} vs {b.row}", borrowed)))))
    return out


def tradeoff(
    found: Sequence[tuple[Claim, Interval, str]],
    works: Mapping[int, Work],
    profile: SweepProfile,
    units: Mapping[str, float],
    sizes: Sequence[int],
) -> pd.DataFrame:
    """One row per claim, seed count (`works`' keys) and test-set size: the MDD there, the target,
    and the hours of that set's evaluations and of the whole sweep with that set at that size."""
    rows = []
    for seeds, work in works.items():
        for claim, iv, note in found:
            name = claim.a.metric.partition("_")[0]
            for n in sizes:
                rows.append(
                    {
                        "claim": claim.key,
                        "set": name,
                        "rows": f"{claim.a.row} vs {claim.b.row}",
                        "stand_in": note,
                        "seeds": seeds,
                        "samples": n,
                        "mdd": iv.mdd_at(n, seeds),
                        "target": target_of(claim),
                        "mdd_as_run": iv.mdd,
                        "samples_as_run": iv.samples,
                        "seeds_as_run": f"{iv.seeds[0]}/{iv.seeds[1]}",
                        "set_eval_hours": work.evaluations[name] * n * units[f"eval sample {name}"] / 3600,
                        "sweep_hours": sweep_hours(work, units, {name: n}),
                    }
                )
    return pd.DataFrame(rows)


def needs(found: Sequence[tuple[Claim, Interval, str]], seed_counts: Sequence[int]) -> pd.DataFrame:
    """Per claim and seed count: the test samples its target needs (`Interval.samples_for`; inf
    where the seeds' spread alone exceeds it) and the fewest seeds that can meet it, for the claims'
    own target and, for the `HEADLINE` comparisons, the issue's."""
    rows = []
    for seeds in seed_counts:
        for claim, iv, note in found:
            target, issue = target_of(claim), HEADLINE.get(claim.key, math.nan)
            row = {"claim": claim.key, "set": claim.a.metric.partition("_")[0], "stand_in": note, "seeds": seeds, "target": target}
            row |= {"samples_for_target": iv.samples_for(target, seeds), "seeds_for_target": iv.seeds_for(target)}
            row |= {"issue_target": issue, "samples_for_issue_target": iv.samples_for(issue, seeds) if issue > 0 else math.nan}
            rows.append(row)
    return pd.DataFrame(rows)


def headline_sizes(need: pd.DataFrame, work: Work) -> dict[str, float]:
    """Each set's size for its `HEADLINE` comparisons' issue targets at `work`'s seeds (the largest
    any of them needs; inf where the seeds alone cannot meet one); a set without one keeps its
    profile's size."""
    part = need[(need["seeds"] == work.seeds) & need["issue_target"].notna()]
    sizes: dict[str, float] = dict(work.set_sizes)
    for name, group in part.groupby("set"):
        sizes[str(name)] = float(group["samples_for_issue_target"].max())
    return sizes


def plot(df: pd.DataFrame, path: Path, provenance: str) -> Path:
    """One panel per `HEADLINE` comparison: its MDD against the hours its set's evaluations take at
    each size (the rest of the sweep, the same at every size, in the title), one line style per
    seed count; the issue's target dashed."""
    keys = [k for k in HEADLINE if k in set(df["claim"])]
    fig, axes = plt.subplots(1, max(len(keys), 1), figsize=(3.8 * max(len(keys), 1), 3.4), layout="constrained", squeeze=False)
    styles = dict(zip(sorted(df["seeds"].unique()), ["-", "--", ":", "-."]))
    for ax, key in zip(axes[0], keys):
        part = df[df["claim"] == key]
        rest = []
        for seeds, g in part.groupby("seeds"):
            ax.plot(g["set_eval_hours"], g["mdd"], color="C0", ls=styles[seeds], marker="o", ms=3, label=f"{seeds} seeds")
            rest.append(f"{(g['sweep_hours'] - g['set_eval_hours']).iloc[0]:.0f} h at {seeds} seeds")
            if seeds == min(styles):
                for n, x, y in zip(g["samples"], g["set_eval_hours"], g["mdd"]):
                    ax.annotate(str(n), (x, y), fontsize=5, xytext=(2, 2), textcoords="offset points")
        ax.axhline(HEADLINE[key], color="C3", ls="--", lw=0.8, label=f"target {HEADLINE[key]:g}")
        name = part["set"].iloc[0]
        ax.set(title=f"{part['rows'].iloc[0]}: {key.partition(':')[2]}\nthe rest of sweep all: {', '.join(rest)}", xscale="log")
        ax.set(xlabel=f"hours of the {name} evaluations (test samples marked)", ylabel="minimum detectable difference")
        ax.title.set_fontsize(7)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=6)
    return save_figure(fig, path, provenance)


@refuses
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m bench.studies.power",
        description=__doc__.splitlines()[0],
        formatter_class=HelpFormatter,
        parents=[shared_parser("out", "store", "profile", "seeds", "device", profile={"default": "converged"}, seeds={"default": 3})],
    )
    ap.add_argument("--samples", default="25,50,100,200,400,800,1600", help="test-set sizes, comma-separated")
    ap.add_argument("--seed-counts", default="3,5", help="seed counts, comma-separated")
    ap.add_argument("--measure", type=positive_int, default=32, help="samples (and frames) timed per set: one evaluation batch")
    ap.add_argument("--steps", type=positive_int, default=10, help="training steps timed per backbone")
    ap.add_argument("--budget-hours", type=float, default=16.0, help="the sweep's budget on this machine (issue 26: 16)")
    ap.add_argument(
        "--borrow-spread",
        action="store_true",
        help="take the spread from records trained with other settings (train., semi_train.: a profile without records of its own); "
        "the stand_in column names each difference",
    )
    args = parse_with_plugins(ap, argv, intermixed=True, writes="--out")
    try:
        sizes = sorted({positive_int(w) for w in args.samples.split(",")})
        seed_counts = sorted({positive_int(w) for w in args.seed_counts.split(",")})
    except (argparse.ArgumentTypeError, ValueError) as err:
        ap.error(f"--samples / --seed-counts: {err}")
    profile = SWEEP_PROFILES[args.profile]
    device = resolve_device(args.device)
    found = intervals(RunStore(args.store / "runs"), profile, args.seeds, args.borrow_spread)
    if not found:
        hint = "" if args.borrow_spread else " (--borrow-spread reads records trained otherwise)"
        ap.error(f"{args.store / 'runs'}: no record at profile {args.profile} measures a claim with a target{hint}")
    works = {s: sweep_work(EXPERIMENTS.values(), profile, s) for s in seed_counts}
    units = measure_units(works[seed_counts[0]], profile, args.measure, args.steps, device)
    root = units_file(args.out, profile).parent
    commit, cpu = short_commit(git_commit()), cpu_model()
    unit_df = pd.DataFrame({"unit": list(units), "seconds": list(units.values())}).assign(cpu=cpu, device=device.type, commit=commit)
    write_text_atomic(units_file(args.out, profile), unit_df.to_csv(index=False))
    df = tradeoff(found, works, profile, units, sizes).assign(cpu=cpu, commit=commit)
    write_text_atomic(root / "tradeoff.csv", df.to_csv(index=False))
    need = needs(found, seed_counts).assign(commit=commit)
    write_text_atomic(root / "needs.csv", need.to_csv(index=False))
    rows = []
    for seeds, work in works.items():
        for sizing, sized in (("profile", dict(work.set_sizes)), ("issue targets", headline_sizes(need, work))):
            parts = sweep_parts(work, units, sized) if all(math.isfinite(v) for v in sized.values()) else {}
            row = {"seeds": seeds, "sizing": sizing} | {f"samples {k}": v for k, v in sized.items()}
            rows.append(row | {f"hours {k}": v for k, v in parts.items()} | {"hours": sum(parts.values()) if parts else math.inf})
    chosen = pd.DataFrame(rows).assign(budget_hours=args.budget_hours, cpu=cpu, commit=commit)
    write_text_atomic(root / "choice.csv", chosen.to_csv(index=False))
    command = "python -m bench.studies.power " + " ".join(sys.argv[1:] if argv is None else argv)
    plot(df, root / "figures" / "tradeoff.png", f"{command}; commit {commit}; {cpu}")
    print(unit_df.to_string(index=False, float_format=lambda x: f"{x:.3f}"))
    print(need[need["issue_target"].notna()].to_string(index=False, float_format=lambda x: f"{x:.2f}"))
    with pd.option_context("display.width", 200, "display.max_columns", 30):
        print(chosen.drop(columns=["cpu", "commit"]).to_string(index=False, float_format=lambda x: f"{x:.1f}"))
    written = ", ".join(str(root / f) for f in ("tradeoff.csv", "needs.csv", "choice.csv", "units.csv", "figures/tradeoff.png"))
    print(f"wrote {written}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
