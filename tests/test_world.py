"""World variants: the legacy world unchanged under its name, the faithful world's label model and
Perturbed pose noise with the statistics docs/world.md derives."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch

from bench.core.run_config import RunConfig
from bench.studies.perturb_fit import expected_norm
from s2contact.data import build_dataset
from s2contact.data.fingerprint import fingerprint
from s2contact.data.labels import V1_THERMAL, ThermalConfig, thermal_reading
from s2contact.data.perturb import PerturbConfig, perturb_hand
from s2contact.data.world import DEFAULT_WORLD, LEGACY_WORLD, V2_PCA_STD, WORLDS, get_world
from s2contact.hand.synthetic import PCA_FILE

# measured at commit 496f5ec, before world variants existed (smoke profile, fresh cache)
V1_FINGERPRINTS = {
    ("synth_contactpose", "train"): "a1d7a8de9f2f686b",
    ("synth_contactpose", "test"): "f5c8d257bd62df93",
    ("synth_perturbed_contactpose", "test"): "271de55b918cefe3",
}


@pytest.mark.parametrize("name,split", sorted(V1_FINGERPRINTS))
def test_the_legacy_world_is_unchanged_under_its_name(sweep_cache: Path, name: str, split: str) -> None:
    assert fingerprint(build_dataset(name, split, profile="smoke", world="v1")) == V1_FINGERPRINTS[name, split]


def test_the_default_world_is_another_world(sweep_cache: Path) -> None:
    assert DEFAULT_WORLD == "v2" != LEGACY_WORLD
    v2 = build_dataset("synth_contactpose", "test", profile="smoke")
    v1 = build_dataset("synth_contactpose", "test", profile="smoke", world="v1")
    np.testing.assert_array_equal(v1[0].hand_verts, v2[0].hand_verts)  # the same grasps ...
    assert (v2[0].obj_contact > 0).all() and (v1[0].obj_contact == 0).any()  # ... read another way


def test_an_unknown_world_is_refused_naming_the_known_ones() -> None:
    with pytest.raises(KeyError, match="unknown world variant 'v9'; available: v1, v2"):
        build_dataset("synth_contactpose", "test", profile="smoke", world="v9")
    with pytest.raises(ValueError, match=r"data.world='v9': the world variants are v1, v2"):
        RunConfig.from_json({"backbone": None, "model": {}, "data_profile": "smoke", "train_set": ["a", "b"], "train": None,
                             "eval": {}, "eval_sets": {}}).with_overrides({"data.world": "v9"})  # fmt: skip


def test_run_configs_name_their_world_except_the_legacy_one() -> None:
    """A legacy record has no world key (its id is unchanged); any other world is in the JSON."""
    base = {"backbone": None, "model": {}, "data_profile": "smoke", "train_set": ["a", "b"], "train": None, "eval": {}, "eval_sets": {}}
    legacy = RunConfig.from_json(base)
    assert legacy.world == LEGACY_WORLD and "world" not in legacy.to_json()
    v2 = legacy.with_overrides({"data.world": "v2"})
    assert v2.to_json()["world"] == "v2" and RunConfig.from_json(v2.to_json()) == v2


# ------------------------------------------------------------------ labels
def test_scanned_readings_span_contactposes_sigmoid_with_an_ambient_tail() -> None:
    """Every vertex is scanned: none is 0, the coldest reads 0.05 and the hottest 0.95, and far
    vertices (ambient) stay in the low bins; the same rng seed gives the same labels."""
    d = np.concatenate([np.zeros(50), np.linspace(0.0, 0.01, 200), np.full(2000, 0.2)])
    c = thermal_reading(d, ThermalConfig(), np.random.default_rng(0))
    assert c.min() == pytest.approx(0.05, abs=1e-6) and c.max() == pytest.approx(0.95, abs=1e-6)
    assert (c > 0).all() and np.median(c[-2000:]) < 0.2 and (c[:50] > 0.8).all()
    np.testing.assert_array_equal(c, thermal_reading(d, ThermalConfig(), np.random.default_rng(0)))
    with pytest.raises(ValueError, match="needs an rng"):
        thermal_reading(d, ThermalConfig())


def test_the_legacy_labels_read_only_touched_vertices() -> None:
    d = np.array([0.0, 0.004, 0.011, 0.02, np.inf])
    c = thermal_reading(d, V1_THERMAL)
    assert c[0] == pytest.approx(0.95) and (c[3:] == 0).all() and 0.05 <= c[2] < c[1] < c[0]


def test_heat_falls_off_beyond_the_plateau() -> None:
    cfg = ThermalConfig(falloff="exponential", length=0.01, plateau=0.003)
    np.testing.assert_allclose(cfg.heat(np.array([0.0, 0.003, 0.013, 0.023])), [1.0, 1.0, math.exp(-1), math.exp(-2)])
    with pytest.raises(ValueError, match="falloff must be one of"):
        ThermalConfig(falloff="linear")


# ------------------------------------------------------------------ Perturbed pose noise
def test_v2_pose_noise_follows_the_grasp_spread() -> None:
    """σ_k is proportional to the spread of coefficient k over grasps: against the hand's PCA
    (fitted on other grasps of the same synthesis) the ratio is one constant within 20 % on every
    component that carries at least 0.5 % of the variance, and the 15th carries none."""
    explained = np.load(PCA_FILE)["explained"][:15]
    sigma = np.asarray(V2_PCA_STD)
    ratio = (sigma / np.linalg.norm(sigma)) / np.sqrt(explained / explained.sum())
    used = explained / explained.sum() >= 0.005
    assert used.sum() >= 8 and np.all(np.abs(ratio[used] - 1) < 0.2) and sigma[-1] == 0


def test_perturb_hand_draws_one_std_per_coefficient() -> None:
    g = torch.Generator().manual_seed(0)
    cfg = PerturbConfig(pca_std=V2_PCA_STD, per_test=4000)
    _, pose, _ = perturb_hand(torch.zeros(1, 3), torch.zeros(1, 15), torch.zeros(1, 3), "test", cfg, g)
    np.testing.assert_allclose(pose.std(0).numpy(), V2_PCA_STD, rtol=0.05, atol=1e-6)
    assert get_world("v1").pca_std == PerturbConfig().pca_std == 0.5  # the legacy world: MANO's number as is


def test_the_expected_start_formula_matches_sampling() -> None:
    """E|t + d| for t ~ N(0, σ²I): σ√(8/π) at d = 0, |d| far away, and Monte Carlo in between."""
    sigma = 0.05
    assert expected_norm(np.zeros(3), sigma) == pytest.approx(sigma * math.sqrt(8 / math.pi))
    assert expected_norm(np.array([10.0, 0, 0]), sigma) == pytest.approx(10.0, rel=1e-4)
    d = np.array([0.03, -0.02, 0.01])
    t = np.random.default_rng(0).normal(0, sigma, (400_000, 3))
    assert expected_norm(d, sigma) == pytest.approx(np.linalg.norm(t + d, axis=1).mean(), rel=3e-3)


def test_every_world_is_documented() -> None:
    docs = (Path(__file__).resolve().parent.parent / "docs" / "world.md").read_text()
    assert all(f"`{name}`" in docs for name in WORLDS)
