"""The semi-supervised stage: EMA teacher, filters, consistency loss, pseudo labels, resume."""

from __future__ import annotations

from dataclasses import fields, replace
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

from backbones import build_contact_model
from s2contact.data import build_dataset
from s2contact.data.batch import hand_faces, make_batch
from s2contact.data.sample import HandParams, Sample
from s2contact.geometry.contact import class_weights
from s2contact.refine.diffcontact import IMAGE_REFINE
from s2contact.train.filters import FilterConfig, PoseCandidate, calibrated, chamfer_distance, judge, object_penetration, ssim_loss
from s2contact.train.pseudo import export_pseudo_labels, make_pseudo_labels
from s2contact.train.semi import (
    ConsistencyConfig,
    EMATeacher,
    SemiConfig,
    SemiSupervisedObjective,
    consistency_loss,
    random_transforms,
    transform_input,
)
from s2contact.train.trainer import SupervisedObjective, TrainConfig, Trainer, training_histogram

CPU = torch.device("cpu")
NO_FILTERS = FilterConfig(chamfer=False, penetration=False, ssim=False)
IDENTITY = ConsistencyConfig(flip_prob=0.0, rotation_deg=0.0, scale=0.0)
SEMI = SemiConfig(refine=replace(IMAGE_REFINE, iterations=3), obj_points=128, label_batch_size=4)
TRAIN = TrainConfig(epochs=2, batch_size=2, obj_points=128, max_steps_per_epoch=2)


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> dict:
    root = tmp_path_factory.mktemp("cache")
    return {
        "labelled": build_dataset("synth_perturbed_contactpose", "train", profile="smoke", root=root),
        "unlabelled": build_dataset("synth_ho3d", "train", profile="smoke", root=root, workers=1),
        "evaluation": build_dataset("synth_ho3d", "evaluation", profile="smoke", root=root, workers=1),
    }


@pytest.fixture(scope="module")
def supervised(data: dict) -> SupervisedObjective:
    return SupervisedObjective(class_weights(training_histogram(data["labelled"], TRAIN.obj_points)))


def _model(seed: int = 0) -> torch.nn.Module:
    torch.manual_seed(seed)
    return build_contact_model("gcn_contact", k=5, d=2)


# ---------------------------------------------------------------------------- EMA
def test_ema_update_is_exact() -> None:
    student = torch.nn.Sequential(torch.nn.Linear(2, 2), torch.nn.BatchNorm1d(2))
    teacher = EMATeacher(student, decay=0.75)
    with torch.no_grad():
        for p in student.parameters():
            p.fill_(1.0)
        student[1].running_mean.fill_(3.0)
        for p in teacher.model.parameters():
            p.fill_(-1.0)
    teacher.update(student)
    for p in teacher.model.parameters():
        assert torch.equal(p, torch.full_like(p, 0.75 * -1.0 + 0.25 * 1.0))  # -0.5, exact in binary
    assert torch.equal(teacher.model[1].running_mean, torch.full((2,), 3.0))  # buffers are copied
    assert not any(p.requires_grad for p in teacher.model.parameters()) and not teacher.model.training
    with pytest.raises(ValueError, match="decay"):
        EMATeacher(student, 1.5)


# ---------------------------------------------------------------------------- filters
def test_chamfer_distance_analytic() -> None:
    a = np.zeros((1, 3))
    assert chamfer_distance(a, np.array([[0.1, 0.0, 0.0]])) == pytest.approx(0.02)  # 0.1² both ways
    # one far point among two: mean over b of (0, 0.04) + mean over a of 0
    assert chamfer_distance(a, np.array([[0.0, 0.0, 0.0], [0.0, 0.2, 0.0]])) == pytest.approx(0.02)


def test_penetration_sums_depths_inside_the_hand() -> None:
    box = trimesh.creation.box(extents=(0.04, 0.04, 0.04))
    inside = np.array([[0.0, 0.0, 0.0], [0.015, 0.0, 0.0], [0.0, 0.05, 0.0]])  # depths 2 cm, 5 mm, outside
    assert object_penetration(inside, box.vertices, box.faces) == pytest.approx(0.025, abs=1e-9)


