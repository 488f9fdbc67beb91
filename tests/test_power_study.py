"""bench.studies.power: the sweep's work counted as the sweep shares it, its hours from unit costs,
the size each target needs, and the MDD carried to other sizes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from bench.core.experiments import SWEEP_PROFILES, TRAIN_SET, get_experiment
from bench.core.run_config import VAL_SPLIT
from bench.core.store import RunSpec, RunStore
from bench.report.bootstrap import paired_bootstrap
from bench.report.claims.paper import CLAIMS
from bench.studies import power
from s2contact.data import build_dataset
from s2contact.train.stages import RunExtra

pytestmark = pytest.mark.usefixtures("sweep_cache")  # worlds in the session's cache, never the user's

SMOKE = SWEEP_PROFILES["smoke"]


def test_the_sweep_work_is_counted_once_per_shared_network() -> None:
    """At one seed: Table 1's five trained backbones, 4a's three K at d = 1, 4b's d = 2 and 6 (d = 4
    is Table 1's GCN-Contact), 4c's K* = 5 and 25 (K* = 10 is Table 1's combined); Table 2's
    ContactOpt and w/o semi are Table 1's Baseline and GCN-Contact. Evaluations: Perturbed, Table
    1's seven rows; DexYCB, Table 3's three; ContactPose 7 + 4 + 2 + 2 and HO-3D 4 + 4 + 2 + 3 + 5
    (each table's new rows, the oracle once). Seeds multiply everything."""
    one, two = power.sweep_work(SMOKE, 1), power.sweep_work(SMOKE, 2)
    assert one.trainings == {"pointnet2": 1, "dgcnn": 1, "gcn_contact": 6, "pointnet": 1, "gcn_contact_combined": 3}
    assert one.evaluations == {"perturbed": 7, "contactpose": 15, "ho3d": 18, "dexycb": 3}
    assert one.semi_stages == 6  # w/ semi (= S2Contact = Table 3's), recalibrated, w/o L_Cham, L_SDF, L_cont, L_SSIM
    assert one.semi_teachers == 1 and two.semi_teachers == 2  # every stage of a seed starts from its GCN-Contact w/o semi
    assert {k: 2 * v for k, v in one.trainings.items()} == two.trainings and two.semi_stages == 12
    assert {k: 2 * v for k, v in one.evaluations.items()} == two.evaluations
    assert one.val_samples == len(build_dataset(TRAIN_SET[0], VAL_SPLIT, profile="smoke")) > 0  # the training set's validation split
    assert one.unlabelled_frames == 4 and one.set_sizes["perturbed"] == len(
        one.spec["perturbed"].config.dataset(*one.spec["perturbed"].config.eval_sets["perturbed"])
    )


def test_sweep_hours_add_the_units_times_the_work() -> None:
    work = power.sweep_work(SMOKE, 1)
    units = {f"train step {b}": 1.0 for b in work.trainings} | {"label frame": 2.0, "semi step": 3.0}
    units |= {f"val sample {b}": 0.5 for b in work.trainings}
    units |= {f"eval sample {s}": 4.0 for s in work.evaluations}
    sizes = dict.fromkeys(work.evaluations, 10)
    steps = SMOKE.train.epochs * SMOKE.train.max_steps_per_epoch
    # the first labelling pass once for the seed's one teacher, the later ones per stage; every stage's steps
    passes = 1 + 6 * (SMOKE.semi_train.epochs - 1)
    semi = passes * work.unlabelled_frames * 2.0 + 6 * SMOKE.semi_train.epochs * SMOKE.semi_train.max_steps_per_epoch * 3.0
    # every epoch of the 12 trainings and the 6 stages validates on the validation split
    validation = (12 * SMOKE.train.epochs + 6 * SMOKE.semi_train.epochs) * work.val_samples * 0.5
    expected = 12 * steps * 1.0 + validation + semi + sum(work.evaluations.values()) * 10 * 4.0
    assert power.sweep_hours(work, SMOKE, units, sizes) == pytest.approx(expected / 3600)
    more = power.sweep_hours(work, SMOKE, units, sizes | {"perturbed": 20})
    assert more - power.sweep_hours(work, SMOKE, units, sizes) == pytest.approx(7 * 10 * 4.0 / 3600)


def test_the_headline_sizes_are_what_the_issue_targets_need() -> None:
    """Each set is sized by the largest need of its headline comparisons at the seed count; a set
    without one keeps its profile's size; a need the seeds alone cannot meet stays inf."""
    work = power.sweep_work(SMOKE, 1)
    need = pd.DataFrame(
        {
            "claim": ["x", "y", "z", "w"],
            "set": ["perturbed", "perturbed", "ho3d", "ho3d"],
            "seeds": [1, 1, 1, 3],
            "issue_target": [1.2, 0.5, 0.35, 0.35],
            "samples_for_issue_target": [300.0, 700.0, float("inf"), 50.0],
        }
    )
    sizes = power.headline_sizes(need, work)
    assert sizes["perturbed"] == 700 and sizes["ho3d"] == float("inf")
    assert sizes["contactpose"] == work.set_sizes["contactpose"] and sizes["dexycb"] == work.set_sizes["dexycb"]
    rng = np.random.default_rng(1)
    iv = paired_bootstrap(rng.normal(10, 2, (3, 30, 1)), rng.normal(11, 2, (3, 30, 1)), lower_is_better=True)
    claim = next(c for c in CLAIMS if c.key in power.HEADLINE)
    row = power.needs([(claim, iv, "")], [3]).iloc[0]
    assert row["samples_for_issue_target"] == iv.samples_for(power.HEADLINE[claim.key], 3)
    assert row["samples_for_target"] == iv.samples_for(power.target_of(claim), 3)


def test_the_tradeoff_carries_each_claims_spread_to_other_sizes() -> None:
    rng = np.random.default_rng(0)
    a, b = rng.normal(10, 2, (3, 40, 1)), rng.normal(11, 2, (3, 40, 1))
    iv = paired_bootstrap(a, b, lower_is_better=True)
    claim = next(c for c in CLAIMS if c.key == "t1-baseline:perturbed_joint_unaligned_mm")
    work = power.sweep_work(SMOKE, 1)
    units = {f"train step {k}": 0.0 for k in work.trainings} | {f"val sample {k}": 0.0 for k in work.trainings}
    units |= {"label frame": 0.0, "semi step": 0.0} | {f"eval sample {s}": 1.0 for s in work.evaluations}
    df = power.tradeoff([(claim, iv, "")], {1: work}, SMOKE, units, [40, 160])
    assert df["mdd"].tolist() == pytest.approx([iv.mdd_at(40, 1), iv.mdd_at(160, 1)])
    assert df["target"].iloc[0] == pytest.approx(power.target_of(claim)) and df["set"].iloc[0] == "perturbed"
    assert df["set_eval_hours"].tolist() == pytest.approx([7 * 40 / 3600, 7 * 160 / 3600])


def test_a_store_without_records_is_refused_in_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "runs").mkdir()
    with pytest.raises(SystemExit):
        power.main(["--store", str(tmp_path), "--out", str(tmp_path), "--profile", "smoke"])
    assert "no record at profile smoke measures a claim with a target" in capsys.readouterr().err


def test_a_spread_is_borrowed_from_records_trained_otherwise_only_when_asked(tmp_path: Path) -> None:
    """Records of Table 4b trained for another number of epochs are other networks: they give no
    interval at the profile, and with `borrow` they give the spread, the note naming the difference."""
    rng = np.random.default_rng(0)
    difficulty = rng.gamma(4.0, 2.0, 40)
    store = RunStore(tmp_path / "runs")
    for spec in get_experiment("ablation_d").specs(SMOKE, 2):
        if spec.config.backbone is None:  # the oracle row
            continue
        values = difficulty + spec.config.model["d"] + rng.normal(0, 0.2, 40)
        per = {"id": [f"s{i}" for i in range(40)], "joint_unaligned_mm": values.tolist()}
        store.write(
            spec, {"contactpose_joint_unaligned_mm": float(values.mean())}, {"total_s": 1.0}, RunExtra(per_sample={"contactpose": per})
        )
        data = json.loads(store.path(spec.run_id).read_text())
        data["config"]["train"]["epochs"] = SMOKE.train.epochs + 2
        data["run_id"] = RunSpec(spec.experiment, spec.name, spec.config, spec.seed, recorded=data["config"]).run_id
        store.remove(spec.run_id)
        store.path(data["run_id"]).write_text(json.dumps(data))
    key = "t4b-d2:contactpose_joint_unaligned_mm"
    assert key not in {c.key for c, _, _ in power.intervals(store, SMOKE, 2)}
    found = {c.key: (iv, note) for c, iv, note in power.intervals(store, SMOKE, 2, borrow=True)}
    iv, note = found[key]
    assert iv.estimate == pytest.approx(-2.0, abs=0.3) and iv.samples == 40 and iv.seeds == (2, 2)  # d = 2 is 2 mm worse than d = 4
    assert note == f"borrowed from records trained with train.epochs {SMOKE.train.epochs + 2} (profile {SMOKE.train.epochs})"


def test_every_unit_of_the_sweeps_work_is_measured() -> None:
    """A training step and a validated sample of each backbone, a labelled frame and a step of the
    semi-supervised stage, and a sample of each evaluation set: each timed after its warm-up, each a positive number of
    seconds (no value asserted: timings are the benchmarks' business)."""
    import torch

    work = power.sweep_work(SMOKE, 1)
    units = power.measure_units(work, SMOKE, 1, 1, torch.device("cpu"))
    want = {f"{u} {b}" for b in work.trainings for u in ("train step", "val sample")}
    want |= {"label frame", "semi step"} | {f"eval sample {s}" for s in work.evaluations}
    assert set(units) == want and all(v >= 0 for v in units.values()) and units["label frame"] > 0
