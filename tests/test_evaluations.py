"""Shared evaluations (`bench.core.evaluations`): one network on one set with given settings is one
evaluation, whichever experiments show it."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest

from bench import sweep
from bench.core.experiments import EXPERIMENTS, SWEEP_PROFILES, get_experiment
from bench.core.runner import trained_model
from bench.core.store import RecordError, RunStore
from s2contact.train.pseudo import weights_digest

pytestmark = pytest.mark.usefixtures("sweep_cache")  # worlds in the session's cache, never the user's

SMOKE = SWEEP_PROFILES["smoke"]


def _one_row(monkeypatch: pytest.MonkeyPatch, experiment: str, row: str) -> None:
    """Experiment `experiment` cut to its row `row`, evaluated on the ContactPose-like set only."""
    exp = get_experiment(experiment)
    variants = tuple(v for v in exp.variants if v.name == row)
    monkeypatch.setitem(EXPERIMENTS, experiment, replace(exp, variants=variants, eval_sets=("contactpose",)))


def test_two_experiments_showing_one_model_write_one_evaluation(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """Table 1's GCN-Contact and Table 4b's d = 4 are the same model: one model folder, one
    evaluation on the ContactPose-like set of its weights, the same numbers in both records; ``--force`` evaluates
    again, and a corrupt evaluation is refused naming its file."""
    _one_row(monkeypatch, "contactpose", "GCN-Contact")
    _one_row(monkeypatch, "ablation_d", "d=4")
    for name in ("contactpose", "ablation_d"):
        assert sweep.main([name, "--profile", "smoke", "--out", str(tmp_path)]) == 0
    store = RunStore(tmp_path / "runs")
    (t1,), (t4b,) = store.records("contactpose"), store.records("ablation_d")
    assert t1.run_id != t4b.run_id and len([p for p in (tmp_path / "models").iterdir() if p.is_dir()]) == 1
    files = sorted((tmp_path / "evals").rglob("*.json"))
    assert len(files) == 1 and files[0].parent.name == "synth_contactpose-test"
    assert t1.extra.evaluations == t4b.extra.evaluations == {"contactpose": str(files[0].relative_to(tmp_path / "evals").with_suffix(""))}
    assert t1.metrics == t4b.metrics and t1.extra.per_sample == t4b.extra.per_sample
    kept = json.loads(files[0].read_text())
    assert kept["metrics"]["joint_mm"] == t1.metrics["contactpose_joint_mm"] and kept["key"]["set"] == ["synth_contactpose", "test"]
    # the evaluation is of the trained weights, which both records name
    weights = weights_digest(trained_model(tmp_path, store.spec(t1.run_id)))
    assert kept["key"]["weights"] == t1.extra.weights == t4b.extra.weights == weights

    before = files[0].read_text()
    assert sweep.main(["ablation_d", "--profile", "smoke", "--out", str(tmp_path), "--force"]) == 0
    again = json.loads(files[0].read_text())
    assert again["metrics"] == kept["metrics"] and files[0].read_text() != before  # computed and written again, same numbers

    files[0].write_text('{"format": "s2contact-eval/1", "metrics": ')  # a hand edit gone wrong
    store.remove(t4b.run_id)
    with pytest.raises(SystemExit) as refused:  # one line naming the file, exit status 2
        sweep.main(["ablation_d", "--profile", "smoke", "--out", str(tmp_path)])
    assert refused.value.code == 2 and f"corrupt evaluation record {files[0]}" in capsys.readouterr().err


def test_an_evaluation_is_of_the_networks_weights(tmp_path: Path) -> None:
    """A model folder retrained to other weights (its checkpoint lost, another CPU) is evaluated
    again, never shown with the kept evaluation of the weights it no longer has; the same weights
    read the kept one back without computing; the oracle's key has no weights."""
    import torch

    from bench.core.evaluations import EvaluationStore
    from s2contact.data import build_dataset
    from s2contact.refine.evaluate import EvalConfig
    from s2contact.train.stages import EvaluationOf, SetEvaluation

    ds, cfg = build_dataset("synth_contactpose", "test", profile="smoke"), EvalConfig()
    store = EvaluationStore(tmp_path, {"model": "gcn_contact-abc"}, "gcn_contact-abc", 0, torch.device("cpu"))
    computed: list[str] = []

    def compute(value: float) -> SetEvaluation:
        computed.append(str(value))
        return SetEvaluation({"joint_mm": value}, {"id": ["a"], "joint_mm": [value]}, 1.0)

    first, first_id = store.evaluate_once(EvaluationOf("contactpose", ds, "fp", cfg, "w1"), lambda _: compute(10.0))
    again, again_id = store.evaluate_once(EvaluationOf("contactpose", ds, "fp", cfg, "w1"), lambda _: compute(99.0))
    other, other_id = store.evaluate_once(EvaluationOf("contactpose", ds, "fp", cfg, "w2"), lambda _: compute(11.0))
    assert computed == ["10.0", "11.0"] and again_id == first_id != other_id
    assert again.metrics == first.metrics == {"joint_mm": 10.0} and other.metrics == {"joint_mm": 11.0}
    assert json.loads((tmp_path / "evals" / f"{other_id}.json").read_text())["key"]["weights"] == "w2"
    assert "weights" not in store.key(EvaluationOf("contactpose", ds, "fp", cfg, None))


