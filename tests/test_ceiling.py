"""bench.studies.ceiling: mixed true / perturbed inputs, the oracle from the truth, and the command's table."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from _helpers import refusal

from bench.studies import ceiling
from s2contact.data import FirstSamples, build_dataset

pytestmark = pytest.mark.usefixtures("sweep_cache")


def test_inputs_take_exactly_the_named_fields_from_the_truth() -> None:
    ds = FirstSamples(build_dataset("synth_perturbed_contactpose", "test", profile="smoke"), 2)
    s = ds[0]
    truth = ceiling.PartlyTrue(ds, ceiling.INPUTS["truth"])[0]
    np.testing.assert_allclose(truth.init_hand_joints, s.hand_joints, atol=1e-5)  # the true hand rebuilt from its parameters
    pose_only = ceiling.PartlyTrue(ds, ceiling.INPUTS["only pose noise"])[0]
    np.testing.assert_array_equal(pose_only.init_hand_params.pose, s.init_hand_params.pose)
    np.testing.assert_array_equal(pose_only.init_hand_params.transl, s.hand_params.transl)
    ten = ceiling.PartlyTrue(ds, ceiling.INPUTS["pose noise on 10 components"])[0].init_hand_params.pose
    np.testing.assert_array_equal(ten[:10], s.init_hand_params.pose[:10])
    np.testing.assert_array_equal(ten[10:], s.hand_params.pose[10:])


def test_the_command_writes_the_oracle_table(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    small = {k: replace(v, iterations=min(v.iterations, 5), restarts=min(v.restarts, 2)) for k, v in ceiling.SETTINGS.items()}
    monkeypatch.setattr(ceiling, "SETTINGS", small)
    argv = ["--profile", "smoke", "--samples", "2", "--inputs", "truth,as is", "--settings", "start,paper", "--out", str(tmp_path), "-q"]
    assert ceiling.main(argv) == 0
    df = pd.read_csv(tmp_path / "ceiling" / "perturbed-v2-2048pts.csv").set_index(["input", "setting"])  # the default world's
    assert len(df) == 4 and (df["samples"] == 2).all()
    assert (df["joint_unaligned_mm_se"] >= 0).all() and (df.loc[("truth", "start"), "joint_mm_se"] < 1e-3)  # the truth stays: no spread
    assert df.loc[("truth", "start"), "joint_unaligned_mm"] == pytest.approx(0.0, abs=1e-3)  # no iterations: the truth stays
    assert df.loc[("as is", "start"), "joint_unaligned_mm"] == pytest.approx(df.loc[("as is", "start"), "before_joint_unaligned_mm"])
    assert df.loc[("as is", "paper"), "joint_unaligned_mm"] < df.loc[("as is", "paper"), "before_joint_unaligned_mm"]
    assert "--inputs: unknown 'nope'; known: as is, truth" in refusal(ceiling.main, ["--inputs", "nope", "--out", str(tmp_path)])


def test_the_fine_preset_keeps_the_truth_closer_than_the_perturbed_setting(sweep_cache) -> None:
    """Refined from the truth towards its own contact (the oracle on the ContactPose-like smoke test
    grasps, full iteration counts), ContactOpt's `fine` preset ends within 15 mm of the truth and
    nearer it than the Perturbed setting with its first restart at the truth (measured on the quick
    world: 8.3 and 15.4 mm, docs/world.md)."""
    from s2contact.data import build_dataset

    ds = build_dataset("synth_contactpose", "test", profile="smoke")
    df = ceiling.oracle_errors(ds, ["as is"], ["fine", "unperturbed first restart"], torch.device("cpu"), obj_points=512)
    end = df.set_index("setting")["joint_unaligned_mm"]
    assert 0 < end["fine"] < min(15.0, end["unperturbed first restart"])
