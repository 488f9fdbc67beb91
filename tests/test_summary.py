"""The written tables as Markdown for a results page (`bench.report.summary`): the cells round as the
LaTeX tables round, and filling a page's blocks touches nothing outside them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from _helpers import refusal

from bench.core.experiments import get_experiment
from bench.report import summary


def write_csv(out: Path) -> None:
    """Table 4b's CSV with one seed-averaged row, one single-seed row and one row not run."""
    exp = get_experiment("ablation_d")
    rows = [{"row": "d=2", "runs": 3, "commits": "aaa bbb"}, {"row": "d=4", "runs": 1, "commits": "bbb"}, {"row": "d=6", "runs": 0}]
    for c in exp.columns:
        for r, (mean, std, seeds) in zip(rows, ((12.3456, 0.21, 3), (9.87654, 0.0, 1), (np.nan, np.nan, 0))):
            r |= {c.metric: mean, f"{c.metric}_std": std, f"{c.metric}_seeds": seeds, f"{c.metric}_paper": 5.878 if c.published else np.nan}
    pd.DataFrame(rows).to_csv(out / f"{exp.table}.csv", index=False)


def test_cells_round_to_the_standard_error_and_name_their_source(tmp_path: Path) -> None:
    write_csv(tmp_path)
    text = summary.table_of("ablation_d", tmp_path)
    lines = text.splitlines()
    assert lines[0].startswith("| row | ContactPose joint error, unaligned (mm) | ContactPose mesh error, unaligned (mm) |")
    assert "ContactPose joint error, PA" not in lines[0] and "HO-3D joint error, PA" in lines[0]  # the headline columns
    # std 0.21 over 3 seeds: standard error 0.12, one decimal; one seed: no ±, the fallback's two decimals
    assert lines[2].startswith("| d=2 | 12.3 ± 0.2 (paper 5.878) |") and lines[3].startswith("| d=4 | 9.88 (paper 5.878) |")
    assert lines[4].startswith("| d=6 | -- (paper 5.878) |")
    assert "runs at `aaa`, `bbb`" in text and "table4b_ablation_d.csv" in text


def test_fill_replaces_the_blocks_only_and_twice_gives_the_same(tmp_path: Path) -> None:
    write_csv(tmp_path)
    page = "# Results\n\nTyped text.\n<!-- summary:ablation_d -->\nold numbers\n<!-- /summary:ablation_d -->\nMore text.\n"
    filled, names = summary.fill(page, tmp_path)
    assert names == ["ablation_d"] and filled.startswith("# Results\n\nTyped text.\n<!-- summary:ablation_d -->\n| row |")
    assert filled.endswith("<!-- /summary:ablation_d -->\nMore text.\n") and "old numbers" not in filled
    assert summary.fill(filled, tmp_path)[0] == filled
    every = summary.fill(page.replace("summary:ablation_d -->", "summary:ablation_d all -->", 1), tmp_path)[0]
    assert "ContactPose joint error, PA (mm)" in every and "ContactPose joint error, PA (mm)" not in filled
    with pytest.raises(ValueError, match="page.md: no <!-- summary:NAME -->"):
        summary.fill("no blocks", tmp_path, "page.md")
    with pytest.raises(ValueError, match="summary block\\(s\\) table9 name no experiment"):
        summary.fill("<!-- summary:table9 -->\n<!-- /summary:table9 -->", tmp_path)


def test_cli_fills_a_page_and_refuses_in_one_line(tmp_path: Path) -> None:
    write_csv(tmp_path)
    page = tmp_path / "page.md"
    page.write_text("<!-- summary:ablation_d -->\n<!-- /summary:ablation_d -->\n")
    assert summary.main(["--out", str(tmp_path), "--into", str(page), "-q"]) == 0
    assert "| d=2 | 12.3 ± 0.2" in page.read_text()
    assert "give no NAME with it" in refusal(summary.main, ["ablation_d", "--out", str(tmp_path), "--into", str(page)])
    missing = refusal(summary.main, ["ablation_k", "--out", str(tmp_path)])
    assert "table4a_ablation_k.csv" in missing and "\n" not in missing.strip()


def test_the_papers_typo_carries_its_dagger_and_note(tmp_path: Path) -> None:
    exp = get_experiment("contactpose")
    row = {"row": "DGCNN", "runs": 1, "commits": "aaa"}
    for c in exp.columns:
        row |= {c.metric: 1.0, f"{c.metric}_std": 0.0, f"{c.metric}_seeds": 1, f"{c.metric}_paper": 32.988 if c.published else np.nan}
    pd.DataFrame([row, row | {"row": "Baseline"}]).to_csv(tmp_path / f"{exp.table}.csv", index=False)
    lines = summary.table_of("contactpose", tmp_path).splitlines()
    assert lines[2].endswith("| 1.00 (paper 32.988) | 1.00 (paper 32.988†) |")  # DGCNN's ContactPose mesh cell only
    assert "†" not in lines[3] and lines[-1].endswith("†: printed so by the paper (the Baseline's Perturbed joint error; likely a typo).")
