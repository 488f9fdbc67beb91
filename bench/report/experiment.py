"""Tables from run records alone: measured mean ± std over seeds, the paper's numbers beside them.

CSV (full precision, one per experiment): one row per table row with ``<column>`` (mean),
``<column>_std``, ``<column>_seeds`` and ``<column>_paper``. LaTeX, one per paper table
(`bench.report.paper_table`): ``<table>.tex``, the paper's table with ours beside its numbers, and
``<table>_companion.tex``, every measured row and column; Table 4's three experiments fill one table,
so each of their sweeps rewrites it from the store. Reference rows (the input before refinement)
come from the runs' ``before_*`` metrics; published-only rows (methods not reproduced here) show the
paper's numbers and "--" for measured cells.
"""

from __future__ import annotations

import json
import textwrap
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from bench.core.experiments import EXPERIMENTS, Column, Experiment, SweepProfile
from bench.core.machine import describe_machine
from bench.core.run_config import DATA_ROOT
from bench.core.store import RunRecord, RunStore, short_commit
from bench.report import power
from bench.report.captions import Facts, companion_caption, main_caption
from bench.report.layout import PaperLayout, layout
from bench.report.paper_table import NOT_RUN, Frames, companion_latex, exp_column, main_latex, paper_key, sources, unit_key
from bench.report.published import better, published, unit
from s2contact.util.io import write_text_atomic


def _values(records: list[RunRecord], metric: str) -> np.ndarray:
    return np.array([r.metrics.get(metric, np.nan) for r in records], dtype=np.float64)


Overrides = Mapping[str, Any] | None  # key -> value overrides of the runs (bench.core.run_config)


FLOAT_AGREEMENT = 1e-12  # relative: seeds closer than this are one value in float64 sums


def _cell(values: np.ndarray) -> tuple[float, float, int]:
    """Mean, std over seeds (NaN for one) and the seed count of the finite `values`. Seeds that agree
    to float rounding (a deterministic row whose per-sample sum ran in another order) have a std of 0,
    so that the tables print the row as deterministic rather than "3.140 ± 0.000"."""
    values = values[np.isfinite(values)]
    if not len(values):
        return np.nan, np.nan, 0
    mean = float(values.mean())
    if len(values) == 1:
        return mean, np.nan, 1
    agree = np.allclose(values, mean, rtol=FLOAT_AGREEMENT, atol=0.0)
    return mean, 0.0 if agree else float(values.std(ddof=1)), len(values)


def records(exp: Experiment, profile: SweepProfile, seeds: int, store: RunStore, overrides: Overrides = None) -> dict[str, list[RunRecord]]:
    """The store's records of exactly this grid (profile, seeds), by row, in seed order."""
    by_row: dict[str, list[RunRecord]] = {}
    for spec in exp.specs(profile, seeds, overrides):
        if store.has(spec):
            by_row.setdefault(spec.name, []).append(store.read(spec))
    return by_row


def build_table(exp: Experiment, profile: SweepProfile, seeds: int, store: RunStore, overrides: Overrides = None) -> pd.DataFrame:
    """The experiment's table from the store's records of exactly this grid (profile, seeds)."""
    return _frame(exp, records(exp, profile, seeds, store, overrides))


def _frame(exp: Experiment, by_row: dict[str, list[RunRecord]]) -> pd.DataFrame:
    paper = published(exp.published_table)
    rows = []
    for v in exp.variants:
        rows.append(_row(v.name, by_row.get(v.name, []), exp.columns, "", paper, v.published_row))
    # every variant refines the same inputs: one variant's records (one per seed) give the input row
    inputs = next((by_row[v.name] for v in exp.variants if v.name in by_row), [])
    for ref, paper_row in exp.reference_rows:
        rows.append(_row(ref, inputs, exp.columns, "before_", paper, paper_row))
    for paper_row in exp.published_only:
        rows.append(_row(f"{paper_row} (published)", [], exp.columns, "", paper, paper_row))
    return pd.DataFrame(rows)


def _row(name: str, records: list[RunRecord], columns: tuple[Column, ...], prefix: str, paper: pd.DataFrame, paper_row: str | None) -> dict:
    out: dict[str, object] = {"row": name, "runs": len(records), "commits": commits(records)}
    for c in columns:
        metric = c.metric if not prefix else _before(c.metric)
        mean, std, n = _cell(_values(records, metric))
        out[c.metric], out[f"{c.metric}_std"], out[f"{c.metric}_seeds"] = mean, std, n
        has_paper = paper_row is not None and c.published is not None and paper_row in paper.index
        out[f"{c.metric}_paper"] = float(paper.loc[paper_row, c.published]) if has_paper else np.nan
    return out


