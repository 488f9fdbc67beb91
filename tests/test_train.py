"""The trainer: loss and class weights, learning, checkpoints and exact resume after a kill."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from backbones import build_contact_model
from s2contact.data import FirstSamples, build_dataset
from s2contact.data.batch import BatchConfig, make_batch
from s2contact.data.sample import Sample
from s2contact.geometry.contact import class_weights
from s2contact.refine.diffcontact import RefineConfig
from s2contact.refine.evaluate import EvalConfig, evaluate
from s2contact.train.trainer import CHECKPOINT, SupervisedObjective, TrainConfig, Trainer, contact_nll, load_checkpoint, training_histogram

CPU = torch.device("cpu")
SMALL = TrainConfig(epochs=2, batch_size=4, obj_points=128, max_steps_per_epoch=2)


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory):
    root = tmp_path_factory.mktemp("cache")
    return build_dataset("synth_perturbed_contactpose", "train", profile="smoke", root=root), build_dataset(
        "synth_perturbed_contactpose", "test", profile="smoke", root=root
    )


def test_contact_nll_on_constructed_logits() -> None:
    target = torch.tensor([[0.05, 0.55, 0.95]])  # classes 0, 5, 9
    w = torch.ones(10)
    uniform = torch.zeros(1, 3, 10)
    assert contact_nll(uniform, target, w).item() == pytest.approx(math.log(10), rel=1e-6)
    sure = torch.full((1, 3, 10), -30.0)
    sure[0, [0, 1, 2], [0, 5, 9]] = 30.0
    assert contact_nll(sure, target, w).item() < 1e-6
    # class weights: a weighted mean, so weighting only class 9 up makes its error dominate
    wrong = torch.zeros(1, 3, 10)
    wrong[0, 2, 0] = 10.0  # the class-9 point is confidently wrong
    w9 = torch.ones(10)
    w9[9] = 8.0
    assert contact_nll(wrong, target, w9) > contact_nll(wrong, target, w)


def test_training_histogram_is_the_expected_input_count(data) -> None:
    train, _ = data
    h = training_histogram(train, obj_points=100)
    assert h.sum().item() == pytest.approx(len(train) * (778 + 100))
    s = train[0]
    one = torch.bincount(torch.as_tensor(np.floor(np.clip(s.hand_contact * 10, 0, 9))).long(), minlength=10).double()
    assert (h >= one).all() and h[0] > h[9]  # every sample's bins are in the sum; most points are not in contact
    w = class_weights(h)
    p = h / h.sum()
    assert float((w.double() * p).sum()) == pytest.approx(1.0, rel=1e-5)
    unlabelled = _Unlabelled(train)
    with pytest.raises(ValueError, match="no contact labels"):
        training_histogram(unlabelled)


class _Unlabelled(torch.utils.data.Dataset):
    def __init__(self, base):
        self.base, self.name, self.split = base, "unlabelled", "train"

    def __len__(self) -> int:
        return 1

    def __getitem__(self, i: int) -> Sample:
        return self.base[i].replace(hand_contact=None)


def _trainer(checkpoint: Path | None = None, cfg: TrainConfig = SMALL) -> Trainer:
    torch.manual_seed(0)
    return Trainer(build_contact_model("gcn_contact", k=4, d=1, embed_dim=64), cfg, CPU, seed=0, checkpoint_dir=checkpoint)


def test_training_reduces_the_loss(data, tmp_path_factory: pytest.TempPathFactory) -> None:
    # the unperturbed grasps: contact follows from the input (perturbed inputs make it ambiguous)
    train = build_dataset("synth_contactpose", "train", profile="smoke", root=data[0].folder.root.parent)
    objective = SupervisedObjective(class_weights(training_histogram(train, 128)))
    cfg = TrainConfig(epochs=30, batch_size=4, obj_points=128, max_steps_per_epoch=1, lr=3e-3, random_rotation=False, object_jitter=0.0)
    result = _trainer(cfg=cfg).fit(FirstSamples(train, 4), objective)
    losses = np.array([h.train["loss"] for h in result.history])
    assert losses[-5:].mean() < 0.85 * losses[0]  # measured 0.77; the object points are redrawn each epoch: compare a window


def test_resume_after_a_kill_ends_where_an_uninterrupted_run_ends(tmp_path: Path, data) -> None:
    train, test = data
    objective = SupervisedObjective(class_weights(training_histogram(train, 128)))
    full = _trainer(tmp_path / "full")
    full.fit(train, objective, test)
    # "killed" after epoch 1: train one epoch, then a fresh process (new trainer) resumes
    first = _trainer(tmp_path / "cut", TrainConfig(**{**SMALL.__dict__, "epochs": 1}))
    first.fit(train, objective)
    state = load_checkpoint(tmp_path / "cut" / CHECKPOINT)
    state["config"]["epochs"] = 2  # continue the same run for its second epoch
    torch.save(state, tmp_path / "cut" / CHECKPOINT)
    resumed = _trainer(tmp_path / "cut")
    result = resumed.fit(train, objective, test)
    assert result.resumed_from == 1 and [h.epoch for h in result.history] == [0, 1]
    for a, b in zip(full.model.state_dict().values(), resumed.model.state_dict().values()):
        torch.testing.assert_close(a, b)
    assert result.history[-1].val["loss"] == pytest.approx(full.validate(test, objective)["loss"], rel=1e-6)


def test_checkpoint_errors(tmp_path: Path, data) -> None:
    train, _ = data
    objective = SupervisedObjective(class_weights(training_histogram(train, 128)))
    _trainer(tmp_path).fit(train, objective)
    with pytest.raises(ValueError, match="another training config"):
        _trainer(tmp_path, TrainConfig(**{**SMALL.__dict__, "lr": 0.5})).fit(train, objective)
    path = tmp_path / CHECKPOINT
    path.write_bytes(path.read_bytes()[:100])
    with pytest.raises(ValueError, match="not a readable checkpoint"):
        load_checkpoint(path)
    # weights_only: a pickle that would run code is refused
    evil = tmp_path / "evil.pt"
    torch.save({"model": Path("/")}, evil)
    with pytest.raises(ValueError, match="not a readable checkpoint"):
        load_checkpoint(evil)


def test_validation_needs_a_supervised_objective(data) -> None:
    train, test = data

    class Other:
        def losses(self, model, batch):  # pragma: no cover - never reached
            raise AssertionError

    with pytest.raises(ValueError, match="SupervisedObjective"):
        _trainer().fit(train, Other(), test)


def test_evaluation_does_not_depend_on_the_global_rng(data) -> None:
    """PointNet++ starts FPS at a random point from torch's global RNG (as PyG); `evaluate` seeds
    that RNG itself and restores it, so a run's metrics are the same whether its model was trained
    in the process (which moved the RNG) or loaded, and the caller's RNG stream is untouched."""
    _, test = data
    torch.manual_seed(0)
    model = build_contact_model("pointnet2")
    cfg = EvalConfig(batch_size=4, refine=RefineConfig(iterations=3, restarts=1), obj_points=128)
    got = []
    for state in (1, 2):
        torch.manual_seed(state)
        got.append(evaluate(model, test, cfg, torch.device("cpu"), seed=0).metrics)
        after = torch.rand(3)
        torch.manual_seed(state)
        assert torch.equal(after, torch.rand(3))  # the caller's stream continues as if nothing ran
    assert got[0] == got[1]
    # the network does draw from the global RNG: two forwards differ without the seeding
    batch = make_batch([test[i] for i in range(2)], BatchConfig(128), torch.Generator().manual_seed(0))
    with torch.no_grad():
        torch.manual_seed(1)
        a = model.eval()(batch.pos, batch.feat)
        torch.manual_seed(2)
        assert not torch.equal(a, model(batch.pos, batch.feat))


