"""The claims report on constructed records: holds, does not hold, not run, never rounded."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from bench.claims import FAILS, HOLDS, NOT_RUN, check_claims, main
from bench.experiments import SWEEP_PROFILES, get_experiment
from bench.store import RunStore


def _write_ablation_d(out: Path, joint: dict[int, float]) -> None:
    store = RunStore(out / "runs")
    for spec in get_experiment("ablation_d").specs(SWEEP_PROFILES["smoke"], 1):
        v = joint[spec.config["model"]["d"]]
        store.write(spec, {"contactpose_joint_mm": v, "contactpose_mesh_mm": v}, {"total_s": 1.0})


def _status(df: pd.DataFrame, start: str) -> str:
    return df.loc[df["claim"].str.startswith(start), "status"].item()


def test_claims_hold_fail_and_not_run(tmp_path: Path) -> None:
    _write_ablation_d(tmp_path / "a", {2: 6.0, 4: 5.0, 6: 5.5})
    df = check_claims(tmp_path / "a", SWEEP_PROFILES["smoke"], 1)
    assert _status(df, "d = 4") == HOLDS and "d=4 5.000" in df.loc[df["claim"].str.startswith("d = 4"), "measured"].item()
    assert _status(df, "K saturates") == NOT_RUN and _status(df, "semi-supervision improves hand error") == NOT_RUN
    assert _status(df, "cost claims") == NOT_RUN  # no cost table
    _write_ablation_d(tmp_path / "b", {2: 5.0, 4: 5.0000001, 6: 5.5})  # d = 4 loses by 1e-7 mm: not rounded into a win
    assert _status(check_claims(tmp_path / "b", SWEEP_PROFILES["smoke"], 1), "d = 4") == FAILS
    assert main(["--profile", "smoke", "--out", str(tmp_path / "b")]) == 0
    md = (tmp_path / "b" / "claims.md").read_text()
    assert "**does not hold**" in md and "d=4 5.000" in md and (tmp_path / "b" / "claims.tex").read_text().startswith(r"\begin{table}")