def commits(records: list[RunRecord]) -> str:
    """The git commits (12 characters, ``+dirty`` kept) that made `records`, sorted, space-separated."""
    return " ".join(sorted({short_commit(r.commit) for r in records}))


def compute_summary(records: list[RunRecord]) -> str:
    """How long `records`' runs took and where, for a sweep's log: the sum of their recorded wall
    times (``timings.total_s``) and the machines (CPU model, vector ISA, threads, device) they ran
    on. A run that started from a saved checkpoint (resumed after a kill, or a model another
    experiment trained) records only its own process, so the count of those is given beside."""
    seconds = sum(float(r.timings.get("total_s", 0.0)) for r in records)
    resumed = sum(1 for r in records if r.extra.resumed_from_epoch)
    machines = sorted({describe_machine(r.versions) for r in records})
    note = f", {resumed} of them from a saved checkpoint (the training before it not counted)" if resumed else ""
    return f"{seconds / 3600:.2f} h over {len(records)} runs{note}; on {'; '.join(machines) or 'no machine recorded'}"


def command(exp: Experiment, profile: SweepProfile, seeds: int, overrides: Overrides = None) -> str:
    """The sweep command line that makes the table (``data.root.*`` overrides spelled as ``--data``)."""
    words = [
        f"--data {k.removeprefix(DATA_ROOT)}={v}" if k.startswith(DATA_ROOT) else f"{k}={v if isinstance(v, str) else json.dumps(v)}"
        for k, v in (overrides or {}).items()
    ]
    return " ".join(["python -m bench.sweep", exp.name, "--profile", profile.name, "--seeds", str(seeds), *words])


def _before(metric: str) -> str:
    """``perturbed_joint_mm`` -> ``perturbed_before_joint_mm``."""
    eval_set, rest = metric.split("_", 1)
    return f"{eval_set}_before_{rest}"


def frames(
    exp: Experiment, df: pd.DataFrame, profile: SweepProfile, seeds: int, store: RunStore | None, overrides: Overrides = None
) -> Frames:
    """`exp` with `df`, and (from `store`) every other registered experiment that fills the same paper
    table, in registry order (`exp` last when it is not registered)."""
    names = [e.name for e in EXPERIMENTS.values() if e.published_table == exp.published_table]
    out = [
        (exp, df) if name == exp.name else (EXPERIMENTS[name], build_table(EXPERIMENTS[name], profile, seeds, store, overrides))
        for name in names
        if name == exp.name or store is not None
    ]
    return out if exp.name in names else [*out, (exp, df)]


Records = dict[str, dict[str, list[RunRecord]]]  # experiment -> row -> records


def _samples(fr: Frames, recs: Records) -> dict[str, int]:
    """Test samples per evaluation set, from the records' per-sample values."""
    out: dict[str, int] = {}
    for exp, _ in fr:
        runs = [r for rs in recs[exp.name].values() for r in rs]
        for s in exp.eval_sets:
            n = power.set_size(runs, s)
            if n and s not in out:
                out[s] = n
    return out


def _mdds(lay: PaperLayout, fr: Frames, recs: Records) -> dict[str, float]:
    """The MDD of the layout's headline comparison (its `contrast` rows) per main-table column."""
    src = sources(fr)
    a, b = (src.get(r) for r in lay.contrast) if lay.contrast else (None, None)
    if a is None or b is None or a.exp is not b.exp:
        return {}
    runs, out = recs[a.exp.name], {}
    for row in lay.blocks[0].rows:
        for c in lay.columns:
            paper_column = unit_key(paper_key(c, row.key)[1])
            found = exp_column(a.exp, paper_key(c, row.key)[1])
            label = found and f"{found[0].header} ({unit(paper_column)})"
            if found is not None and label not in out:  # Table 1: each dataset's column once, not once per model
                lower = better(paper_column) == "min"
                out[label] = power.mdd(runs.get(a.row.name, []), runs.get(b.row.name, []), found[0].metric, lower)
    return out


def facts(lay: PaperLayout, fr: Frames, profile: SweepProfile, seeds: int, store: RunStore | None, overrides: Overrides = None) -> Facts:
    """The caption's facts: the world, test samples per set and the headline comparison's MDD per
    column, from the records' per-sample values (none without a store)."""
    synthetic = not any(k.startswith(DATA_ROOT) for k in overrides or {})
    if store is None:
        return Facts(profile, seeds, synthetic)
    recs = {exp.name: records(exp, profile, seeds, store, overrides) for exp, _ in fr}
    worlds = tuple(sorted({r.config.world for rows in recs.values() for rs in rows.values() for r in rs}))
    return Facts(profile, seeds, synthetic, _samples(fr, recs), _mdds(lay, fr, recs), worlds)


