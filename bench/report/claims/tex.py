"""The claims report as LaTeX: one float per paper table (and the cost claims), wrapped to fit the line."""

from __future__ import annotations

import pandas as pd

from bench.core.experiments import get_experiment
from bench.report.claims.curves import CURVE_NAMES
from bench.report.latex_table import MIDRULE, table_float, tabular
from bench.report.names import metric_label
from bench.report.precision import decimals
from bench.report.published import PUBLISHED_TABLES
from bench.report.tables import latex_escape

CLAIMS_PER_FLOAT = 5  # claim headings per float, so that each fits a page
# (header, width of a wrapped text column or "" for a number) of the columns after the claim heading:
# the measured report's and the on-paper report's; "metric" and "test" share `SHARED_PT` (`_widths`)
TEX_COLUMNS: dict[bool, tuple[tuple[str, str], ...]] = {
    True: (("metric", ""), ("test", ""), ("verdict", ""), ("effect [95 % CI]", "62pt"), ("MDD", "")),
    False: (("metric", ""), ("test", ""), ("verdict", ""), ("effect", ""), ("paper (A vs B)", "64pt")),
}
SHARED_PT, WIDE_TEST_PT, NARROW_TEST_PT = 172, 76, 48  # metric + test; the test's share when one is long, else
LONG_TEST = 16  # characters: a test longer than this ("GCN-Contact / DGCNN < 1") takes the wide share
NUMBERS = ("effect", "MDD")  # the right-aligned columns
HEADING_WIDTH, WHY_WIDTH = "330pt", "90pt"  # a claim's wording across the columns; why a claim is not testable
SHORT = {True: "Claims tested", False: "Claims on the paper's numbers"}  # a float's list-of-tables entry
FLOAT_PREFIX = {True: "C", False: "P"}  # float numbers C1, C2 ... (measured) and P1 ... (on the paper's numbers): both fit one document


def _text(text: str) -> str:
    """Plain `text` as LaTeX, the method's name as the paper typesets it (S$^2$Contact)."""
    return latex_escape(text).replace("S2Contact", r"S$^2$Contact")


def _wrap(text: str, width: str) -> str:
    """`text` (LaTeX) wrapped ragged-right at `width`; a ``\\parbox`` keeps ``\\raggedright`` off the row's end."""
    return rf"\parbox[t]{{{width}}}{{\raggedright {text}}}" if width else text


def _heading(text: str, line: int, span: int) -> str:
    """A claim's wording and its paper line, across `span` columns."""
    wording = _wrap(rf"\textit{{{_text(text)}}} (line {line})", HEADING_WIDTH)
    return rf"\multicolumn{{{span}}}{{l}}{{{wording}}}"


def _group(table: str) -> str:
    """The paper table an experiment's claims belong to (``Table 4``), or the cost section."""
    if table == "cost":
        return "cost (Sec. 1 and supplementary Table 4)"
    return f"Table {PUBLISHED_TABLES[get_experiment(table).published_table].number}"


def _digits(r: pd.Series) -> int:
    """Decimals for an effect and its interval: the first significant digit of its standard error
    (the interval's half-width over 1.96); three for an exact count."""
    return decimals((r["high"] - r["low"]) / 2 / 1.96, 3)


def _number(value: float, digits: int) -> str:
    """`value` at `digits` decimals as LaTeX: a minus sign in math mode, and no "-0" for a value that rounds to zero."""
    text = f"{value:.{digits}f}"
    if float(text) == 0:
        return text.lstrip("-")
    return f"$-${text[1:]}" if text.startswith("-") else text


def _widths(rows: pd.DataFrame, measured: bool) -> tuple[str, ...]:
    """Each column's width for a group's `rows`: the metric's names get what the tests leave of
    `SHARED_PT`, so that the short tests of the paper tables' claims ("effect > 0") leave them room."""
    test = WIDE_TEST_PT if rows["bound"].str.len().max() > LONG_TEST else NARROW_TEST_PT
    return (f"{SHARED_PT - test}pt", f"{test}pt", *(w for _, w in TEX_COLUMNS[measured][2:]))


def _cells(r: pd.Series, measured: bool, widths: tuple[str, ...]) -> list[str]:
    w_metric, w_test, _, w_effect, w_last = widths
    cells = [
        _wrap(latex_escape(CURVE_NAMES.get(r["metric"]) or metric_label(r["metric"])), w_metric),
        _wrap(_text(r["bound"]), w_test),
        latex_escape(r["status"]),
    ]
    if pd.isna(r["effect"]):
        why = latex_escape(r["why"]).replace(r"\_", r"\_\allowbreak{}")  # a file or key name breaks at its underscores
        return [*cells, rf"\multicolumn{{2}}{{l}}{{{_wrap(why, WHY_WIDTH)}}}"]
    if measured:
        k = _digits(r)
        effect = f"{_number(r['effect'], k)} [{_number(r['low'], k)}, {_number(r['high'], k)}]"
        last = "" if pd.isna(r["mdd"]) else _number(r["mdd"], k)
    else:
        effect, last = _number(r["effect"], 3), latex_escape(r["paper"])
    return [*cells, _wrap(effect, w_effect), _wrap(last, w_last)]


def latex(df: pd.DataFrame, title: str, stem: str, measured: bool) -> str:
    """The report as LaTeX floats, one per paper table (and the cost claims), at most `CLAIMS_PER_FLOAT`
    claims each: each claim's wording as a heading row with its paper line, then one row per metric with its
    test, verdict and effect [interval] (measured) or effect and the paper's numbers; text wraps in
    ``p`` columns so that each float fits a 10 pt article's line (`latex_table.table_float`), the
    metric's and the test's widths chosen per paper table (`_widths`)."""
    columns = TEX_COLUMNS[measured]
    head = [" & ".join(latex_escape(h) for h, _ in columns) + r" \\"]
    align = "".join("r" if h in NUMBERS else "l" for h, _ in columns)
    floats, n = [], 0
    for group, rows in df.groupby(df["table"].map(_group), sort=False):
        claims = list(rows.groupby(["claim", "line"], sort=False))
        widths = _widths(rows, measured)
        for part in range(0, len(claims), CLAIMS_PER_FLOAT):
            body: list[list[str] | None] = []
            for (text, line), g in claims[part : part + CLAIMS_PER_FLOAT]:
                if body:
                    body.append(MIDRULE)
                body.append([_heading(text, line, len(columns))])
                body += [_cells(r, measured, widths) for _, r in g.iterrows()]
            n += 1
            chunks = -(-len(claims) // CLAIMS_PER_FLOAT)
            part_of = f" ({part // CLAIMS_PER_FLOAT + 1} of {chunks})" if chunks > 1 else ""
            caption = _text(f"{title}: {group}{part_of}.")
            short = _text(f"{SHORT[measured]}: {group}{part_of} (s2contact-bench).")
            floats.append(table_float(f"{FLOAT_PREFIX[measured]}{n}", caption, f"tab:{stem}-{n}", tabular(align, head, body), short=short))
    return "\n".join(floats)