def test_evaluation_keeps_every_sample(data) -> None:
    """The per-sample values behind each mean, in the set's order, with the samples' ids."""
    _, test = data
    torch.manual_seed(0)
    ev = evaluate(
        build_contact_model("pointnet"),
        test,
        EvalConfig(batch_size=3, refine=RefineConfig(iterations=2, restarts=1), obj_points=64),
        torch.device("cpu"),
    )
    assert ev.ids == [test[i].meta["id"] for i in range(len(test))]
    assert {"joint_mm", "before_joint_mm", "contact_f1"} <= set(ev.per_sample)
    for k, v in ev.per_sample.items():
        assert v.shape == (len(test),) and not np.isnan(v).any()
        assert ev.metrics[k] == np.mean(v)  # the mean is exactly the mean of the values kept


def test_an_interrupted_evaluation_resumes_to_the_uninterrupted_result(data, tmp_path, monkeypatch, caplog) -> None:
    """Killed in its third batch, an evaluation with a progress file keeps two batches there; the
    next call goes on from the third with the same draws and gives exactly the uninterrupted
    values. A progress file of another evaluation (another seed) is set aside, with a warning."""
    from s2contact.refine import evaluate as ev_module

    test = FirstSamples(data[0], 5)  # three batches of 2, 2 and 1
    cfg = EvalConfig(batch_size=2, refine=RefineConfig(iterations=2, restarts=2), obj_points=64)
    model, cpu = build_contact_model("pointnet"), torch.device("cpu")
    whole = evaluate(model, test, cfg, cpu, seed=3)
    real, calls = ev_module.predict_and_refine, []

    def dies_in_the_third_batch(*args, **kwargs):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(ev_module, "predict_and_refine", dies_in_the_third_batch)
    progress = tmp_path / "eval.partial"
    with pytest.raises(KeyboardInterrupt):
        evaluate(model, test, cfg, cpu, seed=3, resume=progress)
    assert json.loads(progress.read_text())["next"] == 4
    calls.clear()
    monkeypatch.setattr(ev_module, "predict_and_refine", lambda *a, **k: calls.append(1) or real(*a, **k))
    resumed = evaluate(model, test, cfg, cpu, seed=3, resume=progress)
    assert len(calls) == 1  # the third batch alone: the first two came from the file
    assert resumed.ids == whole.ids and resumed.metrics == whole.metrics and resumed.seconds > 0
    for k, v in whole.per_sample.items():
        np.testing.assert_array_equal(resumed.per_sample[k], v)
    with caplog.at_level("WARNING"):
        other = evaluate(model, test, cfg, cpu, seed=4, resume=progress)  # the file now holds seed 3's last batch
    assert "evaluating from the start (the kept progress cannot be used: it is of another evaluation)" in caplog.text
    assert other.metrics == evaluate(model, test, cfg, cpu, seed=4).metrics


