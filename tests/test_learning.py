"""Regression test that training learns: a few hundred steps take the validation NLL clearly below chance.

The smoke world (6 training grasps) is too small to generalise from: the networks memorise its
grasps and stay near chance on the held-out participant. This test generates its own small
ContactPose-like world (10 participants × 2 objects × 2 intents: 32 training grasps of 8
participants, 8 test grasps of 2 unseen ones; generated in 27 s here beside other jobs) and trains a narrow PointNet
on the unperturbed grasps, where contact is predictable from the input geometry. Measured here
(AVX-512 Xeon, 2 cores, commit de6a056): validation NLL 1.00 × chance untrained, 0.937 after 100
steps, 0.858 after 200 (contact F1 0.15), the 200 steps in about 40 s. A label/point
misalignment, a broken loss or a gradient that does not reach the backbone leaves it at chance.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch

from backbones import build_contact_model
from s2contact.data.grasp_folder import GraspDataset
from s2contact.data.synthetic import ContactPoseProfile, generate_contactpose
from s2contact.train.trainer import SupervisedObjective, TrainConfig, Trainer

CHANCE = 2 * math.log(10)  # hand + object term, each ln 10 for a uniform prediction
RECIPE = TrainConfig(epochs=20, batch_size=4, obj_points=256, max_steps_per_epoch=10, lr=3e-3, lr_schedule="cosine", warmup_steps=20)


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> tuple[GraspDataset, GraspDataset]:
    profile = ContactPoseProfile(participants=10, objects=("mug", "apple"))
    folder = generate_contactpose(profile, root=Path(tmp_path_factory.mktemp("cache")))
    return GraspDataset(folder, "train", "learning"), GraspDataset(folder, "test", "learning")


@pytest.mark.slow
def test_a_few_hundred_steps_take_the_validation_nll_clearly_below_chance(world) -> None:
    train, test = world
    assert (len(train), len(test)) == (32, 8)
    torch.manual_seed(0)
    narrow = {"local_channels": (32, 32), "global_channels": (32, 64, 128)}
    model = build_contact_model("pointnet", **narrow, head={"hidden": (64, 32), "dropout": 0.0})
    trainer = Trainer(model, RECIPE, torch.device("cpu"), seed=0)
    objective = SupervisedObjective.for_training_set(train, RECIPE)
    untrained = trainer.validate(test, objective)["loss"] / CHANCE
    history = trainer.fit(train, objective, test).history
    trained = history[-1].val["loss"] / CHANCE
    assert untrained > 0.95
    assert trained < 0.9, f"validation NLL {trained:.3f} × chance after {len(history) * 10} steps"
    assert history[-1].val["contact_f1"] > 0.1
