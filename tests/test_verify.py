"""bench.verify and what it compares: the machine fields and data fingerprints in every record."""

from __future__ import annotations

import json
import math
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from _helpers import refusal
from test_synthetic_datasets import _sample

from bench import sweep, verify
from bench.core.experiments import EXPERIMENTS, SWEEP_PROFILES, get_experiment
from bench.core.runner import model_dir
from bench.core.store import RunStore
from s2contact.data import SampleDataset
from s2contact.data.fingerprint import fingerprint

pytestmark = pytest.mark.usefixtures("sweep_cache")


class _Listed(SampleDataset):
    def __init__(self, samples: list) -> None:
        self.samples, self.name, self.split = samples, "listed", "test"

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, i: int):
        return self.samples[i]


def test_fingerprint_sees_every_value() -> None:
    """Equal data, equal fingerprint; one contact value, one vertex or the order changes it."""
    a = [_sample(), _sample(meta={"id": "s2"})]
    assert fingerprint(_Listed(a)) == fingerprint(_Listed([_sample(), _sample(meta={"id": "s2"})]))
    contact = np.array([0.0, 0.5, 1.0, 0.3])
    others = {fingerprint(_Listed(s)) for s in ([_sample(obj_contact=contact), a[1]], [a[1], a[0]], a[:1])}
    assert fingerprint(_Listed(a)) not in others and len(others) == 3


def test_drift_differences_and_choice() -> None:
    assert verify.largest_drift({"a": 2.0, "b": 10.0}, {"a": 2.0, "b": 11.0, "c": 1.0}) == (pytest.approx(0.1), "b")
    assert verify.largest_drift({"a": math.nan}, {"a": 1.0}) == (math.inf, "a")
    assert verify.differences({"cpu_isa": "AVX2", "packages": {"torch": "2.1"}}, {"cpu_isa": "AVX512", "packages": {"torch": "2.1"}}) == [
        "cpu_isa: AVX2 -> AVX512"
    ]
    assert verify.differences({}, {"threads": 2}) == ["threads: not recorded -> 2"]
    runs = list(range(10))
    assert verify.choose(runs, 3) == [0, 3, 6] and verify.choose(runs, 0) == runs
    assert verify.largest_drift({"a": 1.0}, {"a": 1.0}) == (0.0, None)


def test_tolerance_verdict() -> None:
    """Every metric beyond the tolerance is named with its drift, per run, in one line."""
    recorded, rerun = {"a": 10.0, "b": 2.0, "c": math.inf}, {"a": 11.0, "b": 2.0000001, "c": 3.0}
    assert verify.beyond(recorded, rerun, 0.05) == ["a (0.1)", "c (inf)"]
    assert verify.beyond(recorded, rerun, 0.2) == ["c (inf)"] and verify.beyond({"a": 1.0}, {"a": 1.0}, 0.0) == []
    # a recorded metric the rerun lost fails the check; one only the rerun has is new code, not drift
    assert verify.beyond({"a": 1.0, "gone": 2.0}, {"a": 1.0, "new": 3.0}, 0.0) == ["gone (missing from the rerun)"]
    rows = [
        {"run": "r1", "largest_drift": 0.0, "beyond_tolerance": "none"},
        {"run": "r2", "largest_drift": 0.1, "beyond_tolerance": "a (0.1); c (inf)"},
    ]
    assert verify.verdict(rows, 0.05) == (False, "verify: FAIL, 1 of 2 run(s) drift beyond the tolerance 0.05: r2: a (0.1); c (inf)")
    assert verify.verdict(rows[:1], 0.05) == (True, "verify: OK, all 1 run(s) within the tolerance 0.05 (largest drift 0)")