def test_an_evaluation_part_way_is_kept_beside_its_record_until_it_is_written(tmp_path: Path) -> None:
    """compute() is given ``<record>.partial`` for its batches; a compute that dies leaves it for
    the next try, which gets the same file; the record written, it is gone; --force starts afresh."""
    import torch

    from bench.core.evaluations import EvaluationStore
    from s2contact.data import build_dataset
    from s2contact.refine.evaluate import EvalConfig
    from s2contact.train.stages import EvaluationOf, SetEvaluation

    ds = build_dataset("synth_contactpose", "test", profile="smoke")
    of = EvaluationOf("contactpose", ds, "fp", EvalConfig(), "w1")
    store = EvaluationStore(tmp_path, {"model": "m"}, "m", 0, torch.device("cpu"))
    given: list[Path] = []

    def dies(progress: Path) -> SetEvaluation:
        given.append(progress)
        progress.write_text("two batches")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        store.evaluate_once(of, dies)
    record = store.path(of)
    assert given == [record.with_suffix(".partial")] and given[0].read_text() == "two batches" and not record.exists()

    def finishes(progress: Path) -> SetEvaluation:
        given.append(progress)
        assert progress.read_text() == "two batches"  # what the killed try kept
        return SetEvaluation({"joint_mm": 1.0}, {"id": ["a"], "joint_mm": [1.0]}, 2.0)

    store.evaluate_once(of, finishes)
    assert given[1] == given[0] and record.is_file() and not given[0].exists()
    given[0].write_text("stale")
    forced = EvaluationStore(tmp_path, {"model": "m"}, "m", 0, torch.device("cpu"), reevaluate="sweep-1")
    found: list[bool] = []
    two = SetEvaluation({"joint_mm": 2.0}, {"id": ["a"], "joint_mm": [2.0]}, 1.0)
    forced.evaluate_once(of, lambda progress: found.append(progress.exists()) or two)
    assert found == [False] and json.loads(record.read_text())["metrics"] == {"joint_mm": 2.0}  # --force: the old progress went first
    assert json.loads(record.read_text())["forced"] == "sweep-1"
    # the forced sweep's next run of this network shares what it made; another forced sweep makes it again
    forced_by = lambda token: EvaluationStore(tmp_path, {"model": "m"}, "m", 0, torch.device("cpu"), reevaluate=token)  # noqa: E731
    shared, _ = forced_by("sweep-1").evaluate_once(of, dies)
    assert shared.metrics == {"joint_mm": 2.0}
    three = SetEvaluation({"joint_mm": 3.0}, {"id": ["a"], "joint_mm": [3.0]}, 1.0)
    again, _ = forced_by("sweep-2").evaluate_once(of, lambda p: three)
    assert again.metrics == {"joint_mm": 3.0}
    record.write_text("{ truncated")  # a corrupt record: refused by name without --force, repaired by it
    with pytest.raises(RecordError, match="corrupt evaluation record"):
        store.evaluate_once(of, dies)
    repaired, _ = forced_by("sweep-3").evaluate_once(of, lambda p: two)
    assert repaired.metrics == {"joint_mm": 2.0}
