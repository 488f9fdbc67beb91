"""bench.studies.learnability: reference predictors of the contact labels from single points' inputs."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
import torch

from bench.studies import learnability
from s2contact.geometry.contact import class_weights


@pytest.mark.usefixtures("sweep_cache")  # the world in the session's cache, never the user's
def test_the_reference_predictors_on_the_smoke_world(tmp_path) -> None:
    assert (
        learnability.main(
            ["--set", "contactpose", "--profile", "smoke", "--train-samples", "6", "--test-samples", "2"]
            + ["--obj-points", "256", "--steps", "50", "--out", str(tmp_path)]
        )
        == 0
    )
    df = pd.read_csv(tmp_path / "learnability" / "contactpose-v2.csv")  # the default world's
    assert (df["world"] == "v2").all()
    assert list(df["predictor"]) == [*(f"mlp: {g}" for g in learnability.FEATURE_GROUPS), "hand vertex prior"]
    mlp = df[df["predictor"].str.startswith("mlp")]
    assert np.isfinite(mlp[["hand_nll_over_chance", "object_nll_over_chance"]].to_numpy()).all()
    # 50 steps fit the training points well below chance (a uniform prediction scores 1.0)
    assert (mlp["train_hand_nll_over_chance"] < 0.9).all() and (mlp["train_object_nll_over_chance"] < 0.9).all()
    assert (df["train_samples"] == 6).all() and (df["test_samples"] == 2).all()


def test_the_hand_vertex_prior_scores_a_constant_pattern_exactly() -> None:
    class Grasps:  # the same hand contact in every grasp: the prior predicts it nearly surely
        def __init__(self, contact):
            self.contact = contact

        def __len__(self):
            return 3

        def __getitem__(self, i):
            return type("S", (), {"hand_contact": self.contact})()

    contact = np.where(np.arange(778) < 100, 0.95, 0.05).astype(np.float32)
    w = class_weights(torch.ones(10))
    same = learnability.hand_vertex_prior(Grasps(contact), Grasps(contact), 3, w)["hand_nll_over_chance"]
    # counts 3.5 of 3 + 10 × 0.5: p = 3.5 / 8 on the right bin
    assert math.isclose(same, -math.log(3.5 / 8) / math.log(10), rel_tol=1e-5)
    other = learnability.hand_vertex_prior(Grasps(contact), Grasps(1 - contact), 3, w)["hand_nll_over_chance"]
    assert other > 1.0  # the wrong pattern is worse than chance