@pytest.mark.parametrize("value", ["-1", "nan", "inf", "five"])
def test_verify_refuses_a_bad_tolerance(value: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        verify.main(["ablation_d", "--tolerance", value])
    assert "--tolerance: must be a" in capsys.readouterr().err


def test_verify_reruns_and_reports_what_differs(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """A recorded smoke run, edited as if another machine had made it: the rerun here reports its
    metric drift, the environment and data fields that differ, and the claims report is compared;
    the drifting metric fails the check (exit 1, run and metric named), the untouched record passes
    it, and a metric set to 999 fails it at any tolerance short of its drift."""
    exp = get_experiment("ablation_d")
    monkeypatch.setitem(
        EXPERIMENTS, "verify_check", replace(exp, name="verify_check", variants=exp.variants[1:2], eval_sets=("contactpose",))
    )
    store_root = tmp_path / "store"
    assert sweep.main(["verify_check", "--profile", "smoke", "--out", str(store_root)]) == 0
    (spec,) = get_experiment("verify_check").specs(SWEEP_PROFILES["smoke"], 1)
    store = RunStore(store_root / "runs")
    record = json.loads(store.path(spec).read_text())  # the file, to corrupt it as a hand edit would
    assert set(record["extra"]["data"]) == {
        "synth_perturbed_contactpose/train",
        "synth_perturbed_contactpose/test",
        "synth_contactpose/test",
    }
    assert record["versions"]["cpu_isa"] and record["versions"]["packages"]["torch"]
    record["versions"]["cpu_isa"] = "ANOTHER"
    original = record["metrics"]["contactpose_joint_mm"]
    record["metrics"]["contactpose_joint_mm"] *= 1.25
    record["extra"]["data"]["synth_contactpose/test"] = "0" * 16
    store.path(spec).write_text(json.dumps(record))
    out = tmp_path / "verify"
    assert verify.main(["verify_check", "--profile", "smoke", "--store", str(store_root), "--out", str(out)]) == 1
    (row,) = pd.read_csv(out / "verify.csv").to_dict("records")
    assert row["run"] == spec.run_id and row["metric"] == "contactpose_joint_mm" and row["largest_drift"] == pytest.approx(0.2, rel=1e-6)
    assert row["environment_differs"].startswith("cpu_isa: ANOTHER -> ")
    assert row["data_differs"].startswith("synth_contactpose/test: 0000000000000000 -> ")
    printed = capsys.readouterr().out
    assert "claims whose verdict would change: none" in printed.splitlines()  # one smoke row: no claim can move
    assert printed.splitlines()[-1] == (
        f"verify: FAIL, 1 of 1 run(s) drift beyond the tolerance 1e-06: {spec.run_id}: contactpose_joint_mm (0.2)"
    )

    # --trained: the store's network is copied, so the rerun trains nothing and evaluates it to the
    # same metrics as the retrained one above; a store without that network is refused by name
    trained = tmp_path / "verify_trained"
    check = ["verify_check", "--profile", "smoke", "--store", str(store_root), "--out", str(trained), "--trained"]
    assert verify.main(check) == 1
    again, retrained = RunStore(trained / "runs").read(spec), RunStore(out / "runs").read(spec)
    assert again.extra.resumed_from_epoch == len(record["extra"]["history"]) > 0 == retrained.extra.resumed_from_epoch
    assert again.metrics == retrained.metrics
    assert verify.main([*check, "--tolerance", "0.25"]) == 0  # the drift of 0.2 is within it
    capsys.readouterr()

    record["metrics"]["contactpose_joint_mm"] = original  # the untouched record: passes at the default
    store.path(spec).write_text(json.dumps(record))
    assert verify.main(check) == 0
    assert capsys.readouterr().out.splitlines()[-1] == "verify: OK, all 1 run(s) within the tolerance 1e-06 (largest drift 0)"
    record["metrics"]["contactpose_joint_mm"] = 999.0
    store.path(spec).write_text(json.dumps(record))
    assert verify.main([*check, "--tolerance", "0.05"]) == 1
    assert (
        capsys.readouterr()
        .out.splitlines()[-1]
        .startswith(f"verify: FAIL, 1 of 1 run(s) drift beyond the tolerance 0.05: {spec.run_id}: contactpose_joint_mm (")
    )
    foreign = tmp_path / "mine"  # not a verify scratch folder: refused before any rerun, left as it was
    (foreign / "notes.txt").parent.mkdir()
    (foreign / "notes.txt").write_text("mine")
    err = refusal(verify.main, ["verify_check", "--profile", "smoke", "--store", str(store_root), "--out", str(foreign)])
    assert f"--out {foreign} holds files that bench.verify did not write" in err and [p.name for p in foreign.iterdir()] == ["notes.txt"]
    shutil.rmtree(model_dir(store_root, spec))
    with pytest.raises(SystemExit):
        verify.main(["verify_check", "--profile", "smoke", "--store", str(store_root), "--out", str(tmp_path / "v3"), "--trained"])
    assert f"{model_dir(store_root, spec) / 'checkpoint.pt'}: the store has no trained network of {spec.run_id}" in capsys.readouterr().err


def test_verdict_changes_names_each_claim_a_rerun_moves(tmp_path: Path) -> None:
    """Constructed Table 4b records where d = 4 beats d = 2 by 1 mm; reruns in which d = 2 and d = 6
    come out 1 mm better than d = 4 turn both of Table 4b's claims, and only those, from holds to contradicted."""
    from test_claims import write_ablation_d

    write_ablation_d(tmp_path / "store", {2: 6.0, 4: 5.0, 6: 5.02}, noise=0.2)
    write_ablation_d(tmp_path / "scratch", {2: 4.0, 4: 5.0, 6: 4.0}, noise=0.2)
    reruns = [r for r in RunStore(tmp_path / "scratch" / "runs").records("ablation_d") if r.name != "d=4"]
    changes = verify.verdict_changes(tmp_path / "store", tmp_path / "scratch", reruns, "smoke", 2)
    assert changes == [
        "t4b-d2:contactpose_joint_unaligned_mm: holds -> contradicted",
        "t4b-d6:contactpose_joint_unaligned_mm: holds -> contradicted",
    ]
    assert verify.verdict_changes(tmp_path / "store", tmp_path / "scratch", [], "smoke", 2) == []


def test_verify_scratch_is_emptied_and_a_foreign_folder_refused(tmp_path: Path) -> None:
    """An earlier verify's scratch folder is emptied (its networks and evaluations are never reused);
    a folder with files verify did not write, such as the user's own store, is refused by name."""
    scratch = verify.scratch_folder(tmp_path / "v")
    (scratch / "models" / "m").mkdir(parents=True)
    (scratch / "verify.csv").write_text("old")
    assert verify.scratch_folder(scratch) == scratch and sorted(p.name for p in scratch.iterdir()) == [verify.SCRATCH_MARK]
    (tmp_path / "mine" / "runs").mkdir(parents=True)
    with pytest.raises(ValueError, match=f"--out {tmp_path / 'mine'} holds files that bench.verify did not write"):
        verify.scratch_folder(tmp_path / "mine")
    assert (tmp_path / "mine" / "runs").is_dir()
    (scratch / "thesis.tex").write_text("mine")  # the user's file put in an old scratch folder: refused, kept
    with pytest.raises(ValueError, match=r"did not write \(thesis.tex\)"):
        verify.scratch_folder(scratch)
    assert (scratch / "thesis.tex").read_text() == "mine"


def test_verify_refuses_an_empty_store(tmp_path: Path) -> None:
    err = refusal(verify.main, ["ablation_d", "--profile", "smoke", "--store", str(tmp_path)])
    assert f"no recorded runs of ablation_d at profile smoke in {tmp_path / 'runs'}" in err