def test_the_oracle_refines_towards_the_true_contact(data) -> None:
    """No network: the targets are the true contact at bin centres, and refinement from the
    perturbed inputs ends closer to the truth than it started (the ceiling any network can reach)."""
    from s2contact.refine.pipeline import oracle_targets

    _, test = data
    ev = evaluate(None, test, EvalConfig(batch_size=8, refine=RefineConfig(iterations=60, restarts=2), obj_points=256), torch.device("cpu"))
    assert ev.metrics["joint_unaligned_mm"] < ev.metrics["before_joint_unaligned_mm"]
    assert ev.metrics["contact_bin_accuracy"] == 1.0  # the quantised truth is in the truth's bins
    batch = make_batch([test[0]], BatchConfig(64), torch.Generator().manual_seed(0))
    hand, obj = oracle_targets(batch)
    torch.testing.assert_close(hand, (torch.floor(batch.hand_contact * 10).clamp(0, 9) + 0.5) / 10)
    unlabelled = batch.samples[0].replace(hand_contact=None, obj_contact=None)
    with pytest.raises(ValueError, match="the oracle refines towards the true contact, and sample .* has no contact labels"):
        oracle_targets(make_batch([unlabelled], BatchConfig(64), torch.Generator().manual_seed(0)))


def test_the_validation_median_ignores_one_exploding_sample(data) -> None:
    train, _ = data

    class Uniform(torch.nn.Module):  # uniform logits, except one confidently wrong sample in the first batch
        def __init__(self):
            super().__init__()
            self.calls, self.p = 0, torch.nn.Parameter(torch.zeros(()))

        def forward(self, pos, feat):
            logits = torch.zeros(*pos.shape[:2], 10) + 0 * self.p
            if self.calls == 0:
                logits[0, :, 5] = 50.0
            self.calls += 1
            return logits

    objective = SupervisedObjective(class_weights(training_histogram(train, 128)))
    val = Trainer(Uniform(), SMALL, CPU).validate(train, objective)
    assert len(train) >= 3
    assert val["loss_median"] == pytest.approx(2 * math.log(10), rel=1e-5)  # every other sample is uniform
    assert val["loss"] > 1.5 * val["loss_median"]  # the mean moves with the one sample


def test_validation_does_not_depend_on_the_global_rng(data) -> None:
    """PointNet++ draws its FPS start from torch's global RNG; `validate` seeds it per batch and
    restores it, so two validations of one model agree whatever ran before."""
    _, test = data
    torch.manual_seed(0)
    trainer = Trainer(build_contact_model("pointnet2"), SMALL, CPU)
    objective = SupervisedObjective(class_weights(training_histogram(test, 128)))
    got = []
    for state in (1, 2):
        torch.manual_seed(state)
        got.append(trainer.validate(test, objective))
        after = torch.rand(3)
        torch.manual_seed(state)
        assert torch.equal(after, torch.rand(3))
    assert got[0] == got[1]
