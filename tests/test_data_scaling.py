"""bench.studies.data_scaling: the participant split, nested subsets, the size rules, a smoke study
end to end, its read-back and its refusals; the `SampleSubset` wrapper it selects with."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

from bench.studies import convergence, data_scaling
from s2contact.data import FirstSamples, SampleDataset, build_dataset
from s2contact.data.registry import SampleSubset
from s2contact.train.trainer import SupervisedObjective, TrainConfig

pytestmark = pytest.mark.usefixtures("sweep_cache")

SET = "synth_perturbed_contactpose"


@pytest.fixture(scope="module")
def smoke_train():
    return build_dataset(SET, "train", profile="smoke")


def participants(ds, subset: SampleSubset) -> set[int]:
    grasps = np.asarray(ds.data["grasp"])[subset.indices]
    return {ds.folder.index["grasps"][int(g)]["participant"] for g in grasps}


def weights(ds: SampleDataset) -> torch.Tensor:
    return SupervisedObjective.for_training_set(ds, TrainConfig(obj_points=256)).weights


def test_sample_subset_keeps_order_and_repeats_and_refuses_bad_indices(smoke_train) -> None:
    sub = SampleSubset(smoke_train, [3, 1, 3])
    assert len(sub) == 3 and [s.meta["id"] for s in sub] == [smoke_train[i].meta["id"] for i in (3, 1, 3)]
    assert (sub.name, sub.split) == (smoke_train.name, smoke_train.split)
    with pytest.raises(IndexError, match="out of range"):
        SampleSubset(smoke_train, [len(smoke_train)])
    assert len(FirstSamples(smoke_train, 5)) == 5 and len(FirstSamples(smoke_train, 10**6)) == len(smoke_train)


def test_validation_participants_are_held_out_of_every_subset_and_of_the_test_split(smoke_train) -> None:
    folder = smoke_train.folder
    split = data_scaling.participant_split(folder, 1)
    meta = folder.index["grasps"]
    test_participants = {meta[g]["participant"] for g in folder.split("test")}
    assert set(split.pool) | set(split.val) == set(folder.split("train")) and not set(split.pool) & set(split.val)
    assert {meta[g]["participant"] for g in split.val} == set(split.participants)
    assert not set(split.participants) & test_participants  # the smoke world's last training participant has test grasps
    val = data_scaling.grasp_samples(smoke_train, split.val)
    assert participants(smoke_train, val) == set(split.participants)
    per_grasp = len(smoke_train) // len(folder.split("train"))
    subsets = [data_scaling.grasp_samples(smoke_train, split.pool[:n]) for n in range(1, len(split.pool) + 1)]
    for n, sub in enumerate(subsets, 1):
        assert len(sub) == n * per_grasp and set(np.asarray(smoke_train.data["grasp"])[sub.indices]) == set(split.pool[:n])
        assert not participants(smoke_train, sub) & set(split.participants)
    for small, large in zip(subsets, subsets[1:]):
        assert set(small.indices) < set(large.indices)
    pool = data_scaling.grasp_samples(smoke_train, split.pool)
    first = data_scaling.grasp_samples(smoke_train, split.pool, per_grasp=1)
    assert list(np.asarray(smoke_train.data["grasp"])[first.indices]) == list(split.pool) and set(first.indices) < set(pool.indices)
    assert torch.allclose(weights(first), weights(pool), rtol=1e-6)  # a grasp's perturbations share its labels
    with pytest.raises(ValueError, match="--val-participants 2: the training split has 1 participants with no test grasp"):
        data_scaling.participant_split(folder, 2)


class Numbers(SampleDataset):
    """A stand-in set of plain numbers: what `in_chunks` repeats."""

    name, split = "fake", "train"

    def __init__(self, items: list[int]):
        self.items = items

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, index: int) -> int:
        return self.items[index]


def test_sizes_plateaus_and_chunks() -> None:
    assert data_scaling.grasp_sizes("40,all,10,10", 50) == [10, 40, 50]
    with pytest.raises(ValueError, match="--grasps 10,60: 60 is outside 1..50"):
        data_scaling.grasp_sizes("10,60", 50)
    with pytest.raises(ValueError, match="not a whole number"):
        data_scaling.grasp_sizes("ten", 50)
    assert data_scaling.data_plateau([100, 200, 400, 800], [0.95, 0.93, 0.915, 0.91], 0.02) == 200
    assert data_scaling.data_plateau([100, 200], [0.99, 0.90], 0.02) == 200  # still improving: the largest
    cfg = TrainConfig(batch_size=4, max_steps_per_epoch=5)
    chunk = convergence.in_chunks(Numbers(list(range(7))), cfg)
    assert len(chunk) == 21 and sorted(chunk.indices) == sorted(list(range(7)) * 3)  # whole passes, >= 5 batches of 4
    large = Numbers(list(range(20)))
    assert convergence.in_chunks(large, cfg) is large


ARGV = ["--profile", "smoke", "--data-profile", "smoke", "--val-participants", "1", "--backbones", "pointnet", "--seeds", "2"]
ARGV += ["--steps", "4", "--every", "2", "--probe-samples", "2", "-q"]


def test_a_smoke_study_writes_one_row_per_probe_and_reads_finished_runs_back(tmp_path: Path, monkeypatch, capsys) -> None:
    argv = [*ARGV, "--grasps", "1,all", "--out", str(tmp_path)]
    assert data_scaling.main(argv) == 0
    root = tmp_path / "data_scaling" / "smoke-smoke-v2"
    df = pd.read_csv(root / "data_scaling.csv")
    keys = ["backbone", "train_grasps", "seed", "step"]
    assert len(df) == 1 * 2 * 2 * 2 and not df.duplicated(keys).any()
    assert sorted(df["train_grasps"].unique()) == [1, 2] and set(df["step"]) == {2, 4} and set(df["seed"]) == {0, 1}
    for folder in root.glob("pointnet-*"):  # a pass of 1 grasp (2 samples) is 1 batch of 4: repeated to make 2-step chunks
        state = torch.load(folder / "checkpoint.pt", weights_only=True)["optimizer"]["state"]
        assert {int(s["step"]) for s in state.values()} == {4}
    assert df["val_nll_share_of_chance"].between(0.1, 3).all() and df["val_contact_f1"].between(0, 1).all()
    assert (df["refined_joint_unaligned_mm"] > 0).all() and df["before_joint_unaligned_mm"].nunique() == 1  # one probe set
    assert (root / "figures" / "data_scaling.png").is_file() and (root / "figures" / "data_scaling.pdf").is_file()
    out = capsys.readouterr().out
    assert "pointnet N=2: NLL/chance" in out and "pointnet: more data stops paying at N=" in out

    class Untrainable:
        def __init__(self, *a, **kw):
            raise AssertionError("a finished run was retrained")

    monkeypatch.setattr(convergence, "Trainer", Untrainable)
    assert data_scaling.main(argv) == 0
    pd.testing.assert_frame_equal(pd.read_csv(root / "data_scaling.csv"), df)


def test_a_study_of_one_more_size_keeps_the_earlier_runs_of_the_same_settings_only(tmp_path: Path, capsys) -> None:
    """A second study adds its size to the CSV beside the first's finished run; a study with other
    settings (fewer steps) hashes to other folders and writes its own rows alone."""
    one = [*ARGV, "--seeds", "1", "--out", str(tmp_path)]
    root = tmp_path / "data_scaling" / "smoke-smoke-v2"
    assert data_scaling.main([*one, "--grasps", "1"]) == 0
    assert "kept" not in capsys.readouterr().out
    assert data_scaling.main([*one, "--grasps", "all"]) == 0
    df = pd.read_csv(root / "data_scaling.csv")
    assert sorted(set(zip(df["train_grasps"], df["step"]))) == [(1, 2), (1, 4), (2, 2), (2, 4)]
    assert set(df["seed"]) == {0}
    out = capsys.readouterr().out
    assert "kept 1 finished runs of earlier studies with these settings: pointnet-train_grasps1-s0-" in out
    assert "pointnet N=1: NLL/chance" in out and "pointnet N=2: NLL/chance" in out
    assert data_scaling.main([*one, "--grasps", "all", "--steps", "2"]) == 0
    df = pd.read_csv(root / "data_scaling.csv")
    assert set(df["train_grasps"]) == {2} and set(df["step"]) == {2}
    assert "kept" not in capsys.readouterr().out
    assert len(list(root.glob("pointnet-train_grasps2-s0-*"))) == 2  # the 4-step run stays on disk


def test_a_size_beyond_the_pool_is_refused_in_one_line(tmp_path: Path, capsys) -> None:
    with pytest.raises(SystemExit) as exit_:
        data_scaling.main([*ARGV, "--grasps", "1,3", "--out", str(tmp_path)])
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.endswith("error: --grasps 1,3: 3 is outside 1..2, the training grasps outside the validation participants")
    assert not (tmp_path / "data_scaling").exists()
