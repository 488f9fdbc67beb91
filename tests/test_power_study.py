"""bench.studies.power: the size each target needs, the MDD carried to other sizes against the
hours it costs, and the unit costs measured (the sweep's work is counted in tests/test_work.py)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from bench.core.experiments import EXPERIMENTS, SWEEP_PROFILES, get_experiment
from bench.core.store import RunSpec, RunStore
from bench.core.work import Work, sweep_work
from bench.report.bootstrap import paired_bootstrap
from bench.report.claims.paper import CLAIMS
from bench.studies import power
from s2contact.train.stages import RunExtra

pytestmark = pytest.mark.usefixtures("sweep_cache")  # worlds in the session's cache, never the user's

SMOKE = SWEEP_PROFILES["smoke"]


def smoke_work(seeds: int) -> Work:
    return sweep_work(EXPERIMENTS.values(), SMOKE, seeds)


def test_the_headline_sizes_are_what_the_issue_targets_need() -> None:
    """Each set is sized by the largest need of its headline comparisons at the seed count; a set
    without one keeps its profile's size; a need the seeds alone cannot meet stays inf."""
    work = smoke_work(1)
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
    work = smoke_work(1)
    units = {f"train step {k}": 0.0 for k in work.train_steps} | {f"val sample {k}": 0.0 for k in work.train_steps}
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

    work = smoke_work(1)
    units = power.measure_units(work, SMOKE, 1, 1, torch.device("cpu"))
    want = {f"{u} {b}" for b in work.train_steps for u in ("train step", "val sample")}
    want |= {"label frame", "semi step"} | {f"eval sample {s}" for s in work.evaluations}
    assert set(units) == want and all(v > 0 and math.isfinite(v) for v in units.values())
