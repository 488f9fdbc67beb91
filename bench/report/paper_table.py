"""A paper table and its companion as LaTeX, from the `build_table` frames of the experiments that fill it.

The main table is the paper's (`bench.report.layout`): its rows, blocks, groups, labels and number,
each cell "ours (paper)" (or, stacked, ours on one line and the paper's on the next). The paper's
numbers are printed as published, bold where the paper prints them bold (never recomputed). Ours
are means over seeds rounded to the first significant digit of their standard error
(`bench.report.precision`), bold for the best model row of each column within its block at the
displayed precision, ties together; a reference row (the input, the oracle, an untrained network)
is never bold. The companion holds every measured row and column, ours only: the rows the paper
does not have (other backbones, references) and the columns it does not print (Procrustes-aligned
errors, contact F1).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import pandas as pd

from bench.core.experiments import ORACLE, Column, Experiment
from bench.report.latex_table import MIDRULE, Line, header_lines, table_float, tabular
from bench.report.layout import INTERSECTION, Col, PaperLayout
from bench.report.names import DATASETS
from bench.report.precision import decimals, shown, standard_error
from bench.report.published import PUBLISHED, better, lookup
from bench.report.tables import latex_escape

# the paper's typo, kept as printed: DGCNN's ContactPose mesh error repeats the Baseline's Perturbed joint error
TYPOS = {
    ("table1_contactpose", "DGCNN", "contactpose_mesh"): "printed so by the paper (the Baseline's Perturbed joint error; likely a typo)"
}
DAGGER = r"$^\dagger$"
NOT_RUN = "not run"  # a model's cell that no run has measured (a reference row's missing cell is "--")
MODEL, REFERENCE, PUBLISHED_ONLY = "model", "reference", "published"
SPREAD = "_sample_std"  # the metric suffix of a spread over frames, printed after its mean: 15.3±21.1

Frames = Sequence[tuple[Experiment, pd.DataFrame]]  # each experiment with its build_table frame


@dataclass(frozen=True)
class Shown:
    """A cell's text, the number behind it (NaN for none) and the decimals it is shown at."""

    text: str
    value: float = math.nan
    digits: int = 0
    bold: bool = False

    def tex(self) -> str:
        return rf"\textbf{{{self.text}}}" if self.bold else self.text


@dataclass(frozen=True)
class Source:
    """Where a row's measured values are: an experiment, its frame's row and the row's kind."""

    exp: Experiment
    row: pd.Series
    kind: str


def row_kinds(exp: Experiment) -> dict[str, str]:
    """Each row of `exp`'s frame: a trained model, a reference (untrained, oracle, the input) or the
    paper's numbers only."""
    kinds = {v.name: MODEL if v.trained and v.backbone is not None else REFERENCE for v in exp.variants}
    kinds |= {name: REFERENCE for name, _ in exp.reference_rows}
    return kinds | {f"{r} (published)": PUBLISHED_ONLY for r in exp.published_only}


def paper_rows(exp: Experiment) -> dict[str, str]:
    """Frame row -> the paper row it shows."""
    rows = {v.name: v.published_row for v in exp.variants if v.published_row}
    rows |= {name: p for name, p in exp.reference_rows if p}
    return rows | {f"{r} (published)": r for r in exp.published_only}


def sources(frames: Frames) -> dict[str, Source]:
    """Paper row -> its measured source (the first experiment that has it)."""
    out: dict[str, Source] = {}
    for exp, df in frames:
        by_row, kinds = df.set_index("row"), row_kinds(exp)
        for name, paper_row in paper_rows(exp).items():
            if name in by_row.index and paper_row not in out:
                out[paper_row] = Source(exp, by_row.loc[name], kinds[name])
    return out


def paper_decimals(table: str, paper_column: str | None) -> int:
    """The paper's printed precision of a column (2 where it prints none)."""
    found = [p.decimals for p in PUBLISHED if p.table == table and p.column == paper_column]
    return max(found) if found else 2


