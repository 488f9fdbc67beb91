"""The table a sweep prints: its headline columns within 100 characters, every column with --wide."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from bench.core.experiments import EXPERIMENTS, SWEEP_PROFILES
from bench.core.store import RunStore
from bench.report.experiment import TERMINAL_WIDTH, build_table, text_table

RESULTS = Path(__file__).resolve().parents[1] / "results"


@pytest.mark.parametrize("name", sorted(EXPERIMENTS))
def test_the_printed_table_fits_the_terminal_and_wide_shows_every_column(name: str) -> None:
    """On the committed records (the widest cells: mean±std, reference and paper), every line fits
    100 characters; the columns left out are named, and ``width=None`` shows them all."""
    exp = EXPERIMENTS[name]
    df = build_table(exp, SWEEP_PROFILES["converged"], 3, RunStore(RESULTS / "runs"))
    reference = pd.read_csv(RESULTS / f"{exp.table}.csv")
    narrow, wide = text_table(exp, df, reference), text_table(exp, df, reference, width=None)
    assert max(map(len, narrow.splitlines())) <= TERMINAL_WIDTH
    header = narrow.splitlines()[0]
    shown = [c.header for c in exp.columns if c.header in header]
    left = [c.header for c in exp.columns if c.header not in shown]
    assert shown and all(c.header in wide.splitlines()[0] for c in exp.columns)
    assert exp.columns[0].header in shown or not exp.columns[0].published  # a paper column leads
    if left:
        assert all(h in " ".join(narrow.splitlines()[-3:]) for h in left) and "--wide" in narrow
    for row in df["row"]:
        assert row in narrow
