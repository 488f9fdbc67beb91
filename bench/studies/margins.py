"""``python -m bench.studies.margins EXPERIMENT``: each row's distance from the floor and towards the ceiling.

A trained row means something only when it clears what a network without training reaches through
the same refinement, and how much of the way to the oracle it goes says what is left to learn. For
every row of an experiment that has an untrained reference (Table 1: ``untrained GCN-Contact``) and
the oracle, over the recorded seeds, per metric (lower is better):

- ``margin``: mean over seeds of (reference − row), each seed against the reference's same seed
  (the same test draws); ``margin_std`` its standard deviation over seeds; ``sigmas`` their ratio
  (the issue's test: more than 3);
- ``gap_closed``: (before − row) / (before − oracle), the share of the way from the unrefined input
  to refinement towards the true contact, means over seeds; empty where the oracle is not below
  "before" (a set refined from the truth has no gap to close).

Writes ``<out>/margins/<experiment>.csv``; README "Results in this repository" quotes it.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import numpy as np
import pandas as pd

from bench.core.cli import shared_parser
from bench.core.experiments import EXPERIMENTS, ORACLE, SWEEP_PROFILES, get_experiment
from bench.core.recorded import matching_records
from bench.core.store import RunRecord, RunStore
from bench.report.tables import write_study
from s2contact.util.cli import HelpFormatter, parse_with_plugins, refuses

log = logging.getLogger(__name__)

DEFAULT_METRICS = ("perturbed_joint_unaligned_mm", "contactpose_joint_unaligned_mm")


def margins(rows: dict[str, list[RunRecord]], reference: str, metrics: tuple[str, ...]) -> pd.DataFrame:
    """The module docstring's columns for every row of `rows` (records by row, as
    `bench.core.recorded.matching_records` gives them) but the reference and the oracle."""
    if reference not in rows:
        raise ValueError(f"no records of the reference row {reference!r}; rows recorded: {', '.join(rows) or 'none'}")
    if ORACLE.name not in rows:
        raise ValueError(f"no records of the oracle row {ORACLE.name!r}: the gap to close is undefined")
    recorded = {k for records in rows.values() for r in records for k in r.metrics}
    unknown = [m for m in metrics if m not in recorded]
    if unknown or not metrics:
        raise ValueError(
            f"--metrics: {', '.join(unknown) or 'none given'}: not a metric of these records (e.g. {', '.join(sorted(recorded)[:4])})"
        )
    by_seed = {name: {r.seed: r.metrics for r in records} for name, records in rows.items()}
    out = []
    for name, seeds in by_seed.items():
        if name in (reference, ORACLE.name):
            continue
        for metric in metrics:
            before = metric.replace("_joint", "_before_joint").replace("_mesh", "_before_mesh")
            paired = sorted(s for s in seeds if s in by_seed[reference] and metric in seeds[s])
            if not paired:
                continue
            d = np.array([by_seed[reference][s][metric] - seeds[s][metric] for s in paired])
            value = np.mean([seeds[s][metric] for s in paired])
            start = np.mean([seeds[s][before] for s in paired])
            oracle = np.mean([m[metric] for m in by_seed[ORACLE.name].values()])
            std = float(d.std(ddof=1)) if len(d) > 1 else np.nan
            out.append(
                {
                    "row": name,
                    "metric": metric,
                    "seeds": len(paired),
                    "value": value,
                    "margin": float(d.mean()),
                    "margin_std": std,
                    "sigmas": float(d.mean() / std) if std > 0 else np.nan,
                    "gap_closed": float((start - value) / (start - oracle)) if start > oracle else np.nan,
                }
            )
    return pd.DataFrame(out)


@refuses
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m bench.studies.margins",
        description=__doc__.splitlines()[0],
        formatter_class=HelpFormatter,
        parents=[shared_parser("out", "store", profile={"default": "converged"}, seeds={"default": 3})],
    )
    ap.add_argument("experiment", choices=sorted(EXPERIMENTS))
    ap.add_argument("--reference", default="untrained GCN-Contact", help="the untrained row every trained row is measured against")
    ap.add_argument("--metrics", default=",".join(DEFAULT_METRICS), help="comma-separated run metrics (lower is better)")
    args = parse_with_plugins(ap, argv, writes="--out")
    get_experiment(args.experiment)
    rows = matching_records(RunStore(args.store / "runs"), args.experiment, SWEEP_PROFILES[args.profile], args.seeds).rows
    try:
        df = margins(rows, args.reference, tuple(m.strip() for m in args.metrics.split(",") if m.strip()))
    except ValueError as err:
        ap.error(str(err))
    write_study(df, Path(args.out) / "margins" / f"{args.experiment}.csv", "python -m bench.studies.margins", argv, digits=3)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
