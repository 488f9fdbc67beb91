"""The claims report: every claim on the records (`check_claims`) or on the paper's own numbers
(`check_on_paper`), as markdown with its power by table, written as ``claims.md`` / ``.tex`` (`write_claims`)."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pandas as pd

from bench.core.experiments import SweepProfile
from bench.core.recorded import records_of
from bench.core.store import RunStore
from bench.report.bootstrap import improvement
from bench.report.claims.cost import evaluate_cost_claims, read_cost_tables
from bench.report.claims.measured import evaluate_claim
from bench.report.claims.paper import CLAIMS, PAPER_SOURCE, _paper_values, misprint
from bench.report.claims.records import legacy_note
from bench.report.claims.tex import latex
from bench.report.claims.verdicts import EQUIVALENCE_MARGIN, NOT_TESTABLE, VERDICTS, verdict
from s2contact.util.io import write_text_atomic

log = logging.getLogger(__package__)  # the package's logger, bench.report.claims


def check_claims(out: Path, profile: SweepProfile, seeds: int) -> pd.DataFrame:
    """Every claim against the records under `out` (and its cost tables): one row per claim."""
    recorded = records_of(RunStore(out / "runs"), profile, seeds)
    cost = evaluate_cost_claims(*read_cost_tables(out))
    return pd.DataFrame([evaluate_claim(c, recorded) for c in CLAIMS] + cost.to_dict("records"))


def check_on_paper() -> pd.DataFrame:
    """Every claim on the paper's own numbers (point values: holds or contradicted); not testable
    where the paper prints one side nowhere or the claim rests on a misprint (`PAPER_MISPRINTS`)."""
    rows = []
    for c in CLAIMS:
        a, b = _paper_values(c)
        row = {"claim": c.text, "key": c.key, "line": c.line, "table": c.experiment, "metric": c.a.metric, "bound": c.bound.describe()}
        if a is None or b is None or misprint(c):
            why = f"rests on a misprint: {misprint(c)}" if misprint(c) else "the paper prints no value for one side"
            rows.append(row | {"status": NOT_TESTABLE, "effect": np.nan, "paper": "", "why": why})
            continue
        e = improvement(a, b, c.lower_is_better, relative=False)
        rows.append(
            row | {"bound": c.bound.describe(b), "status": verdict(e, e, c.bound, b), "effect": e, "paper": f"{a:g} vs {b:g}", "why": ""}
        )
    return pd.DataFrame(rows)


INTRO = (
    "Tests: `effect > m` and `effect < m` (the interval beyond or below m: holds; on the other side: contradicted; "
    "containing m: inconclusive); a stated magnitude, `reaching X`, holds where the interval excludes 0 and reaches the "
    "smallest value that rounds to X, is contradicted where it lies below that, and inconclusive where it holds both 0 "
    f"and X; `gains nothing` is `effect < {EQUIVALENCE_MARGIN:.0%} of B` (non-inferiority at a margin declared before the "
    f"data: {EQUIVALENCE_MARGIN:.0%} of the reference row B's mean), `similar` is `|effect| < {EQUIVALENCE_MARGIN:.0%} of B` "
    "(equivalence: holds where the whole interval lies inside). "
    "Cost: counts are exact; times carry a t interval over repeats timed interleaved in one process; memory names where "
    "it was measured."
)


def markdown(df: pd.DataFrame, title: str, command: str, note: str = "") -> str:
    lines = [f"# {title}", "", f"`{command}`; line numbers refer to the paper's LaTeX source (`{PAPER_SOURCE}`).", "", INTRO, ""]
    lines += [note, ""] if note else []
    if "low" in df:
        lines += [
            "MDD: the minimum detectable difference, the smallest effect either way whose interval would exclude zero at the "
            "spread measured (the interval's larger half-width, in the metric's units). Paper effect: the claim's effect on the "
            "paper's numbers; target: a third of its margin beyond the claim's bound; samples for target: test samples that would "
            "reach it at the same seeds (more seeds: the seeds' spread alone exceeds it).",
            "",
            "| claim | line | metric | test | verdict | effect [95 % CI] | MDD | paper effect | MDD <= target | samples for target "
            "| seeds (a/b) | samples | note |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for r in df.itertuples():
            ci = "" if pd.isna(r.effect) else f"{r.effect:.3f} [{r.low:.3f}, {r.high:.3f}]"
            mdd = "" if pd.isna(r.mdd) else f"{r.mdd:.3f}"
            paper = "" if pd.isna(r.paper_effect) else f"{r.paper_effect:.3f}"
            target = "" if pd.isna(r.mdd_target) else f"{r.powered} ({r.mdd_target:.3f})"
            note = "; ".join(x for x in (r.why, f"inconclusive, {r.power}" if r.power else "") if x)
            lines.append(
                f"| {r.claim} | {r.line} | `{r.metric}` | {r.bound} | **{r.status}** | {ci} | {mdd} | {paper} | {target} "
                f"| {_samples(r.samples_for_target, r.seeds_for_target, r.samples_at_more_seeds)} | {r.seeds} | {r.samples} | {note} |"
            )
        lines += ["", *power_by_table(df)]
    else:
        lines += ["| claim | line | metric | test | verdict | effect | paper (a vs b) |", "|---|---|---|---|---|---|---|"]
        for r in df.itertuples():
            e = "" if pd.isna(r.effect) else f"{r.effect:.3f}"
            lines.append(f"| {r.claim} | {r.line} | `{r.metric}` | {r.bound} | **{r.status}** | {e} | {r.paper or r.why} |")
    counts = df["status"].value_counts()
    lines += ["", ", ".join(f"{counts.get(s, 0)} {s}" for s in VERDICTS) + ".", ""]
    return "\n".join(lines)


def _samples(n: float, seeds: float = np.nan, at_more: float = np.nan) -> str:
    """Samples for a target; where the seeds as run cannot reach it, the seeds that can and the samples
    needed at twice as many."""
    if pd.isna(n):
        return ""
    if not np.isinf(n):
        return f"{int(n):,}"
    return f"more seeds: >= {int(seeds)} (at {2 * int(seeds)}: {int(at_more):,} samples)" if not pd.isna(at_more) else "more seeds"


def power_by_table(df: pd.DataFrame) -> list[str]:
    """Markdown lines: per table (experiment) and metric, its test samples, seeds, and the range of
    its claims' MDDs, targets and samples for the targets."""
    measured = df[df["mdd"].notna()] if "mdd" in df else df.iloc[:0]
    if measured.empty:
        return []
    lines = [
        "## Power by table",
        "",
        "| table | metric | samples | seeds | MDD (min-max) | target (min) | samples for target (the claim needing most) |",
        "|---|---|---|---|---|---|---|",
    ]
    for (table, metric), g in measured.groupby(["table", "metric"], sort=False):
        seeds = ", ".join(sorted(set(g["seeds"])))
        target = "" if g["mdd_target"].isna().all() else f"{g['mdd_target'].min():.3f}"
        need = ""
        if g["samples_for_target"].notna().any():
            worst = g.loc[g["samples_for_target"].fillna(-1).idxmax()]  # the claim that needs most
            need = _samples(worst["samples_for_target"], worst["seeds_for_target"], worst["samples_at_more_seeds"])
        samples = ", ".join(str(n) for n in sorted(set(g["samples"])))
        lines.append(f"| {table} | `{metric}` | {samples} | {seeds} | {g['mdd'].min():.3f}-{g['mdd'].max():.3f} | {target} | {need} |")
    return [*lines, ""]


def write_claims(out: Path, profile: SweepProfile | None, seeds: int = 1) -> tuple[Path, Path]:
    """Test the claims on the records under `out` at `profile` (None: on the paper's own numbers),
    print the report and write it as ``claims.md`` / ``.tex`` (``claims_paper.*``); the paths."""
    if profile is None:
        df, stem, note = check_on_paper(), "claims_paper", ""
        title, command = "Claims of the S2Contact paper, tested on its own published numbers", "python -m bench.report.claims --on-paper"
    else:
        df, stem, note = check_claims(out, profile, seeds), "claims", legacy_note(out, profile, seeds)
        title = f"Claims of the S2Contact paper, tested (profile {profile.name}, {seeds} seed(s), paired bootstrap, 95 % intervals)"
        command = f"python -m bench.report.claims --profile {profile.name} --seeds {seeds}"
    text = markdown(df, title, command, note)
    md = write_text_atomic(out / f"{stem}.md", text)
    tex = write_text_atomic(out / f"{stem}.tex", f"% {command}\n" + latex(df, title, stem, measured=profile is not None))
    print(text)
    log.info("wrote %s and %s", md, tex)
    return md, tex
