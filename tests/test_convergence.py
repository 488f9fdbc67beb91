"""bench.studies.convergence: the study's config, the plateau rule, a smoke study end to end and its resume."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pandas as pd
import pytest
from _helpers import refusal

from bench.core.experiments import SWEEP_PROFILES
from bench.core.store import git_commit, short_commit
from bench.studies import convergence

pytestmark = pytest.mark.usefixtures("sweep_cache")


def test_study_config_is_constant_lr_in_chunks_with_overrides() -> None:
    cfg = convergence.study_config(SWEEP_PROFILES["quick"], 600, 100, {"lr": 0.003, "warmup_steps": 20})
    assert (cfg.epochs, cfg.max_steps_per_epoch, cfg.lr, cfg.warmup_steps) == (6, 100, 0.003, 20)
    assert cfg.lr_schedule == "step" and cfg.lr_decay_epoch is None
    with pytest.raises(ValueError, match="not a multiple"):
        convergence.study_config(SWEEP_PROFILES["quick"], 250, 100, {})


def test_the_study_names_the_commit_it_started_at(monkeypatch: pytest.MonkeyPatch) -> None:
    """The rows name the commit of the code loaded at the start, not HEAD when a run finishes."""
    import bench.core.store as store_mod

    monkeypatch.setattr(store_mod, "git_commit", lambda where=None: "a" * 40)
    store_mod.running_commit.cache_clear()
    try:
        args = argparse.Namespace(overrides=[], profile="smoke", steps=200, every=100, backbones="pointnet")
        convergence.training_setup(args)
        monkeypatch.setattr(store_mod, "git_commit", lambda where=None: "b" * 40)  # HEAD moves mid-study
        assert convergence.running_commit() == "a" * 40
    finally:
        store_mod.running_commit.cache_clear()


def test_plateau_is_the_first_step_after_which_nothing_improves_by_more_than_the_tolerance() -> None:
    steps = [100, 200, 300, 400, 500]
    assert convergence.plateau_step(steps, [1.0, 0.8, 0.7, 0.69, 0.695], 0.02) == 300
    assert convergence.plateau_step(steps, [1.0, 0.8, 0.7, 0.6, 0.5], 0.02) == 500  # still falling: the last step
    assert convergence.plateau_step(steps, [0.9, 0.9, 0.9, 0.9, 0.9], 0.02) == 100


def test_a_smoke_study_writes_its_table_and_figure_and_reads_back_finished_runs(tmp_path: Path, capsys) -> None:
    argv = [
        "--profile",
        "smoke",
        "--backbones",
        "pointnet",
        "--steps",
        "2",
        "--every",
        "1",
        "--probe-samples",
        "1",
        "--out",
        str(tmp_path),
        "-q",
    ]
    assert convergence.main(argv) == 0
    root = tmp_path / "convergence" / "smoke"
    df = pd.read_csv(root / "convergence.csv")
    assert list(df["step"]) == [1, 2] and set(df["backbone"]) == {"pointnet"}
    assert df["val_nll_share_of_chance"].between(0.1, 3).all() and df["val_contact_f1"].between(0, 1).all()
    assert (df["refined_joint_unaligned_mm"] > 0).all() and (df["before_joint_unaligned_mm"] > 0).all()
    assert (root / "figures" / "convergence.png").is_file() and (root / "figures" / "convergence.pdf").is_file()
    assert "pointnet: NLL/chance" in capsys.readouterr().out
    (done,) = root.glob("pointnet-s0-*/rows.json")
    rows = json.loads(done.read_text())
    rows[0]["val_contact_f1"] = 0.123  # a finished study is read back, not retrained
    done.write_text(json.dumps(rows))
    assert convergence.main(argv) == 0
    assert pd.read_csv(root / "convergence.csv")["val_contact_f1"].iloc[0] == 0.123
    done.write_text(json.dumps(rows)[:40])  # a damaged record: one line naming it, not a traceback
    with pytest.raises(SystemExit) as refused:
        convergence.main(argv)
    assert refused.value.code == 2 and f"{done}: not a readable list of rows" in capsys.readouterr().err


def test_a_study_of_one_more_backbone_keeps_the_earlier_runs_of_the_same_settings_only(tmp_path: Path, capsys) -> None:
    argv = ["--profile", "smoke", "--steps", "2", "--every", "1", "--probe-samples", "1", "--out", str(tmp_path), "-q"]
    root = tmp_path / "convergence" / "smoke"
    assert convergence.main([*argv, "--backbones", "pointnet"]) == 0
    assert "kept" not in capsys.readouterr().out
    assert convergence.main([*argv, "--backbones", "gcn_contact"]) == 0
    df = pd.read_csv(root / "convergence.csv")
    assert sorted(set(zip(df["backbone"], df["step"]))) == [("gcn_contact", 1), ("gcn_contact", 2), ("pointnet", 1), ("pointnet", 2)]
    out = capsys.readouterr().out
    assert "kept 1 finished runs of earlier studies with these settings: pointnet-s0-" in out and "pointnet: NLL/chance" in out
    assert convergence.main([*argv, "--backbones", "gcn_contact", "--steps", "1"]) == 0  # other settings: its rows alone
    df = pd.read_csv(root / "convergence.csv")
    assert set(df["backbone"]) == {"gcn_contact"} and set(df["step"]) == {1}
    head = f"cmd; commit {short_commit(git_commit())}"
    assert convergence.provenance("cmd", []) == head  # the figure's footer counts the runs it adds
    assert convergence.provenance("cmd", ["a", "b"]) == f"{head}; with 2 finished runs of earlier studies with these settings"


def test_bad_arguments_are_refused(tmp_path: Path) -> None:
    assert "--backbones: unknown backbone(s) nope; registered: pointnet" in refusal(
        convergence.main, ["--backbones", "nope", "--out", str(tmp_path)]
    )
    assert "model.k: the study takes train.* overrides only" in refusal(convergence.main, ["model.k=5", "--out", str(tmp_path)])