def _frame_candidate(data: dict, shift: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> PoseCandidate:
    s = data["evaluation"][0]
    d = np.asarray(shift, dtype=np.float32)
    return PoseCandidate(s, s.hand_verts + d, hand_faces("synthetic").numpy(), s.obj_verts + d)


def test_each_filter_accepts_and_rejects_on_the_right_side(data: dict) -> None:
    truth, moved = _frame_candidate(data), _frame_candidate(data, (0.04, 0.0, 0.0))
    # SSIM: the true pose matches the image, 4 cm to the side does not
    only = lambda **kw: replace(NO_FILTERS, **kw)  # noqa: E731
    t, m = judge(truth, only(ssim=True)), judge(moved, only(ssim=True))
    assert t.accepted and t.scores["ssim"] < 0.25 and not m.accepted and m.rejected_by == ("ssim",)
    assert ssim_loss(truth) == pytest.approx(t.scores["ssim"]) and ssim_loss(moved, crop=False) < m.scores["ssim"]
    # Chamfer: threshold on either side of the measured value (dm²)
    score = judge(truth, only(chamfer=True)).scores["chamfer"]
    assert judge(truth, only(chamfer=True, t_dist=score * 1.01)).accepted
    assert judge(truth, only(chamfer=True, t_dist=score * 0.99)).rejected_by == ("chamfer",)
    # penetration: the hand pushed 1.5 cm into the object's side sinks object vertices into it
    s = truth.sample
    towards = s.obj_verts.mean(0) - s.hand_verts.mean(0)
    sunk = PoseCandidate(s, s.hand_verts + 0.015 * towards / np.linalg.norm(towards), truth.hand_faces, s.obj_verts)
    deep = judge(sunk, only(penetration=True))
    assert deep.scores["penetration"] > judge(truth, only(penetration=True)).scores["penetration"]
    assert judge(sunk, only(penetration=True, t_pen=deep.scores["penetration"] + 1e-3)).accepted
    assert judge(sunk, only(penetration=True, t_pen=deep.scores["penetration"] - 1e-3)).rejected_by == ("penetration",)
    # every filter is scored even after a rejection; switched-off filters are not
    both = judge(moved, FilterConfig(t_dist=1e9))
    assert set(both.scores) == {"chamfer", "penetration", "ssim"} and "ssim" in both.rejected_by
    assert judge(moved, NO_FILTERS).scores == {} and judge(moved, NO_FILTERS).accepted


def test_calibrated_thresholds_keep_at_least_the_share() -> None:
    scores = {"chamfer": [0.1, 0.2, 0.3, 0.4], "penetration": [10.0, 20.0, 30.0, 40.0], "ssim": [0.3, 0.4, 0.5, 0.6]}
    cal = calibrated(FilterConfig(), scores, keep=0.5)
    # the paper's t_dist 0.7 keeps all four: unchanged; t_pen 6 and t_SSIM 0.25 keep none: raised to the median
    assert cal.t_dist == 0.7 and cal.t_pen == 20.0 and cal.t_ssim == 0.4
    assert calibrated(FilterConfig(), scores, keep=0.75).t_pen == 30.0 and calibrated(FilterConfig(), scores, keep=1.0).t_ssim == 0.6
    for f, t in (("penetration", cal.t_pen), ("ssim", cal.t_ssim)):
        assert np.mean(np.asarray(scores[f]) <= t) >= 0.5
    # a switched-off filter keeps its threshold and needs no scores; an enabled one without scores is an error
    off = calibrated(FilterConfig(ssim=False), {k: v for k, v in scores.items() if k != "ssim"})
    assert off.t_ssim == 0.25 and off.t_pen == 20.0
    with pytest.raises(ValueError, match="'ssim'.*t_ssim"):
        calibrated(FilterConfig(), {k: v for k, v in scores.items() if k != "ssim"})
    with pytest.raises(ValueError, match="keep must lie"):
        calibrated(FilterConfig(), scores, keep=0.0)


# ---------------------------------------------------------------------------- consistency
def test_transforms_follow_the_config() -> None:
    g = torch.Generator().manual_seed(0)
    maps, scale = random_transforms(64, ConsistencyConfig(flip_prob=1.0, rotation_deg=180.0, scale=0.2), g)
    dets = torch.linalg.det(maps)
    assert torch.allclose(dets, -torch.ones(64), atol=1e-5)  # always one flip: a reflection
    assert torch.allclose(maps @ maps.transpose(1, 2), torch.eye(3).expand(64, 3, 3), atol=1e-5)
    assert bool(((scale >= 0.8) & (scale <= 1.2)).all()) and float(scale.std()) > 0.05
    maps, scale = random_transforms(8, IDENTITY, g)
    assert torch.allclose(maps, torch.eye(3).expand(8, 3, 3)) and torch.equal(scale, torch.ones(8))
    pos, feat = torch.randn(2, 10, 3), torch.randn(2, 10, 25)
    s = torch.tensor([0.5, 2.0])
    p2, f2 = transform_input(pos, feat, torch.eye(3).expand(2, 3, 3), s)
    assert torch.allclose(torch.cdist(p2, p2), torch.cdist(pos, pos) * s[:, None, None], atol=1e-5)
    assert torch.equal(f2[..., 0], feat[..., 0]) and torch.allclose(f2[..., 1:], feat[..., 1:] * s[:, None, None])


class _FlagOnly(torch.nn.Module):
    """Logits from the hand/object flag alone: invariant to any transformation of the input."""

    def __init__(self) -> None:
        super().__init__()
        self.head = torch.nn.Linear(1, 10)

    def forward(self, pos: torch.Tensor, feat: torch.Tensor) -> torch.Tensor:
        return self.head(feat[..., :1])


def test_consistency_loss_is_zero_for_equivariant_predictors_and_identical_inputs() -> None:
    g = torch.Generator().manual_seed(1)
    pos, feat = torch.randn(2, 50, 3, generator=g), torch.randn(2, 50, 25, generator=g)
    feat[..., 0] = (torch.arange(50) < 20).float()
    maps, scale = random_transforms(2, ConsistencyConfig(), g)
    flag = _FlagOnly()
    assert consistency_loss(flag(*transform_input(pos, feat, maps, scale)), flag(pos, feat)).item() == 0.0
    net = _model().eval()
    same = transform_input(pos, feat, *random_transforms(2, IDENTITY, g))
    assert consistency_loss(net(*same), net(pos, feat)).item() == pytest.approx(0.0, abs=1e-6)
    assert consistency_loss(net(*transform_input(pos, feat, maps, scale)), net(pos, feat)).item() > 1e-3  # the loss can fail


# ---------------------------------------------------------------------------- pseudo labels
def test_pseudo_labels_export_and_load_back_identically(data: dict, tmp_path: Path) -> None:
    labels = make_pseudo_labels(_model().eval(), data["unlabelled"], SEMI.refine, NO_FILTERS, SEMI.batch_config(), 4, CPU, seed=0, epoch=0)
    assert len(labels.labels) == len(data["unlabelled"]) and labels.stats()["acceptance_rate"] == 1.0
    for p in labels.labels:
        assert p.obj_contact.shape == (len(p.source.obj_verts),) and set(np.unique(p.hand_contact)) <= {(c + 0.5) / 10 for c in range(10)}
    root = export_pseudo_labels(labels, tmp_path / "pl", {"dataset": "synth_ho3d", "split": "train"})
    back = build_dataset("pseudo_labels", "train", root=root)
    assert len(back) == len(labels.labels)
    for i, p in enumerate(labels.labels):
        want, got = p.to_sample(), back[i]
        for name in (f.name for f in fields(Sample)):
            a, b = getattr(want, name), getattr(got, name)
            if isinstance(a, np.ndarray):
                np.testing.assert_array_equal(a, b, err_msg=name)
            elif isinstance(a, HandParams):
                assert all(np.array_equal(getattr(a, k), getattr(b, k)) for k in ("global_orient", "pose", "betas", "transl")), name
                assert (a.model, a.ncomps, a.flat_hand_mean) == (b.model, b.ncomps, b.flat_hand_mean)
            else:
                assert a == b, name
        np.testing.assert_allclose(got.input_obj_verts, p.source.input_obj_verts, atol=1e-5)  # the input is the estimate
    with pytest.raises(FileNotFoundError, match="not a pseudo-label folder"):
        build_dataset("pseudo_labels", "train", root=tmp_path)
    (root / "hand_contact.npy").unlink()
    with pytest.raises(FileNotFoundError, match="hand_contact.npy"):
        build_dataset("pseudo_labels", "train", root=root)


def test_pseudo_label_quality_of_accepted_and_rejected(data: dict) -> None:
    """The world knows the truth of its unlabelled frames: each pass records the quality of the labels
    each filter passes and rejects, and the accepted and rejected means make up the overall mean."""
    ds = data["unlabelled"]
    filters = FilterConfig(t_dist=0.5, t_pen=0.5, t_ssim=0.5)
    labels = make_pseudo_labels(_model().eval(), ds, SEMI.refine, filters, SEMI.batch_config(), 4, CPU, seed=0, epoch=0)
    s = ds[0]
    assert s.hand_contact is None and ds.hidden_contact(0)[0].shape == (778,)  # hidden from training, known to the judge
    q = labels.labels[0].quality
    assert set(q) == {"hand_mm", "contact_f1"} and q["hand_mm"] > 0 and 0 <= q["contact_f1"] <= 1
    stats = labels.stats()
    groups = {"accepted": labels.accepted, "rejected": [p for p in labels.labels if not p.verdict.accepted]}
    for key in ("hand_mm", "contact_f1"):
        overall = np.mean([p.quality[key] for p in labels.labels])
        parts = [(len(g), stats[f"{name}_{key}"]) for name, g in groups.items() if g]
        assert sum(n * v for n, v in parts) / len(labels.labels) == pytest.approx(overall)
        for f in ("chamfer", "penetration", "ssim"):
            passed = [p.quality[key] for p in labels.labels if f not in p.verdict.rejected_by]
            if passed:
                assert stats[f"{f}_passed_{key}"] == pytest.approx(np.mean(passed))


def test_all_filters_off_is_plain_self_training(data: dict, supervised: SupervisedObjective) -> None:
    semi = replace(SEMI, filters=NO_FILTERS, consistency_weight=0.0, consistency=IDENTITY)
    model = _model().eval()  # no dropout: the two computations see the same network
    objectives = [SemiSupervisedObjective(supervised, EMATeacher(model, 0.5), data["unlabelled"], semi, TRAIN, CPU) for _ in range(2)]
    stats = [o.start_epoch(model, 0) for o in objectives]
    assert stats[0]["pseudo_accepted"] == stats[0]["pseudo_candidates"] == len(data["unlabelled"])
    labelled = make_batch([data["labelled"][0], data["labelled"][1]], TRAIN.batch_config(True), torch.Generator().manual_seed(0))
    terms = objectives[0].losses(model, labelled)
    pseudo_batch, accepted = objectives[1].unlabelled_batch()  # the same draw
    assert bool(accepted.all())
    plain = supervised.losses(model, labelled) | {f"unsup_{k}": v for k, v in supervised.losses(model, pseudo_batch).items()}
    for k, v in plain.items():
        assert terms[k].item() == pytest.approx(v.item(), rel=1e-5), k
    assert terms["consistency"].item() == 0.0


# ---------------------------------------------------------------------------- resume
class _Killed(RuntimeError):
    pass


class _DiesAtEpoch(SemiSupervisedObjective):
    die_at = 1

    def start_epoch(self, model: torch.nn.Module, epoch: int) -> dict[str, float]:
        if epoch == self.die_at:
            raise _Killed
        return super().start_epoch(model, epoch)


def _semi_run(data: dict, supervised: SupervisedObjective, folder: Path, objective_cls: type = SemiSupervisedObjective):
    model = _model()
    objective = objective_cls(supervised, EMATeacher(model, 0.9), data["unlabelled"], SEMI, TRAIN, CPU, seed=3, export_dir=folder / "pl")
    result = Trainer(model, TRAIN, CPU, seed=3, checkpoint_dir=folder).fit(data["labelled"], objective)
    return model, objective, result


def test_semi_stage_resumes_after_a_kill(data: dict, supervised: SupervisedObjective, tmp_path: Path) -> None:
    whole, whole_obj, whole_res = _semi_run(data, supervised, tmp_path / "whole")
    with pytest.raises(_Killed):
        _semi_run(data, supervised, tmp_path / "killed", _DiesAtEpoch)
    resumed, resumed_obj, resumed_res = _semi_run(data, supervised, tmp_path / "killed")
    assert resumed_res.resumed_from == 1 and len(resumed_res.history) == 2
    for a, b in zip(whole.state_dict().values(), resumed.state_dict().values()):
        assert torch.equal(a, b)
    for a, b in zip(whole_obj.teacher.model.state_dict().values(), resumed_obj.teacher.model.state_dict().values()):
        assert torch.equal(a, b)
    assert [h.stage["pseudo_accepted"] for h in whole_res.history] == [h.stage["pseudo_accepted"] for h in resumed_res.history]
    assert {"unsup_hand_nll", "unsup_obj_nll", "consistency"} <= set(whole_res.history[0].train)
    assert (tmp_path / "whole" / "pl" / "index.json").is_file()


def test_filter_stats_separate_true_from_estimated_poses(data: dict) -> None:
    from bench.core.experiments import SWEEP_PROFILES
    from bench.studies.filter_stats import EVERY, EVERY_CALIBRATED, REFINED, filter_stats

    semi = SWEEP_PROFILES["smoke"].semi
    df = filter_stats("synth_ho3d", "evaluation", "smoke", root=data["evaluation"].folder.parent, semi=semi).set_index(["filter", "pose"])
    assert len(df) == 16 and (df["frames"] == len(data["evaluation"])).all() and df["kept_pct"].between(0, 100).all()
    every = df.xs(EVERY, level="filter")["kept_pct"]  # all thresholds at once: no more than the strictest keeps
    singles = df.drop(index=[EVERY, EVERY_CALIBRATED, "ssim full frame"], level="filter")["kept_pct"].groupby(level="pose").min()
    assert len(every) == 3 and (every <= singles.loc[every.index]).all()
    # refined poses: each filter's kept and rejected labels' hand error, where it keeps some and rejects some
    refined = df.xs(REFINED, level="pose")
    for name, row in refined.iterrows():
        share = row["kept_pct"]
        assert np.isnan(row["kept_hand_mm"]) == (share == 0) and np.isnan(row["rejected_hand_mm"]) == (share == 100), name
    assert df.xs("ground truth", level="pose")["kept_hand_mm"].isna().all()  # judged on refined poses only
    assert df.loc[("ssim", "ground truth"), "p50"] < 0.25 < df.loc[("ssim", "initial estimate"), "p50"]
    assert df.loc[("ssim full frame", "initial estimate"), "p50"] < df.loc[("ssim", "initial estimate"), "p50"]


def test_filter_stats_with_a_teacher_report_label_quality_and_calibrate(data: dict) -> None:
    from bench.core.experiments import SWEEP_PROFILES
    from bench.studies.filter_stats import EVERY, EVERY_CALIBRATED, TEACHER, filter_stats

    semi = SWEEP_PROFILES["smoke"].semi
    root = data["evaluation"].folder.parent
    df = filter_stats("synth_ho3d", "train", "smoke", root=root, semi=semi, teacher=_model(), keep=0.5).set_index(["filter", "pose"])
    refined = df.xs(TEACHER, level="pose")
    assert len(refined) == 6 and (refined["frames"] == len(data["unlabelled"])).all()
    assert refined["rejected_contact_f1"].notna().any() or refined["kept_contact_f1"].notna().all()
    for name in ("chamfer", "penetration", "ssim"):
        row = refined.loc[name]
        raised = row["calibrated"] != row["threshold"]
        assert raised == (row["kept_pct"] < 50.0) and (
            not raised or row["calibrated"] > row["threshold"]
        )  # raised exactly where it kept under half
        assert row["calibrated"] == row["threshold"] or row["p10"] <= row["calibrated"] <= row["p90"]
    assert np.isnan(refined.loc["ssim full frame", "calibrated"])
    # together: calibration only raises thresholds, so the calibrated filters keep at least as many
    assert refined.loc[EVERY, "kept_pct"] <= refined.loc[EVERY_CALIBRATED, "kept_pct"]
    assert df.xs(EVERY_CALIBRATED, level="filter").index.tolist() == [TEACHER]


def test_filter_stats_command_refuses_bad_teachers_and_shares(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from bench.studies import filter_stats

    with pytest.raises(SystemExit):
        filter_stats.main(["--teacher", "ho3d/nope-s0-0000000000", "--store", str(tmp_path), "--out", str(tmp_path)])
    assert "--teacher: ho3d/nope-s0-0000000000: no such run recorded" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        filter_stats.main(["--keep", "1.5", "--out", str(tmp_path)])
    assert "--keep must lie in (0, 1]" in capsys.readouterr().err
    for row, said in (
        ("GCN-Contact w/o semi", "is not EXPERIMENT:ROW"),
        ("ho3d:Baseline", "ho3d has no trained row 'Baseline'; its trained rows: ContactOpt, GCN-Contact w/o semi"),
        ("ho3d:S2Contact", "'S2Contact' is semi-supervised: the teacher of its stage is its pre-trained row"),
        ("ho3d:GCN-Contact w/o semi", "checkpoint.pt does not exist: train it first (python -m bench.train_row ho3d"),
    ):
        with pytest.raises(SystemExit):
            filter_stats.main(["--teacher-row", row, "--profile", "smoke", "--store", str(tmp_path), "--out", str(tmp_path)])
        assert said in capsys.readouterr().err, row