def measured(r: pd.Series, c: Column, digits: int, spread: Column | None = None, missing: str = NOT_RUN) -> Shown:
    """Row `r`'s mean of column `c` over seeds, rounded to its standard error's first significant
    digit (`digits` where that error is 0 or unknown), with the mean of `spread` after "±"; `missing`
    where the row has no such metric (an experiment that does not evaluate that set)."""
    if c.metric not in r.index:
        return Shown(missing)
    mean, std, n = float(r[c.metric]), float(r[f"{c.metric}_std"]), int(r[f"{c.metric}_seeds"])
    if not math.isfinite(mean):
        return Shown(missing)
    d = decimals(standard_error(std, n), digits)
    text = shown(mean, d) + (rf"$\pm${shown(float(r[spread.metric]), d)}" if spread is not None else "")
    return Shown(text, mean, d)


def _paper_cell(table: str, paper_row: str, paper_column: str) -> Shown:
    """The paper's cell as printed, bold as printed, a dagger on its typo; "--" where it has none."""
    if paper_column == INTERSECTION:
        mean, spread = lookup(table, paper_row, "intersection_mean"), lookup(table, paper_row, "intersection_std")
        if mean is None or spread is None:
            return Shown("--")
        return Shown(rf"{mean.printed}$\pm${spread.printed}", mean.value, mean.decimals, mean.bold)
    p = lookup(table, paper_row, paper_column)
    if p is None:
        return Shown("--")
    return Shown(p.printed + (DAGGER if (table, paper_row, paper_column) in TYPOS else ""), p.value, p.decimals, p.bold)


def exp_column(exp: Experiment, paper_column: str) -> tuple[Column, Column | None] | None:
    """The experiment's column of a paper column (and, for the intersection, its spread)."""
    published = {c.published: c for c in exp.columns if c.published and not c.beside}
    if paper_column == INTERSECTION:
        return (published["intersection_mean"], published.get("intersection_std")) if "intersection_mean" in published else None
    return (published[paper_column], None) if paper_column in published else None


def _ours(layout: PaperLayout, src: Source | None, paper_column: str) -> tuple[Shown, bool]:
    """A main-table cell's measured part, and whether it competes for bold (a model row's value)."""
    found = None if src is None or src.kind == PUBLISHED_ONLY else exp_column(src.exp, paper_column)
    if found is None:
        return Shown("--"), False
    c, spread = found
    missing = NOT_RUN if src.kind == MODEL else "--"
    key = "intersection_mean" if paper_column == INTERSECTION else paper_column
    return measured(src.row, c, paper_decimals(layout.table, key), spread, missing), src.kind == MODEL


def embolden(cells: dict[tuple, Shown], ranked: dict[tuple, tuple], lower: dict[tuple, bool]) -> dict[tuple, Shown]:
    """`cells` with the best value of each rank group in bold: `ranked` maps a competing cell to its
    group; `lower` says per group whether lower is better. Values compare at the coarsest precision
    shown in the group (what a reader can tell apart), ties all bold."""
    groups: dict[tuple, list[tuple]] = {}
    for key, group in ranked.items():
        if math.isfinite(cells[key].value):
            groups.setdefault(group, []).append(key)
    out = dict(cells)
    for group, keys in groups.items():
        digits = min(cells[k].digits for k in keys)
        values = {k: round(cells[k].value, digits) for k in keys}
        best = min(values.values()) if lower[group] else max(values.values())
        for k in keys:
            if values[k] == best:
                out[k] = Shown(cells[k].text, cells[k].value, cells[k].digits, True)
    return out


def unit_key(paper_column: str) -> str:
    """The column name `bench.report.published.better` and `unit` read."""
    return "intersection" if paper_column == INTERSECTION else paper_column


def paper_key(c: Col, row_key: str) -> tuple[str, str]:
    """(paper row, paper column) of column `c` in body row `row_key` (transposed: the column's model)."""
    return (c.row, f"{row_key}_{c.key}") if c.row else (row_key, c.key)


