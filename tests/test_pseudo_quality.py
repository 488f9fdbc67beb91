"""bench.studies.pseudo_quality: whether each pseudo-label filter keeps better labels than it drops."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import pandas as pd
from _helpers import refusal

from bench.core.experiments import SWEEP_PROFILES, get_experiment
from bench.core.store import RunStore
from bench.studies import pseudo_quality
from s2contact.train.stages import RunExtra
from s2contact.train.trainer import EpochLog


def _stage(acc_mm: float, rej_mm: float, acc_f1: float, rej_f1: float, accepted: int = 2) -> dict:
    """One labelling pass of 10 candidates: the SSIM filter drops 6 (its kept labels are the accepted
    ones); the Chamfer filter drops 2, with the given qualities swapped (it keeps the worse ones)."""
    return {
        "pseudo_candidates": 10,
        "pseudo_accepted": accepted,
        "rejected_chamfer": 2,
        "rejected_ssim": 6,
        "accepted_hand_mm": acc_mm,
        "rejected_hand_mm": rej_mm,
        "accepted_contact_f1": acc_f1,
        "rejected_contact_f1": rej_f1,
        "ssim_passed_hand_mm": acc_mm,
        "ssim_rejected_hand_mm": rej_mm,
        "ssim_passed_contact_f1": acc_f1,
        "ssim_rejected_contact_f1": rej_f1,
        "chamfer_passed_hand_mm": rej_mm,
        "chamfer_rejected_hand_mm": acc_mm,
    }


def _record(seed: int, *stages: dict) -> SimpleNamespace:
    """What `filter_quality` reads of a record: its seed and semi-supervised history."""
    return SimpleNamespace(seed=seed, extra=RunExtra(semi_history=tuple(EpochLog(e, {}, {}, 0.0, s) for e, s in enumerate(stages))))


def test_filter_quality_analytic() -> None:
    """Hand error kept 20 / 24 mm against dropped 30 / 30 (better by 10 and 6: 8 on average, in every
    pass); contact F1 kept 0.1 / 0.3 against dropped 0.2 / 0.2 (better in one pass of two)."""
    rows = {
        "S2Contact": [_record(0, _stage(20.0, 30.0, 0.1, 0.2)), _record(1, _stage(24.0, 30.0, 0.3, 0.2, accepted=4))],
        "w/o semi": [SimpleNamespace(seed=0, extra=RunExtra())],  # no semi-supervised history: no rows
    }
    df = pseudo_quality.filter_quality(rows).set_index(["filter", "quality"])
    assert set(df["row"]) == {"S2Contact"} and set(df.index.get_level_values(0)) == {"all", "chamfer", "ssim"}
    hand = df.loc[("all", "hand_mm")]
    assert (hand["passes"], hand["kept"], hand["dropped"], hand["advantage"]) == (2, 22.0, 30.0, 8.0)
    assert hand["better_share"] == 1.0 and hand["verdict"] == "keeps better" and hand["kept_per_pass"] == 3.0
    f1 = df.loc[("all", "contact_f1")]
    assert math.isclose(f1["advantage"], 0.0, abs_tol=1e-12) and f1["better_share"] == 0.5 and f1["verdict"] == "mixed"
    # the Chamfer filter keeps the worse poses; it has no contact statistics, so nothing to compare
    chamfer = df.loc[("chamfer", "hand_mm")]
    assert chamfer["verdict"] == "keeps worse" and chamfer["advantage"] == -8.0 and chamfer["kept_per_pass"] == 8.0
    assert df.loc[("chamfer", "contact_f1")]["passes"] == 0 and df.loc[("chamfer", "contact_f1")]["verdict"] == ""
    assert df.loc[("ssim", "hand_mm")]["kept_per_pass"] == 4.0


def test_pseudo_quality_command_on_a_store(tmp_path: Path) -> None:
    store = RunStore(tmp_path / "runs")
    for spec in get_experiment("ho3d").specs(SWEEP_PROFILES["smoke"], 1):
        extra = RunExtra(semi_history=(EpochLog(0, {}, {}, 0.0, _stage(20.0, 30.0, 0.1, 0.2)),)) if spec.name == "S2Contact" else None
        store.write(spec, {"ho3d_joint_mm": 10.0}, {}, extra)
    argv = ["ho3d", "--profile", "smoke", "--seeds", "1", "--store", str(tmp_path), "--out", str(tmp_path / "o")]
    assert pseudo_quality.main(argv) == 0
    df = pd.read_csv(tmp_path / "o" / "pseudo_quality" / "ho3d.csv")
    assert set(df["row"]) == {"S2Contact"} and len(df) == 6 and "commit" in df
    err = refusal(pseudo_quality.main, ["contactpose", *argv[1:-2], "--out", str(tmp_path / "p")])  # Table 1 has no semi row
    assert "contactpose at smoke: no semi-supervised run is recorded in" in err
