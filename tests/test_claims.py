"""Claims with uncertainty: paired bootstrap intervals on constructed records with a known effect,
the verdicts (holds, contradicted, inconclusive, not testable), the paper's own numbers, and errors."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from bench.core.experiments import SWEEP_PROFILES, get_experiment
from bench.core.recorded import Recorded, matching_records, records_of
from bench.core.store import RunSpec, RunStore
from bench.report import claims
from bench.report.bootstrap import paired_bootstrap, ratio_interval, side_mean
from bench.report.claims import (
    CONTRADICTED,
    HOLDS,
    INCONCLUSIVE,
    NO_GAIN,
    NOT_TESTABLE,
    SIMILAR,
    Bound,
    Claim,
    Side,
    check_claims,
    check_on_paper,
    evaluate_claim,
    main,
    stated,
)
from bench.report.claims import tex as claims_tex
from bench.report.names import metric_label
from s2contact.train.stages import RunExtra
from s2contact.train.trainer import EpochLog

SMOKE = SWEEP_PROFILES["smoke"]
N = 60  # test samples


def write_ablation_d(out: Path, mean: dict[int, float], noise: float, seeds: int = 2, semi: bool = True) -> None:
    """Records of Table 4b whose per-sample ContactPose joint errors have the given means: each sample
    has its own difficulty (shared by every model, as on a real test set) plus per-model noise."""
    rng = np.random.default_rng(0)
    difficulty = rng.gamma(4.0, 2.0, N)
    store = RunStore(out / "runs")
    ids = [f"s{i}" for i in range(N)]
    for spec in get_experiment("ablation_d").specs(SMOKE, seeds):
        if spec.config.backbone is None:  # the oracle row
            continue
        d = spec.config.model["d"]
        values = difficulty - difficulty.mean() + mean[d] + rng.normal(0, noise, N)
        per = {"id": ids, "joint_unaligned_mm": values.tolist()} if semi else None
        extra = RunExtra(per_sample={"contactpose": per}) if per else None
        store.write(spec, {"contactpose_joint_unaligned_mm": float(values.mean())}, {"total_s": 1.0}, extra)


def status(df: pd.DataFrame, key: str) -> str:
    return df.loc[df["key"] == key, "status"].item()


def test_bootstrap_interval_covers_a_known_effect() -> None:
    rng = np.random.default_rng(1)
    base = rng.normal(10, 3, (1, 400, 1))
    a, b = base + rng.normal(0, 0.3, (3, 400, 1)) - 0.5, base + rng.normal(0, 0.3, (3, 400, 1))
    iv = paired_bootstrap(a, b, lower_is_better=True)
    assert iv.estimate == pytest.approx(side_mean(b) - side_mean(a)) and iv.low < 0.5 < iv.high and iv.low > 0.3
    assert iv.samples == 400 and iv.seeds == (3, 3)
    assert paired_bootstrap(a, b, lower_is_better=True) == iv  # deterministic
    # pairing: the samples' shared difficulty (std 3) cancels; unpaired, no 0.5 mm effect would show
    assert iv.high - iv.low < 0.2
    # ADD "avg": the mean of per-object means, NaN where a sample shows another object
    x = np.array([[[1.0, np.nan], [3.0, np.nan], [np.nan, 10.0]]])
    assert side_mean(x) == pytest.approx((2.0 + 10.0) / 2)
    with pytest.raises(ValueError, match="over the same samples"):
        paired_bootstrap(a, b[:, :10], True)
    with pytest.raises(ValueError, match=r"a seed, a sample and a column a side, got \(3, 0, 1\)"):
        paired_bootstrap(a[:, :0], b[:, :0], True)


def test_verdicts_on_constructed_records(tmp_path: Path) -> None:
    write_ablation_d(tmp_path / "a", {2: 6.0, 4: 5.0, 6: 5.02}, noise=0.2)
    df = check_claims(tmp_path / "a", SMOKE, 2)
    assert status(df, "t4b-d2:contactpose_joint_unaligned_mm") == HOLDS  # d=4 beats d=2 by 1 mm
    # "d = 6 does not improve": non-inferiority at 5 % of d = 4's 5 mm; 0.02 mm with 0.2 mm noise lies well inside
    assert status(df, "t4b-d6:contactpose_joint_unaligned_mm") == HOLDS
    assert df.loc[df["key"] == "t4b-d6:contactpose_joint_unaligned_mm", "bound"].item().startswith("effect < 5% of B = 0.2")
    row = df.loc[df["key"] == "t4b-d2:contactpose_joint_unaligned_mm"].iloc[0]
    assert row["low"] < 1.0 < row["high"] and row["seeds"] == "2/2" and row["samples"] == N
    write_ablation_d(tmp_path / "b", {2: 4.0, 4: 5.0, 6: 4.0}, noise=0.2)
    moved = check_claims(tmp_path / "b", SMOKE, 2)
    assert status(moved, "t4b-d2:contactpose_joint_unaligned_mm") == CONTRADICTED
    assert status(moved, "t4b-d6:contactpose_joint_unaligned_mm") == CONTRADICTED  # d = 6 gains 1 mm, beyond the 0.25 mm margin
    write_ablation_d(tmp_path / "n", {2: 6.0, 4: 5.0, 6: 4.8}, noise=1.0)  # 0.2 mm gain, interval straddling the margin
    assert status(check_claims(tmp_path / "n", SMOKE, 2), "t4b-d6:contactpose_joint_unaligned_mm") == INCONCLUSIVE
    # not testable: rows not run, records without per-sample values, no cost table
    assert status(df, "t4a-k10:contactpose_joint_unaligned_mm") == NOT_TESTABLE
    assert "not run" in df.loc[df["key"] == "t4a-k10:contactpose_joint_unaligned_mm", "why"].item()
    assert status(df, "cost-params-half") == NOT_TESTABLE
    write_ablation_d(tmp_path / "c", {2: 6.0, 4: 5.0, 6: 5.02}, noise=0.2, semi=False)
    old = check_claims(tmp_path / "c", SMOKE, 2)
    assert (
        status(old, "t4b-d2:contactpose_joint_unaligned_mm") == NOT_TESTABLE
        and "predate per-sample" in old.loc[old["key"] == "t4b-d2:contactpose_joint_unaligned_mm", "why"].item()
    )
    store = RunStore(tmp_path / "e" / "runs")  # an evaluation set with no samples: not testable, named
    for spec in get_experiment("ablation_d").specs(SMOKE, 2):
        empty = RunExtra(per_sample={"contactpose": {"id": [], "joint_unaligned_mm": []}})
        store.write(spec, {"contactpose_joint_unaligned_mm": None}, {"total_s": 1.0}, empty)
    empty_df = check_claims(tmp_path / "e", SMOKE, 2)
    assert status(empty_df, "t4b-d2:contactpose_joint_unaligned_mm") == NOT_TESTABLE
    assert "hold no contactpose samples" in empty_df.loc[empty_df["key"] == "t4b-d2:contactpose_joint_unaligned_mm", "why"].item()
    assert main(["--profile", "smoke", "--seeds", "2", "--out", str(tmp_path / "a")]) == 0
    md = (tmp_path / "a" / "claims.md").read_text()
    assert "| d = 4 improves on d = 2 (Table 4b) | 341 | `contactpose_joint_unaligned_mm` | effect > 0 | **holds** |" in md


def test_magnitude_bounds() -> None:
    more, less = Bound(">", 5.0), Bound("<", 2.0)
    assert claims.verdict(5.5, 7.0, more) == HOLDS and claims.verdict(3.0, 4.9, more) == CONTRADICTED
    assert claims.verdict(4.0, 6.0, more) == INCONCLUSIVE
    assert claims.verdict(0.5, 1.5, less) == HOLDS and claims.verdict(2.5, 3.0, less) == CONTRADICTED
    # a point on a strict bound fails it (an exact count equal to "more than 5"), and passes the non-strict one
    assert claims.verdict(5.0, 5.0, more) == CONTRADICTED == claims.verdict(2.0, 2.0, less)
    assert claims.verdict(5.0, 5.0, Bound(">=", 5.0)) == HOLDS == claims.verdict(2.0, 2.0, Bound("<=", 2.0))
    assert claims.verdict(0.5, 0.5, SIMILAR, 10.0) == CONTRADICTED  # on the margin: not within it
    # a stated magnitude: the interval must exclude 0 and reach the smallest value that rounds to it
    one, eight = stated("1"), stated("8.56")
    assert one.threshold(np.nan) == 0.5 and eight.threshold(np.nan) == pytest.approx(8.555)
    assert claims.verdict(0.2, 0.6, one) == HOLDS and claims.verdict(1.2, 3.0, one) == HOLDS  # reaches 1 mm (or beyond)
    assert claims.verdict(0.1, 0.45, one) == CONTRADICTED  # an effect, but smaller than stated
    assert claims.verdict(-0.4, 1.8, one) == INCONCLUSIVE  # holds both 0 and 1 mm
    assert claims.verdict(-6.8, 4.1, eight) == CONTRADICTED  # Table 5's 8.56 % ADD, measured: below it
    # equivalence and non-inferiority at the declared 5 % of B's mean (10 mm here: 0.5 mm)
    assert claims.verdict(-0.3, 0.4, SIMILAR, 10.0) == HOLDS and claims.verdict(-0.3, 0.7, SIMILAR, 10.0) == INCONCLUSIVE
    assert claims.verdict(0.6, 0.9, SIMILAR, 10.0) == CONTRADICTED and claims.verdict(-0.9, -0.6, SIMILAR, 10.0) == CONTRADICTED
    assert claims.verdict(-3.0, 0.4, NO_GAIN, 10.0) == HOLDS and claims.verdict(0.6, 2.0, NO_GAIN, 10.0) == CONTRADICTED
    assert SIMILAR.describe(10.0) == "|effect| < 5% of B = 0.5" and one.describe() == "effect > 0, reaching 1 (>= 0.5)"
    with pytest.raises(ValueError, match="bound op '=' unknown"):
        Bound("=")


def d_claim(bound: Bound, a: str = "d=4", b: str = "d=2") -> Claim:
    m = "contactpose_joint_unaligned_mm"
    return Claim("x", "constructed", 1, "ablation_d", Side(a, m), Side(b, m), True, bound)


def test_stated_magnitude_and_equivalence_on_constructed_records(tmp_path: Path) -> None:
    """Records with a known effect: "by 1 mm" holds on a 1 mm effect, is contradicted on a tight 0.2 mm
    one, inconclusive on a noisy one; "similar" (d = 4 against d = 6) holds on equal rows, is
    contradicted on tight rows 1 mm apart and inconclusive on noisy ones."""
    cases = {  # (d = 2, d = 6, noise) -> ("by 1 mm", "similar")
        (6.0, 5.0, 0.2): (HOLDS, HOLDS),
        (5.2, 5.0, 0.05): (CONTRADICTED, HOLDS),
        (5.6, 6.0, 3.0): (INCONCLUSIVE, INCONCLUSIVE),
        (6.0, 6.0, 0.2): (HOLDS, CONTRADICTED),
    }
    for i, ((d2, d6, noise), (by_one, similar)) in enumerate(cases.items()):
        write_ablation_d(tmp_path / str(i), {2: d2, 4: 5.0, 6: d6}, noise=noise)
        recorded = records_of(RunStore(tmp_path / str(i) / "runs"), SMOKE, 2)
        row = evaluate_claim(d_claim(stated("1")), recorded)
        assert row["status"] == by_one, (d2, noise, row)
        assert evaluate_claim(d_claim(SIMILAR, "d=4", "d=6"), recorded)["status"] == similar, (d6, noise)


def test_semi_supervised_claims_need_accepted_pseudo_labels(tmp_path: Path) -> None:
    store = RunStore(tmp_path / "runs")
    ids = [f"s{i}" for i in range(N)]
    for spec in get_experiment("ablation_ssl").specs(SMOKE, 1):
        per = {"id": ids, "joint_mm": [8.0] * N, "mesh_mm": [8.0] * N, "add_mustard_bottle": [80.0] * N, "coverage": [10.0] * N}
        history = (EpochLog(0, {}, {}, 0.0, {"pseudo_accepted": 0}),) if spec.config.semi else None
        store.write(spec, {"ho3d_joint_mm": 8.0}, {"total_s": 1.0}, RunExtra(per_sample={"ho3d": per}, semi_history=history))
    df = check_claims(tmp_path, SMOKE, 1)
    why = df.loc[df["key"] == "t5-ssim:ho3d_joint_mm", "why"].item()
    assert status(df, "t5-ssim:ho3d_joint_mm") == NOT_TESTABLE and "accepted no pseudo label" in why


def test_on_paper() -> None:
    df = check_on_paper()
    assert status(df, "t1-baseline:perturbed_joint_unaligned_mm") == HOLDS
    assert df.loc[df["key"] == "t1-baseline:perturbed_joint_unaligned_mm", "paper"].item() == "29.442 vs 32.988"
    assert status(df, "t1-refines") == HOLDS  # 29.442 against the text's 82.947 mm
    # the paper's own Table 5 contradicts "more than 5 % for contact coverage" for L_SDF (19.2 vs 14.7)
    assert status(df, "t5-geom-cover-SDF:ho3d_coverage") == CONTRADICTED
    assert status(df, "t5-geom-cover-Cham:ho3d_coverage") == HOLDS
    assert status(df, "t4c-dgcnn") == HOLDS  # 8.359 against 8.767: within 5 % of DGCNN's
    assert status(df, "t4a-k15:contactpose_joint_unaligned_mm") == HOLDS  # K = 15 gains -0.024 mm, under 5 % of 6.691
    assert status(df, "t2-liu:ho3d_add_avg") == HOLDS  # 81.4 - 69.9 = 11.5, as stated
    assert status(df, "t5-ssim:ho3d_joint_mm") == HOLDS  # 0.97 mm rounds to the stated 1 mm
    # the typo 32.988 is no evidence: the claim resting on it is marked, not tested
    typo = df.loc[df["key"] == "t1-dgcnn:contactpose_mesh_unaligned_mm"].iloc[0]
    assert typo["status"] == NOT_TESTABLE and typo["why"].startswith("rests on a misprint") and "32.988" in typo["why"]
    curves = df[df["metric"].str.startswith("curve_")]
    assert len(curves) == 2 and set(curves["status"]) == {NOT_TESTABLE}  # the paper prints no training curve
    assert set(df["status"]) <= {HOLDS, CONTRADICTED, NOT_TESTABLE}


def test_unknown_row_raises(tmp_path: Path) -> None:
    typo = Claim(
        "typo",
        "a typo",
        1,
        "ablation_d",
        Side("d=4", "contactpose_joint_unaligned_mm"),
        Side("d = 2", "contactpose_joint_unaligned_mm"),
        True,
    )
    write_ablation_d(tmp_path, {2: 6.0, 4: 5.0, 6: 5.02}, noise=0.2)
    with pytest.raises(ValueError, match=r"row 'd = 2', which experiment 'ablation_d' does not have; its rows: d=2, d=4, d=6"):
        evaluate_claim(typo, records_of(RunStore(tmp_path / "runs"), SMOKE, 2))


# ------------------------------------------------------------------ cost claims
def cost_table(drop: tuple[str, ...] = (), **changes: dict[str, float]) -> pd.DataFrame:
    """A cost table (``cost.csv``'s columns) on which every ratio claim of `COST_CLAIMS` holds, both
    forms; `changes` maps a model to the columns to overwrite, `drop` names models left out."""
    rows = {
        "pointnet": {"params": 1000},
        "pointnet2": {"params": 1000, "mac_gb": 8.0, "forward_ms": 5.0},
        "gcn_contact": {
            "params": 400,
            "gmacs": 2.0,
            "mac_gb": 3.0,
            "peak_forward_mib": 1.0,
            "peak_train_mib": 4.0,
            "forward_ms": 2.0,
            "train_ms": 3.0,
        },
        "dgcnn": {
            "params": 500,
            "gmacs": 3.0,
            "mac_gb": 4.0,
            "peak_forward_mib": 2.5,
            "peak_train_mib": 9.0,
            "forward_ms": 3.0,
            "train_ms": 4.0,
        },
    }
    rows |= {f"{m} (reference)": dict(rows[m]) for m in ("gcn_contact", "dgcnn")}
    for model, cols in changes.items():
        rows[model.replace("_ref", " (reference)")] |= cols
    return pd.DataFrame([{"model": m, "backbone": m.split(" ")[0], "batch": 64, **cols} for m, cols in rows.items() if m not in drop])


def mac_sweep(**by_form: list[float]) -> pd.DataFrame:
    """A `MAC_BY_D` table: GCN-Contact's memory access at d = 1, 2, ... per form."""
    return pd.DataFrame(
        [
            {"backbone": "gcn_contact", "form": form, "d": d, "mac_gb": v}
            for form, values in by_form.items()
            for d, v in enumerate(values, 1)
        ]
    )


def repeats_of(cost: pd.DataFrame | None) -> pd.DataFrame | None:
    """Two interleaved repeats (`claims.TIMINGS`) of each timed row of `cost`, 1 % apart: a tight interval."""
    if cost is None or "forward_ms" not in cost:
        return None
    timed = cost.dropna(subset=["forward_ms"])
    return pd.DataFrame(
        [
            {"model": m, "repeat": r, "forward_ms": f * (1 + 0.01 * r), "train_ms": t * (1 + 0.01 * r)}
            for m, f, t in timed[["model", "forward_ms", "train_ms"]].itertuples(index=False)
            for r in (0, 1)
        ]
    )


def cost_status(cost: pd.DataFrame | None, by_d: pd.DataFrame | None = None) -> dict[str, str]:
    return dict(zip(*claims.evaluate_cost_claims(cost, by_d, repeats_of(cost))[["key", "status"]].to_numpy().T, strict=True))


def test_cost_claims_are_one_list_with_paper_lines() -> None:
    """One definition per claim (unique keys, one 2.4x parameters claim), each GCN-Contact / DGCNN
    claim on both forms."""
    keys = [c.key for c in claims.COST_CLAIMS]
    assert len(keys) == len(set(keys))
    assert [c.key for c in claims.COST_CLAIMS if c.column == "params" and c.op == ">="] == ["cost-params-2.4x"]
    for c in claims.COST_CLAIMS:
        if "dgcnn" in (c.numerator, c.denominator) or c.kind == "flat":
            other = c.key.removesuffix(":reference")
            assert {other, other + ":reference"} <= set(keys)


def test_each_cost_claim_line_is_a_line_of_the_paper_that_says_it() -> None:
    here = Path(__file__).resolve().parents  # the checkout, or the folder holding it and shared/
    source = next((p / claims.PAPER_SOURCE for p in here[1:3] if (p / claims.PAPER_SOURCE).is_file()), None)
    if source is None:
        pytest.skip(f"the paper's LaTeX source ({claims.PAPER_SOURCE}) is not beside this checkout")
    lines = source.read_text().splitlines()
    words = {
        49: "less than half",
        84: "two times more efficient",
        99: "computationally efficient",
        157: "constant memory access",
        418: "X less the GPU memory cost",
    }
    for c in claims.COST_CLAIMS:
        assert words[c.line] in lines[c.line - 1], c.key


def test_cost_claims_on_a_constructed_table() -> None:
    """Each ratio claim holds on a table built to satisfy it, is contradicted where the ratio crosses
    its bound (strictly for "less than"), and is not testable without its rows, form or column."""
    sweep = mac_sweep(default=[10.0, 10.2, 10.4], reference=[12.0, 12.0, 12.5])
    assert set(cost_status(cost_table(), sweep).values()) == {HOLDS}
    moved = cost_status(
        cost_table(
            gcn_contact={"params": 500, "gmacs": 3.0},  # exactly half the baseline's parameters: not "less than half"
            dgcnn_ref={"peak_train_mib": 7.9, "train_ms": 2.0},
        ),
        sweep,
    )
    changed = {k: v for k, v in moved.items() if v != HOLDS}
    assert changed == {
        "cost-params-half": CONTRADICTED,
        "cost-params-half-pointnet": CONTRADICTED,  # 500 / 1000: not less than half
        "cost-params-2.4x": CONTRADICTED,  # 1000 / 500 = 2 < 2.4
        "cost-dgcnn-efficient:gmacs": CONTRADICTED,  # 3 / 3 is not < 1
        "cost-memory-dgcnn:peak_train_mib:reference": CONTRADICTED,  # 7.9 / 4 < 2
        "cost-dgcnn-efficient:train_ms:reference": CONTRADICTED,  # 3 / 2
    }
    row = claims.evaluate_cost_claim(
        next(c for c in claims.COST_CLAIMS if c.key == "cost-memory-dgcnn:peak_train_mib:reference"), cost_table()
    )
    assert row["effect"] == 9.0 / 4.0 and row["bound"] == "DGCNN (reference) / GCN-Contact (reference) >= 2"
    assert "at batch 64" in row["why"]
    # not testable: no table, a backbone missing, a form missing, a column not measured (no timing)
    assert set(cost_status(None).values()) == {NOT_TESTABLE}
    no_pn2 = cost_status(cost_table(drop=("pointnet2",)), sweep)
    assert {k for k, v in no_pn2.items() if v == NOT_TESTABLE} == {
        "cost-params-half",
        "cost-mac-half",
        "cost-efficient",
        "cost-params-2.4x",
    }
    no_ref_table = cost_table(drop=("gcn_contact (reference)", "dgcnn (reference)"))
    no_ref = claims.evaluate_cost_claims(no_ref_table, sweep, repeats_of(no_ref_table))
    untestable = no_ref[no_ref["status"] == NOT_TESTABLE]
    assert len(untestable) == 6 and untestable["key"].str.endswith(":reference").all()
    assert untestable["why"].str.contains("--impl default,reference").all()
    untimed = cost_status(cost_table().drop(columns=["forward_ms", "train_ms"]), sweep)
    assert {k for k, v in untimed.items() if v == NOT_TESTABLE} == {
        "cost-efficient",
        *(f"cost-dgcnn-efficient:{c}{f}" for c in ("forward_ms", "train_ms") for f in ("", ":reference")),
    }


def test_flat_in_d_claim_on_a_constructed_sweep() -> None:
    """max/min over d within 5 % holds (at 5 % exactly too), beyond it is contradicted; one form's
    sweep missing, one d only, or no sweep table: not testable."""
    table = cost_table()
    status = cost_status(table, mac_sweep(default=[10.0, 10.5, 10.0], reference=[10.0, 11.0]))
    assert status["cost-mac-flat-d"] == HOLDS and status["cost-mac-flat-d:reference"] == CONTRADICTED
    flat = next(c for c in claims.COST_CLAIMS if c.key == "cost-mac-flat-d:reference")
    row = claims.evaluate_cost_claim(flat, None, mac_sweep(default=[1.0, 9.0], reference=[10.0, 11.0, 10.5]))  # reads only its form
    assert row["status"] == CONTRADICTED and row["effect"] == pytest.approx(1.1) and row["why"].startswith("over d = 1, 2, 3")
    assert row["bound"] == "max/min memory access (GB) of GCN-Contact (reference) over d <= 1.05"
    status = cost_status(table, mac_sweep(default=[10.0, 10.1]))
    assert status["cost-mac-flat-d"] == HOLDS and status["cost-mac-flat-d:reference"] == NOT_TESTABLE
    assert cost_status(table, mac_sweep(default=[10.0]))["cost-mac-flat-d"] == NOT_TESTABLE
    assert cost_status(table, mac_sweep())["cost-mac-flat-d"] == NOT_TESTABLE  # header only: no GCN-Contact measured
    assert cost_status(table)["cost-mac-flat-d"] == NOT_TESTABLE


def test_check_claims_reads_the_cost_table_and_the_d_sweep(tmp_path: Path) -> None:
    cost_table(gcn_contact={"mac_gb": 5.0}).to_csv(tmp_path / "cost.csv", index=False)
    mac_sweep(default=[10.0, 12.0]).to_csv(tmp_path / claims.MAC_BY_D, index=False)
    df = check_claims(tmp_path, SMOKE, 1)
    assert status(df, "cost-params-2.4x") == HOLDS and status(df, "cost-mac-half") == CONTRADICTED
    assert status(df, "cost-mac-flat-d") == CONTRADICTED and status(df, "cost-mac-flat-d:reference") == NOT_TESTABLE
    assert set(df.loc[df["key"].str.startswith("cost-"), "key"]) == {c.key for c in claims.COST_CLAIMS}


def test_power_beside_every_verdict(tmp_path: Path) -> None:
    """Each measured claim carries its MDD, the paper's effect (Table 4b's d = 4 against d = 2 on
    ContactPose joints: 5.959 - 5.878 = 0.081 mm) and a third of it as the target; an inconclusive
    verdict says whether the effect is absent here or the test underpowered."""
    key = "t4b-d2:contactpose_joint_unaligned_mm"
    cases = {  # (d=2's mean, noise) -> the note: no effect measured, at noise 0.005 and 1 mm, and in between
        (5.0, 0.005): "MDD < paper effect: the effect is absent here",
        (5.0, 1.0): "underpowered (MDD >= paper effect)",
        (5.04, 0.2): "MDD < paper effect, but the interval still reaches it",
        (4.8, 1.0): "underpowered (MDD >= paper effect); the interval excludes the paper's effect nonetheless",
    }
    for i, ((d2, noise), note) in enumerate(cases.items()):
        write_ablation_d(tmp_path / str(i), {2: d2, 4: 5.0, 6: 5.0}, noise=noise)
        row = check_claims(tmp_path / str(i), SMOKE, 2).set_index("key").loc[key]
        assert row["status"] == INCONCLUSIVE and row["power"] == note, (d2, noise, row["power"])
        assert row["mdd"] == pytest.approx(max(row["effect"] - row["low"], row["high"] - row["effect"]))
        assert row["paper_effect"] == pytest.approx(0.081) and row["mdd_target"] == pytest.approx(0.027)
        assert row["powered"] == ("yes" if row["mdd"] <= 0.027 else "no")
    quiet, loud = (check_claims(tmp_path / str(i), SMOKE, 2).set_index("key").loc[key] for i in (0, 1))
    assert quiet["mdd"] < 0.01 < 0.2 < loud["mdd"] and quiet["samples_for_target"] <= N < loud["samples_for_target"]
    write_ablation_d(tmp_path / "holds", {2: 6.0, 4: 5.0, 6: 5.0}, noise=0.2)
    df = check_claims(tmp_path / "holds", SMOKE, 2).set_index("key")
    assert df.at[key, "status"] == HOLDS and df.at[key, "power"] == "" and df.at[key, "mdd"] > 0  # the MDD beside every verdict
    assert np.isnan(df.at["t4a-k10:contactpose_joint_unaligned_mm", "mdd"]) and np.isnan(df.at["cost-params-half", "mdd"])
    assert main(["--profile", "smoke", "--seeds", "2", "--out", str(tmp_path / "0")]) == 0
    md = (tmp_path / "0" / "claims.md").read_text()
    assert "| MDD | paper effect | MDD <= target | samples for target |" in md
    assert "| 0.081 | yes (0.027) |" in md and "; inconclusive, MDD < paper effect: the effect is absent here |" in md
    assert "## Power by table" in md and "| ablation_d | `contactpose_joint_unaligned_mm` | 60 | 2/2 |" in md
    tex = (tmp_path / "0" / "claims.tex").read_text()
    assert r"metric & test & verdict & effect [95 \% CI] & MDD \\" in tex  # rows of one wording told apart by metric
    assert r"(line 341)" in tex and r"\parbox[t]{124pt}{\raggedright ContactPose joint error, unaligned (mm)}" in tex
    # Table 1's DGCNN ContactPose mesh error is a misprint (the Baseline's Perturbed 32.988): no target from it
    misprint = next(c for c in claims.CLAIMS if c.key == "t1-dgcnn:contactpose_mesh_unaligned_mm")
    assert np.isnan(claims.paper_effect(misprint))
    assert claims.paper_effect(next(c for c in claims.CLAIMS if c.key == "t1-dgcnn:contactpose_joint_unaligned_mm")) == pytest.approx(2.889)


def test_training_curve_statistics() -> None:
    """Convergence: the first epoch whose test-split loss made 95 % of its fall; instability: the largest
    rise between semi-supervised epochs, from the last supervised one; none without a curve."""

    def record(sup: list[float], semi: list[float] | None = None) -> object:
        logs = [EpochLog(i, {}, {"loss": v}, 0.0) for i, v in enumerate(sup)]
        semi_logs = tuple(EpochLog(i, {}, {"loss": v}, 0.0) for i, v in enumerate(semi)) if semi else None
        return type("R", (), {"name": "row", "seed": 0, "extra": RunExtra(history=tuple(logs), semi_history=semi_logs)})()

    assert claims.epochs_to_converge(record([10.0, 5.0, 2.0, 1.1, 1.0])) == 4.0  # 10 - 0.95 * 9 = 1.45: epoch 4
    assert claims.epochs_to_converge(record([10.0, 1.0, 1.0])) == 2.0
    assert claims.semi_max_rise(record([3.0, 2.0], [2.5, 2.2, 2.6])) == pytest.approx(0.5)  # 2.0 -> 2.5 at the stage's start
    assert claims.semi_max_rise(record([3.0, 2.0], [1.9, 1.8])) == 0.0
    with pytest.raises(claims.NotTestable, match="no training curve"):
        claims.epochs_to_converge(record([1.0]))
    with pytest.raises(claims.NotTestable, match="no semi-supervised training curve"):
        claims.semi_max_rise(record([3.0, 2.0]))


def test_legacy_records_match_by_the_keys_they_hold(tmp_path: Path) -> None:
    """A record written before the config gained a field (here: `world`), or evaluated with settings the
    profile changed since, is read for its row and seed, and the report says so; one trained otherwise is not."""
    write_ablation_d(tmp_path, {2: 6.0, 4: 5.0, 6: 5.0}, noise=0.2)
    store = RunStore(tmp_path / "runs")
    for record in store.records("ablation_d"):
        data = json.loads(store.path(record.run_id).read_text())
        data["config"].pop("world", None)
        data["config"]["eval"]["obj_points"] += 1
        if data["name"] == "d=6":
            data["config"]["train"]["epochs"] += 1  # another training: not the profile's run
        data["run_id"] = RunSpec(record.experiment, record.name, record.config, record.seed, recorded=data["config"]).run_id
        store.remove(record.run_id)
        store.path(data["run_id"]).write_text(json.dumps(data))
    found = matching_records(store, "ablation_d", SMOKE, 2)
    assert sorted(found.rows) == ["d=2", "d=4"] and found.legacy == 4 and "world" in found.missing
    assert set(found.changed) == {"eval.obj_points"}
    df = check_claims(tmp_path, SMOKE, 2)
    assert status(df, "t4b-d2:contactpose_joint_unaligned_mm") == HOLDS
    assert "row 'd=6' not run" in df.loc[df["key"] == "t4b-d6:contactpose_joint_unaligned_mm", "why"].item()
    note = claims.legacy_note(tmp_path, SMOKE, 2)
    assert note.startswith("4 records are read by the config keys they hold") and "`world`" in note and "eval.obj_points" in note


def test_not_testable_by_design() -> None:
    """Liu et al. is published numbers only: not testable on records, with the reason, tested on the paper."""
    liu = next(c for c in claims.CLAIMS if c.key == "t2-liu:ho3d_add_avg")
    row = evaluate_claim(liu, lambda exp: Recorded({}))
    assert row["status"] == NOT_TESTABLE and "published numbers only" in row["why"]


def test_timing_claims_need_repeats_and_carry_a_t_interval() -> None:
    """A time ratio from interleaved repeats: the geometric mean with a t interval on the log ratios;
    one median per row is not testable; memory says it was counted, not measured on a GPU."""
    iv = ratio_interval(np.array([2.0, 2.2, 1.8, 2.1]), np.array([1.0, 1.1, 0.9, 1.0]))
    assert iv.estimate == pytest.approx(np.exp(np.mean(np.log([2.0, 2.0, 2.0, 2.1])))) and iv.low < iv.estimate < iv.high
    logs = np.log([2.0, 2.0, 2.0, 2.1])
    half = stats.t.ppf(0.975, 3) * logs.std(ddof=1) / 2  # t(3) times the standard error over 4 repeats
    assert iv.low == pytest.approx(np.exp(logs.mean() - half)) and iv.high == pytest.approx(np.exp(logs.mean() + half))
    assert iv.samples == 4
    with pytest.raises(ValueError, match="2 or more positive timings"):
        ratio_interval(np.array([1.0]), np.array([1.0]))
    timings = pd.DataFrame(
        [
            {"model": m, "repeat": r, "forward_ms": f * (1 + 0.05 * r), "train_ms": t * (1 + 0.05 * r)}
            for m, f, t in (("pointnet2", 5.0, 9.0), ("gcn_contact", 2.0, 3.0), ("dgcnn", 3.0, 4.0))
            for r in range(3)
        ]
    )
    verdicts = claims.evaluate_cost_claims(cost_table(), None, timings).set_index("key")
    row = verdicts.loc["cost-efficient"]
    assert row["status"] == HOLDS and row["effect"] == pytest.approx(2.5) and row["samples"] == 3  # 5 / 2 in every repeat
    assert "3 interleaved repeats" in row["why"] and "t interval" in row["why"]
    single = claims.evaluate_cost_claims(cost_table(), None, timings[timings["repeat"] == 0]).set_index("key")
    assert single.at["cost-efficient", "status"] == NOT_TESTABLE and "--repeats N, N >= 2" in single.at["cost-efficient", "why"]
    memory = verdicts.loc["cost-memory-dgcnn:peak_train_mib"]
    assert "not GPU memory" in memory["why"] and "MemTracker" in memory["why"]
    on_gpu = cost_table(gcn_contact={"cuda_peak_train_mib": 10.0, "device": "cuda:0 (NVIDIA H100)"}, dgcnn={"cuda_peak_train_mib": 15.0})
    gpu = claims.evaluate_cost_claims(on_gpu).set_index("key").loc["cost-memory-dgcnn:peak_train_mib"]
    assert gpu["effect"] == 1.5 and gpu["status"] == CONTRADICTED and "GPU memory measured on" in gpu["why"]


def test_metric_labels_name_the_set_the_error_and_its_unit() -> None:
    """A run metric reads as its set, quantity and unit; before refinement, the cost columns and the
    training curves by name; a key it does not know keeps its words."""
    assert metric_label("perturbed_joint_unaligned_mm") == "Perturbed ContactPose joint error, unaligned (mm)"
    assert metric_label("ho3d_before_mesh_mm") == "HO-3D mesh error, PA (mm), before refinement"
    assert metric_label("dexycb_add_potted_meat_can") == "DexYCB ADD-0.1D, potted meat can (%)"
    assert metric_label("dexycb_intersection_cm3") == "DexYCB intersection (cm³)"
    assert metric_label("mac_gb") == "memory access (GB)" and metric_label("my_plugin_score") == "my plugin score"
    assert claims.CURVE_NAMES[claims.CONVERGENCE] == "epochs to converge"


def test_claims_latex_prints_minus_signs_and_no_negative_zero() -> None:
    row = {"table": "ablation_d", "claim": "S2Contact's d = 4 beats d = 2", "line": 341, "metric": "contactpose_joint_mm"}
    row |= {"bound": "|effect| < 5% of B", "status": HOLDS, "effect": -2.04, "low": -8.4, "high": 5.2, "mdd": 0.004, "why": ""}
    df = pd.DataFrame([row, row | {"effect": -0.4}])  # the interval's error (3.5) keeps no decimal
    tex = claims_tex.latex(df, "Claims", "claims", measured=True)
    assert r"{\raggedright $-$2 [$-$8, 5]}" in tex and r"{\raggedright 0 [$-$8, 5]}" in tex  # -0.4 rounds to 0, not "-0"
    assert r"\textbar{}effect\textbar{}" in tex and r"\textit{S$^2$Contact's d = 4" in tex
    assert r"\renewcommand{\thetable}{C1}" in tex
    assert r"{\raggedright ContactPose joint error, PA (mm)}" in tex and "contactpose_joint" not in tex  # a name, not the key
    on_paper = claims_tex.latex(df.assign(paper="1 vs 2"), "On the paper", "claims_paper", measured=False)
    assert r"\renewcommand{\thetable}{P1}" in on_paper  # both reports fit one document without two "Table C1"
    # why a claim is not testable names files and keys wider than its column: they break at underscores
    untestable = row | {"status": NOT_TESTABLE, "effect": np.nan, "why": "mac_gb at 0 d in cost_mac_by_d.csv"}
    tex = claims_tex.latex(pd.DataFrame([untestable]), "Claims", "claims", measured=True)
    assert r"mac\_\allowbreak{}gb at 0 d in cost\_\allowbreak{}mac\_\allowbreak{}by\_\allowbreak{}d.csv" in tex


def test_bootstrap_resamples_each_objects_frames_among_themselves() -> None:
    """ADD "avg" over two objects of two frames each: a plain bootstrap leaves an object out of about
    one replicate in eight (an empty column, an undefined replicate); within strata none is, and each
    replicate's effect is the mean of per-object effects drawn from that object's frames alone."""
    nan = np.nan
    b = np.array([[[1.0, nan], [3.0, nan], [nan, 10.0], [nan, 20.0]]])
    a = b - np.array([[[0.5, nan], [1.5, nan], [nan, 2.0], [nan, 4.0]]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # "Mean of empty slice" would be an empty column
        iv = paired_bootstrap(a, b, lower_is_better=True, replicates=400)
    assert iv.estimate == pytest.approx(((0.5 + 1.5) / 2 + (2.0 + 4.0) / 2) / 2)
    # every replicate's effect is (one of 0.5, 1, 1.5) / 2 + (one of 2, 3, 4) / 2: from 1.25 to 2.75
    assert 1.25 <= iv.low < iv.estimate < iv.high <= 2.75 and iv.sd > 0
    assert iv.samples == 4
