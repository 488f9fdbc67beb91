"""bench.studies.margins: the distance of each row from the untrained reference and towards the oracle."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import pandas as pd
import pytest
from _helpers import refusal

from bench.core.experiments import ORACLE, SWEEP_PROFILES, get_experiment
from bench.core.store import RunStore
from bench.studies import margins

M = "perturbed_joint_unaligned_mm"
B = "perturbed_before_joint_unaligned_mm"


def _record(seed: int, value: float, before: float = 80.0) -> SimpleNamespace:
    """What `margins` reads of a record: its seed and metrics."""
    return SimpleNamespace(seed=seed, metrics={M: value, B: before})


def test_margins_analytic() -> None:
    """Reference 62, 64, 66 against a row at 60, 61, 62: margins 2, 3, 4 (mean 3, std 1, 3 σ);
    before 80, oracle 50: the row at 61 closed 19 / 30 of the gap. A seed the reference lacks is
    left out of the pairing."""
    rows = {
        "untrained": [_record(0, 62.0), _record(1, 64.0), _record(2, 66.0)],
        "net": [_record(0, 60.0), _record(1, 61.0), _record(2, 62.0), _record(3, 10.0)],
        ORACLE.name: [_record(0, 49.0), _record(1, 51.0)],
    }
    df = margins.margins(rows, "untrained", (M,))
    assert list(df["row"]) == ["net"]
    r = df.iloc[0]
    assert (r["seeds"], r["margin"], r["margin_std"], r["sigmas"]) == (3, 3.0, 1.0, 3.0)
    assert math.isclose(r["gap_closed"], 19.0 / 30.0)


def test_no_gap_when_refined_from_the_truth_and_missing_rows() -> None:
    rows = {"untrained": [_record(0, 5.0, 0.0)], "net": [_record(0, 4.0, 0.0)], ORACLE.name: [_record(0, 3.0, 0.0)]}
    r = margins.margins(rows, "untrained", (M,)).iloc[0]
    assert math.isnan(r["gap_closed"]) and math.isnan(r["sigmas"]) and r["margin"] == 1.0
    with pytest.raises(ValueError, match="no records of the reference row 'nope'"):
        margins.margins(rows, "nope", (M,))
    with pytest.raises(ValueError, match="no records of the oracle row"):
        margins.margins({"untrained": rows["untrained"]}, "untrained", (M,))


def test_margins_command_on_a_store(tmp_path: Path) -> None:
    """The command reads an experiment's records at a profile and writes the CSV."""
    store = RunStore(tmp_path / "runs")
    values = {"GCN-Contact": 60.0, "untrained GCN-Contact": 63.0, ORACLE.name: 50.0}
    for spec in get_experiment("contactpose").specs(SWEEP_PROFILES["smoke"], 2):
        if spec.name in values:
            store.write(spec, {M: values[spec.name] + spec.seed, B: 80.0}, {})
    argv = ["contactpose", "--profile", "smoke", "--seeds", "2", "--metrics", M, "--store", str(tmp_path), "--out", str(tmp_path / "o")]
    assert margins.main(argv) == 0
    df = pd.read_csv(tmp_path / "o" / "margins" / "contactpose.csv")
    assert list(df["row"]) == ["GCN-Contact"] and df["margin"].tolist() == [3.0] and df["seeds"].tolist() == [2]
    err = refusal(margins.main, [*argv[:-2], "--reference", "Baseline", "--out", str(tmp_path / "p")])
    assert "no records of the reference row 'Baseline'; rows recorded: " in err
