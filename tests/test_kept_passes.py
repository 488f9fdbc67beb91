"""Labelling passes kept on disk (`s2contact.train.kept_passes`): a pass is computed once for every
semi-supervised stage on the same teacher, frames and settings, and judged by each stage's filters."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from backbones import build_contact_model
from s2contact.data import build_dataset
from s2contact.refine.diffcontact import IMAGE_REFINE
from s2contact.train import pseudo
from s2contact.train.filters import FilterConfig
from s2contact.train.kept_passes import PassStore, read_pass
from s2contact.train.pseudo import PassSettings, make_pseudo_labels, pass_key
from s2contact.train.semi import EMATeacher, SemiConfig, SemiSupervisedObjective
from s2contact.train.trainer import SupervisedObjective, TrainConfig
from s2contact.util.safe_pickle import LoaderError, MissingFile

CPU = torch.device("cpu")
SEMI = SemiConfig(refine=replace(IMAGE_REFINE, iterations=3), obj_points=128, label_batch_size=4)
STRICT = FilterConfig(t_dist=0.5, t_pen=0.05, t_ssim=0.3)
LOOSE = FilterConfig(ssim=False, t_pen=1e9)


@pytest.fixture(scope="module")
def frames(tmp_path_factory: pytest.TempPathFactory):
    return build_dataset("synth_ho3d", "train", profile="smoke", root=tmp_path_factory.mktemp("cache"), workers=1)


def _teacher(seed: int = 0) -> torch.nn.Module:
    torch.manual_seed(seed)
    return build_contact_model("gcn_contact", k=5, d=2).eval()


def _labels(teacher, frames, filters, kept=None):
    return make_pseudo_labels(teacher, frames, SEMI.refine, filters, SEMI.batch_config(), 4, CPU, 0, 0, kept)


def _refining_forbidden(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*args, **kwargs):
        raise AssertionError("the kept pass was refined again")

    monkeypatch.setattr(pseudo, "predict_and_refine", refuse)


def test_a_kept_pass_reads_back_as_computed_and_is_judged_by_other_filters(frames, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    teacher, store = _teacher(), PassStore(tmp_path / "passes")
    fresh = {cfg: _labels(teacher, frames, cfg) for cfg in (STRICT, LOOSE)}  # computed without a store
    first = _labels(teacher, frames, STRICT, store)
    assert not first.reused and len(list((tmp_path / "passes").glob("*.npz"))) == 1
    _refining_forbidden(monkeypatch)
    for cfg in (STRICT, LOOSE):
        back = _labels(teacher, frames, cfg, store)
        assert back.reused and back.filters == cfg
        assert back.stats() == fresh[cfg].stats()  # the acceptance and the quality of kept and rejected labels
        for got, want in zip(back.labels, fresh[cfg].labels, strict=True):
            assert got.verdict == want.verdict and got.scores == want.scores and got.quality == want.quality
            for name in ("hand_contact", "obj_contact", "hand_verts", "hand_joints", "obj_pose", "obj_verts"):
                np.testing.assert_array_equal(getattr(got, name), getattr(want, name), err_msg=name)
            for name in ("global_orient", "pose", "betas", "transl"):
                np.testing.assert_array_equal(getattr(got.hand_params, name), getattr(want.hand_params, name), err_msg=name)
            assert got.source.meta == want.source.meta
    verdicts = {cfg: [p.verdict.accepted for p in fresh[cfg].labels] for cfg in (STRICT, LOOSE)}
    assert verdicts[STRICT] != verdicts[LOOSE]  # the two stages see one pass with different verdicts


def test_another_teacher_seed_or_refinement_is_another_pass(frames) -> None:
    a, b = _teacher(0), _teacher(1)
    key = pass_key(a, frames, PassSettings(SEMI.refine, STRICT, SEMI.batch_config(), 4, CPU, 0, 0))
    # thresholds are not in it
    assert key == pass_key(_teacher(0), frames, PassSettings(SEMI.refine, LOOSE, SEMI.batch_config(), 4, CPU, 0, 0))
    others = [
        pass_key(b, frames, PassSettings(SEMI.refine, STRICT, SEMI.batch_config(), 4, CPU, 0, 0)),
        pass_key(a, frames, PassSettings(replace(SEMI.refine, iterations=4), STRICT, SEMI.batch_config(), 4, CPU, 0, 0)),
        pass_key(a, frames, PassSettings(SEMI.refine, replace(STRICT, ssim_crop=False), SEMI.batch_config(), 4, CPU, 0, 0)),
        pass_key(a, frames, PassSettings(SEMI.refine, STRICT, SEMI.batch_config(), 4, CPU, 1, 0)),
        pass_key(a, frames, PassSettings(SEMI.refine, STRICT, SEMI.batch_config(), 4, CPU, 0, 1)),
        pass_key(a, frames, PassSettings(SEMI.refine, STRICT, SEMI.batch_config(), 8, CPU, 0, 0)),
    ]
    assert all(k != key for k in others)
    with torch.no_grad():
        next(a.parameters()).view(-1)[0] += 1e-6  # one weight moved: an EMA step later
    assert pass_key(a, frames, PassSettings(SEMI.refine, STRICT, SEMI.batch_config(), 4, CPU, 0, 0)) != key


def test_a_damaged_or_foreign_pass_file_is_named(frames, tmp_path: Path) -> None:
    teacher, store = _teacher(), PassStore(tmp_path)
    _labels(teacher, frames, STRICT, store)
    (path,) = tmp_path.glob("*.npz")
    key = pass_key(teacher, frames, PassSettings(SEMI.refine, STRICT, SEMI.batch_config(), 4, CPU, 0, 0))
    with pytest.raises(LoaderError, match="its key differs"):
        read_pass(path, key | {"seed": 5}, frames)

    class LostFrame:  # the frames' own copy lost a file: its error, not the pass's
        def __len__(self) -> int:
            return len(frames)

        def __getitem__(self, i: int) -> object:
            raise MissingFile("/data/HO3D_v2/train/MC1/rgb/0003.jpg: no such file (HO-3D colour image)")

    with pytest.raises(MissingFile, match=r"0003\.jpg: no such file"):
        read_pass(path, key, LostFrame())
    raw = path.read_bytes()
    with np.load(path) as z:
        arrays = dict(z)
    np.savez(path, **{**arrays, "hand_verts": arrays["hand_verts"][:-1]})
    with pytest.raises(LoaderError, match=f"corrupt labelling pass {path}: field\\(s\\) hand_verts do not hold one entry per label"):
        read_pass(path, key, frames)
    np.savez(path, **{k: v for k, v in arrays.items() if k != "scores"})
    with pytest.raises(LoaderError, match=r"field\(s\) scores missing; delete it to label again"):
        read_pass(path, key, frames)
    path.write_bytes(raw[:100])
    with pytest.raises(LoaderError, match=f"corrupt labelling pass {path}: not a readable .npz.*delete it"):
        _labels(teacher, frames, STRICT, store)


def test_semi_stages_on_one_model_label_once_and_record_it(frames, tmp_path: Path) -> None:
    """Two stages that differ in their filters (Table 5's rows) on the same pre-trained model: the
    second reads the first one's pass, and each epoch's record says which."""
    teacher = _teacher()
    supervised = SupervisedObjective(torch.ones(10))
    train = TrainConfig(epochs=1, batch_size=2, obj_points=128, max_steps_per_epoch=1)
    store = PassStore(tmp_path)
    stats = [
        SemiSupervisedObjective(
            supervised, EMATeacher(teacher, 0.99), frames, replace(SEMI, filters=cfg), train, CPU, kept=store
        ).start_epoch(teacher, 0)
        for cfg in (STRICT, LOOSE)
    ]
    assert [s["labels_reused"] for s in stats] == [0.0, 1.0]
    assert stats[0]["pseudo_candidates"] == stats[1]["pseudo_candidates"] == len(frames)
    assert stats[0]["pseudo_accepted"] <= stats[1]["pseudo_accepted"]
