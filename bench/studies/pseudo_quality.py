"""``python -m bench.studies.pseudo_quality EXPERIMENT``: does each pseudo-label filter keep the better labels?

The synthetic world knows the truth of its "unlabelled" frames, so every labelling pass of the
semi-supervised stage records how good its labels are (`s2contact.train.pseudo.LabellingPass.stats`): the
refined hand's joint error (``hand_mm``, mm, unaligned; lower is better) and the contact map's F1
against the hidden true contact (``contact_f1``; higher is better), as means over the labels the
filters accept and reject, all together and filter by filter. For every semi-supervised row of an
experiment, over its recorded seeds and epochs (one labelling pass each), per filter (``all``: the
whole set) and quality:

- ``passes``: the labelling passes where the filter both kept and dropped labels (only those compare);
- ``kept`` / ``dropped``: the mean quality of the kept and of the dropped labels over those passes;
- ``advantage``: how much better the kept labels are, in the quality's unit (positive: better);
- ``better_share``: the share of the passes in which the kept labels were the better ones;
- ``verdict``: ``keeps better`` (every pass), ``keeps worse`` (none) or ``mixed``.

``kept_per_pass`` is the mean number of labels the filter kept of ``candidates``. Writes
``<out>/pseudo_quality/<experiment>.csv``; README "Results in this repository" quotes it.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import numpy as np
import pandas as pd

from bench.core.cli import shared_parser
from bench.core.experiments import EXPERIMENTS, SWEEP_PROFILES, get_experiment
from bench.core.recorded import matching_records
from bench.core.store import RunRecord, RunStore
from bench.report.tables import write_study
from s2contact.train.filters import FILTERS
from s2contact.util.cli import HelpFormatter, parse_with_plugins, refuses

log = logging.getLogger(__name__)

QUALITIES = {"hand_mm": -1.0, "contact_f1": 1.0}  # quality → sign that makes "better" positive
ALL = "all"


def _sides(stage: dict, flt: str, quality: str) -> tuple[float | None, float | None, float]:
    """(kept mean, dropped mean, kept count) of one labelling pass's `stage` stats for `flt`."""
    if flt == ALL:
        kept, dropped, count = f"accepted_{quality}", f"rejected_{quality}", stage.get("pseudo_accepted", np.nan)
    else:
        kept, dropped = f"{flt}_passed_{quality}", f"{flt}_rejected_{quality}"
        count = stage.get("pseudo_candidates", np.nan) - stage.get(f"rejected_{flt}", np.nan)
    return stage.get(kept), stage.get(dropped), count


def filter_quality(rows: dict[str, list[RunRecord]]) -> pd.DataFrame:
    """The module docstring's columns for every row of `rows` (records by row, `bench.core.recorded.matching_records`)
    that has a semi-supervised history."""
    out = []
    for name, records in rows.items():
        stages = [h.stage for r in records for h in r.extra.semi_history or () if h.stage]
        if not stages:
            continue
        enabled = [f.name for f in FILTERS.values() if any(f"rejected_{f.name}" in s for s in stages)]
        for flt in (ALL, *enabled):
            for quality, sign in QUALITIES.items():
                sides = [_sides(s, flt, quality) for s in stages]
                both = [(k, d) for k, d, _ in sides if k is not None and d is not None]
                advantage = [sign * (k - d) for k, d in both]
                share = float(np.mean([a > 0 for a in advantage])) if both else np.nan
                out.append(
                    {
                        "row": name,
                        "filter": flt,
                        "quality": quality,
                        "seeds": len(records),
                        "passes": len(both),
                        "candidates": float(np.mean([s.get("pseudo_candidates", np.nan) for s in stages])),
                        "kept_per_pass": float(np.mean([c for _, _, c in sides])),
                        "kept": float(np.mean([k for k, _ in both])) if both else np.nan,
                        "dropped": float(np.mean([d for _, d in both])) if both else np.nan,
                        "advantage": float(np.mean(advantage)) if both else np.nan,
                        "better_share": share,
                        "verdict": "" if not both else "keeps better" if share == 1.0 else "keeps worse" if share == 0.0 else "mixed",
                    }
                )
    return pd.DataFrame(out)


@refuses
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m bench.studies.pseudo_quality",
        description=__doc__.splitlines()[0],
        formatter_class=HelpFormatter,
        parents=[shared_parser("out", "store", profile={"default": "converged"}, seeds={"default": 3})],
    )
    ap.add_argument("experiment", choices=sorted(EXPERIMENTS))
    args = parse_with_plugins(ap, argv, writes="--out")
    get_experiment(args.experiment)
    df = filter_quality(matching_records(RunStore(args.store / "runs"), args.experiment, SWEEP_PROFILES[args.profile], args.seeds).rows)
    if df.empty:
        ap.error(f"{args.experiment} at {args.profile}: no semi-supervised run is recorded in {args.store / 'runs'}")
    write_study(df, Path(args.out) / "pseudo_quality" / f"{args.experiment}.csv", "python -m bench.studies.pseudo_quality", argv, digits=3)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