def latex(
    exp: Experiment, df: pd.DataFrame, profile: SweepProfile, seeds: int, overrides: Overrides = None, store: RunStore | None = None
) -> tuple[str, str]:
    """The paper table `exp` fills and its companion (`bench.report.paper_table`), each after a comment
    line with the commands and the commits of the runs behind it; with `store`, the other experiments
    of the same paper table (Table 4's blocks) and the caption's test-set sizes and MDDs come from it."""
    fr = frames(exp, df, profile, seeds, store, overrides)
    lay = layout(exp.published_table)
    made = " ".join(sorted(set(" ".join(" ".join(d["commits"]) for _, d in fr).split())))
    comment = f"{'; '.join(command(e, profile, seeds, overrides) for e, _ in fr)}; runs from commit(s) {made or 'none'}"
    f = facts(lay, fr, profile, seeds, store, overrides)
    return main_latex(lay, fr, main_caption(lay, fr, f), comment), companion_latex(lay, fr, companion_caption(lay, fr, f), comment)


def _not_measured(exp: Experiment) -> set[str]:
    """Rows whose missing cells are "--" rather than "not run": references and published-only rows."""
    return {name for name, _ in exp.reference_rows} | {f"{r} (published)" for r in exp.published_only}


def write_experiment_table(
    exp: Experiment, profile: SweepProfile, seeds: int, store: RunStore, out: Path, overrides: Overrides = None
) -> tuple[pd.DataFrame, Path, Path]:
    """Write `exp`'s CSV and its paper table with the companion (atomically); the CSV's and the paper
    table's paths."""
    df = build_table(exp, profile, seeds, store, overrides)
    main, companion = latex(exp, df, profile, seeds, overrides, store)
    csv = write_text_atomic(Path(out) / f"{exp.table}.csv", df.to_csv(index=False))
    tex = write_text_atomic(Path(out) / f"{exp.published_table}.tex", main)
    write_text_atomic(Path(out) / f"{exp.published_table}_companion.tex", companion)
    return df, csv, tex


TERMINAL_WIDTH = 100  # characters: the main job's table reads in a 100-column terminal


def text_table(exp: Experiment, df: pd.DataFrame, reference: pd.DataFrame | None = None, width: int | None = TERMINAL_WIDTH) -> str:
    """A plain-text view for the terminal, one compact cell per column: measured ``mean±std``, the
    `reference` table's mean (the maintainers' committed results) in parentheses and the paper's
    value in brackets. The headline columns come first (the paper's, hand joints before meshes, then
    the other alignment); with `width`, columns are added while the table fits that many characters
    and the rest are named below it (``width=None``: all)."""
    ref = None if reference is None else reference.set_index("row")
    missing = ["--" if r in _not_measured(exp) else NOT_RUN for r in df["row"]]

    def cell(c: Column, i: int, row: str) -> str:
        m, s = float(df[c.metric].iloc[i]), float(df[f"{c.metric}_std"].iloc[i])
        text = missing[i] if not np.isfinite(m) else f"{m:.2f}" + (f"±{s:.2f}" if np.isfinite(s) and s > 0 else "")
        if ref is not None and c.metric in ref:
            r = float(ref[c.metric].get(row, np.nan))
            text += f" ({r:.2f})" if np.isfinite(r) else ""
        p = float(df[f"{c.metric}_paper"].iloc[i]) if c.published else np.nan
        return text + (f" [{p:.2f}]" if np.isfinite(p) else "")

    show = pd.DataFrame({"model": df["row"]})
    ordered = sorted(exp.columns, key=lambda c: (c.published is None, c.beside, "mesh" in c.metric))  # stable: the table's order within
    left = []
    for c in ordered:
        trial = show.assign(**{c.header: [cell(c, i, r) for i, r in enumerate(df["row"])]})
        if width is not None and len(show.columns) > 1 and max(map(len, trial.to_string(index=False).splitlines())) > width:
            left.append(c.header)
        else:
            show = trial
    legend = "mean±std over seeds" + (" (reference: the maintainers' results/)" if ref is not None else "") + " [paper]"
    lines = [show.to_string(index=False), legend]
    if left:
        note = f"not shown ({len(left)}, --wide shows them; all are in the CSV): {', '.join(left)}"
        lines += textwrap.wrap(note, width) if width else [note]
    return "\n".join(lines)