def main_lines(layout: PaperLayout, frames: Frames) -> tuple[list[str], list[Line]]:
    """The main table's header lines and body lines."""
    src = sources(frames)
    ours: dict[tuple, Shown] = {}
    paper: dict[tuple, Shown] = {}
    ranked: dict[tuple, tuple] = {}
    lower: dict[tuple, bool] = {}
    for block in layout.blocks:
        for row in block.rows:
            for j, c in enumerate(layout.columns):
                paper_row, paper_column = paper_key(c, row.key)
                key = (row.key, j)
                source = src.get(paper_row)
                ours[key], competes = _ours(layout, source, paper_column)
                paper[key] = _paper_cell(layout.table, paper_row, paper_column)
                if competes:  # models compete within their experiment (Table 4: within each of its blocks)
                    group = ranked[key] = (source.exp.name, paper_column)
                    lower[group] = better(unit_key(paper_column)) == "min"
    ours = embolden(ours, ranked, lower)
    stub = ([""] if layout.tagged else []) + [layout.stub] + ([""] if layout.stacked else [])
    head = header_lines(stub, [c.path for c in layout.columns])
    body: list[Line] = []
    for b, block in enumerate(layout.blocks):
        if b:
            body.append(MIDRULE)
        for i, row in enumerate(block.rows):
            tag = [block.tag if i == len(block.rows) // 2 else ""] if layout.tagged else []
            cells = range(len(layout.columns))
            measured_any = any(ours[(row.key, j)].text != "--" for j in cells)
            if layout.stacked:
                if measured_any:
                    body.append([*tag, row.label, r"\textit{ours}", *(ours[(row.key, j)].tex() for j in cells)])
                body.append([*tag, "" if measured_any else row.label, r"\textit{paper}", *(paper[(row.key, j)].tex() for j in cells)])
            else:
                body.append([*tag, row.label, *(f"{ours[(row.key, j)].tex()} ({paper[(row.key, j)].tex()})" for j in cells)])
    return head, body


_GROUPS = (("joint", "Hand error"), ("mesh", "Hand error"), ("add_", "ADD-0.1D"), ("coverage", "Contact"), ("intersection", "Contact"))
# the companion's LaTeX labels of rows the paper does not print, where the row's name is not one: the
# label column stays narrow, and Table 4's untrained row reads as its K = 10 row does
SHORT_LABELS = {ORACLE.name: "oracle (true contact)", "untrained K=10": "untrained $K=10$"}


def companion_header(c: Column) -> tuple[str, str]:
    """(group, header) of a measured column in the companion table; a `beside` hand error is the
    Procrustes-aligned one (PA)."""
    rest = c.metric.partition("_")[2]
    group = next((g for prefix, g in _GROUPS if rest.startswith(prefix)), "Contact")
    arrow = r"$\downarrow$" if c.better == "min" else r"$\uparrow$"
    if group == "Hand error":
        return ("PA" if c.beside else group), ("joint" if rest.startswith("joint") else "mesh") + f" {arrow}"
    if rest.startswith("add_"):
        return "ADD-0.1D", latex_escape(c.header.removeprefix("HO-3D ").removeprefix("ADD ").replace("ADD-0.1D", "avg")) + f" {arrow}"
    return group, {"coverage": "cover", "intersection_cm3": "inter", "contact_f1": "F1"}.get(rest, latex_escape(c.header)) + f" {arrow}"


def _companion_columns(frames: Frames) -> list[tuple[Column, Column | None]]:
    """Every measured column of the frames' experiments (first seen first), each with its spread column."""
    columns = list({c.metric: c for exp, _ in frames for c in exp.columns}.values())
    spreads = {c.metric.removesuffix(SPREAD): c for c in columns if c.metric.endswith(SPREAD)}
    return [(c, spreads.get(c.metric)) for c in columns if not c.metric.endswith(SPREAD)]


def row_labels(layout: PaperLayout) -> dict[str, str]:
    """Paper row -> its printed label (transposed: the column group that shows it)."""
    return {row.key: row.label for block in layout.blocks for row in block.rows} | {c.row: c.path[0] for c in layout.columns if c.row}


def companion_lines(layout: PaperLayout, frames: Frames) -> tuple[list[str], list[Line]]:
    """The companion's header and body lines: per experiment a block of its networks (tagged as the
    paper's block it fills), then the references (oracle and the input) once."""
    columns = _companion_columns(frames)
    several = len({c.metric.partition("_")[0] for c, _ in columns}) > 1
    paths = [
        ((rf"\emph{{{DATASETS.get(c.metric.partition('_')[0], c.metric.partition('_')[0])}}}",) if several else ()) + companion_header(c)
        for c, _ in columns
    ]
    labels = row_labels(layout)
    tags = {row.key: block.tag for block in layout.blocks for row in block.rows}
    blocks: list[tuple[str, list[tuple[str, pd.Series, str]]]] = []
    shared: list[tuple[str, pd.Series, str]] = []
    for exp, df in frames:
        by_row, kinds, printed = df.set_index("row"), row_kinds(exp), paper_rows(exp)
        networks = {v.name for v in exp.variants if v.backbone is not None}
        own = [n for n in by_row.index if n in networks]
        name = {n: labels.get(printed.get(n, ""), SHORT_LABELS.get(n, latex_escape(n))) for n in by_row.index}
        tag = next((tags[printed[n]] for n in own if printed.get(n) in tags), "")
        blocks.append((tag, [(name[n], by_row.loc[n], kinds[n]) for n in own]))
        if not shared:
            shared = [(name[n], by_row.loc[n], kinds[n]) for n in by_row.index if n not in networks and kinds[n] != PUBLISHED_ONLY]
    blocks.append(("", shared))
    cells: dict[tuple, Shown] = {}
    ranked: dict[tuple, tuple] = {}
    lower: dict[tuple, bool] = {}
    for b, (_, rows) in enumerate(blocks):
        for i, (_, r, kind) in enumerate(rows):
            for j, (c, spread) in enumerate(columns):
                cells[(b, i, j)] = measured(r, c, paper_decimals(layout.table, c.published), spread, NOT_RUN if kind == MODEL else "--")
                if kind == MODEL:
                    ranked[(b, i, j)], lower[(b, j)] = (b, j), c.better == "min"
    cells = embolden(cells, ranked, lower)
    tagged = any(tag for tag, _ in blocks)
    head = header_lines(([""] if tagged else []) + ["rows"], paths)
    body: list[Line] = []
    for b, (tag, rows) in enumerate(blocks):
        if b and rows:
            body.append(MIDRULE)
        for i, (label, _, _) in enumerate(rows):
            body.append([*([tag if i == 0 else ""] if tagged else []), label, *(cells[(b, i, j)].tex() for j in range(len(columns)))])
    return head, body


def _align(stub: int, columns: int) -> str:
    return "l" * stub + "c" * columns


def main_latex(layout: PaperLayout, frames: Frames, caption: str, comment: str) -> str:
    """The paper's table as a float numbered as in the paper; `caption` follows the paper's."""
    head, body = main_lines(layout, frames)
    stub = 1 + layout.tagged + layout.stacked
    lines = tabular(_align(stub, len(layout.columns)), head, body)
    first = layout.caption.split(". ")[0].removesuffix(".")
    return table_float(layout.number, f"{layout.caption} {caption}", layout.label, lines, comment, f"{first} (s2contact-bench).")


def companion_latex(layout: PaperLayout, frames: Frames, caption: str, comment: str) -> str:
    """The companion float, numbered "SN" (supplementary) after the paper's table N: "N (companion)"
    would overrun the number's box in a list of tables."""
    head, body = companion_lines(layout, frames)
    width = len(body[0]) if body and body[0] is not MIDRULE else len(head)
    columns = len(_companion_columns(frames))
    lines = tabular(_align(width - columns, columns), head, body)
    short = f"Every measured row and column of Table {layout.number} (s2contact-bench)."
    return table_float(f"S{layout.number}", caption, f"{layout.label}-companion", lines, comment, short)
