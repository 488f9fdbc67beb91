"""The cost table as LaTeX that a 10 pt article prints at its line's width: counts and times as two
stacked blocks (one 15-column row would need 5 pt type), two-level headers with a ``\\cmidrule``
under each group, the least of each count and time column in bold at the shown precision."""

from __future__ import annotations

from collections.abc import Sequence

import pandas as pd

from bench.report.latex_table import header_lines, table_float, tabular
from bench.report.names import model_name
from bench.report.tables import latex_escape

NUMBER = "S4"  # the supplementary material's Table 4 reports these costs
Column = tuple[str, tuple[str, str], str, bool]  # cost.csv column, (group, header), format, bold the least
# the cost table's columns in its two blocks (counts, then times), shown by this LaTeX and by `bench.cost.table`'s terminal table
BLOCKS: tuple[tuple[Column, ...], ...] = (
    (
        ("params", ("", "params"), ",d", True),
        ("gmacs", ("", "GMACs"), ".1f", True),
        ("mac_gb", ("", "MAC (GB)"), ".1f", True),
        ("peak_forward_mib", ("peak (MiB)", "fwd"), ".0f", True),
        ("peak_train_mib", ("peak (MiB)", "train"), ".0f", True),
        ("params_x", ("× PointNet++", "params"), ".2f", False),
        ("peak_train_mib_x", ("× PointNet++", "memory"), ".2f", False),
    ),
    (
        ("forward_ms", ("median (ms)", "fwd"), ".0f", True),
        ("train_ms", ("median (ms)", "fwd+bwd"), ".0f", True),
        ("gflops", ("GFLOP/s", "fwd"), ".1f", False),
        ("gemm_gflops_ceiling", ("GFLOP/s", "GEMM"), ".1f", False),
        ("gemm_fraction", ("", "of GEMM"), ".1%", False),
        ("train_ms_x", ("× PointNet++", "fwd+bwd"), ".2f", False),
    ),
)


def _block(df: pd.DataFrame, columns: Sequence[Column]) -> list[str]:
    """One block's tabular: the model column, then each of `columns` that `df` has."""
    present = [c for c in columns if c[0] in df]
    cells = {col: [("--" if pd.isna(v) else latex_escape(format(v, fmt))) for v in df[col]] for col, _, fmt, _ in present}
    for col, _, fmt, bold in present:
        if bold and df[col].notna().any():
            least = latex_escape(format(df[col].min(), fmt))
            cells[col] = [rf"\textbf{{{v}}}" if v == least else v for v in cells[col]]
    body = [[latex_escape(model_name(str(model))), *(cells[col][i] for col, *_ in present)] for i, model in enumerate(df["model"])]
    head = header_lines(["model"], [tuple(latex_escape(t) for t in path) for _, path, _, _ in present])
    return tabular("l" + "r" * len(present), head, body)


def cost_latex(df: pd.DataFrame, caption: str, label: str, comment: str = "") -> str:
    """`df` (``cost.csv``'s columns, one row per model) as one float: each block of `BLOCKS` with a
    column present, stacked."""
    df = df.reset_index(drop=True)
    blocks = [_block(df, cols) for cols in BLOCKS if any(c[0] in df for c in cols)]
    stacked = [r"\begin{tabular}{@{}c@{}}"]
    for i, block in enumerate(blocks):
        stacked += [*block, r"\\[6pt]" if i < len(blocks) - 1 else ""]
    stacked.append(r"\end{tabular}")
    return table_float(NUMBER, latex_escape(caption), label, stacked, comment)
