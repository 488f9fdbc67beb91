"""bench.core.work: the sweep's work counted as the sweep shares it, its hours from unit costs, and
what a store still needs (``bench.sweep --status``'s time left)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from bench.core.experiments import EXPERIMENTS, SWEEP_PROFILES, TRAIN_SET, get_experiment
from bench.core.run_config import VAL_SPLIT
from bench.core.runner import model_dir, semi_dir
from bench.core.store import RunStore
from bench.core.work import read_units, sweep_hours, sweep_parts, sweep_work
from s2contact.data import build_dataset
from s2contact.train.trainer import CHECKPOINT

pytestmark = pytest.mark.usefixtures("sweep_cache")  # worlds in the session's cache, never the user's

SMOKE = SWEEP_PROFILES["smoke"]
STEPS = SMOKE.train.epochs * SMOKE.train.max_steps_per_epoch  # one network's training (smoke: every epoch is capped)


def test_the_sweep_work_is_counted_once_per_shared_network() -> None:
    """At one seed: Table 1's five trained backbones, 4a's three K at d = 1, 4b's d = 2 and 6 (d = 4
    is Table 1's GCN-Contact), 4c's K* = 5 and 25 (K* = 10 is Table 1's combined); Table 2's
    ContactOpt and w/o semi are Table 1's Baseline and GCN-Contact. Evaluations: Perturbed, Table
    1's seven rows; DexYCB, Table 3's three; ContactPose 7 + 4 + 2 + 2 and HO-3D 4 + 4 + 2 + 3 + 5
    (each table's new rows, the oracle once). Seeds multiply everything."""
    one, two = sweep_work(EXPERIMENTS.values(), SMOKE, 1), sweep_work(EXPERIMENTS.values(), SMOKE, 2)
    networks = {b: n / STEPS for b, n in one.train_steps.items()}
    assert networks == {"pointnet2": 1, "dgcnn": 1, "gcn_contact": 6, "pointnet": 1, "gcn_contact_combined": 3}
    assert one.evaluations == {"perturbed": 7, "contactpose": 15, "ho3d": 18, "dexycb": 3}
    # six stages (w/ semi = S2Contact = Table 3's, recalibrated, w/o L_Cham, L_SDF, L_cont, L_SSIM), all on
    # the seed's GCN-Contact w/o semi: its first labelling pass once, every later epoch's per stage
    semi = SMOKE.semi_train
    assert one.semi_steps == 6 * semi.epochs * semi.max_steps_per_epoch
    assert one.labelled_frames == (1 + 6 * (semi.epochs - 1)) * 4 and two.labelled_frames == 2 * one.labelled_frames
    assert {k: 2 * v for k, v in one.train_steps.items()} == two.train_steps and two.semi_steps == 2 * one.semi_steps
    assert {k: 2 * v for k, v in one.evaluations.items()} == two.evaluations
    val = len(build_dataset(TRAIN_SET[0], VAL_SPLIT, profile="smoke"))  # every epoch of both stages validates on it
    assert val > 0 and one.validated["gcn_contact"] == (6 * SMOKE.train.epochs + 6 * semi.epochs) * val
    assert one.validated["pointnet"] == SMOKE.train.epochs * val
    assert one.set_sizes["perturbed"] == len(one.spec["perturbed"].config.dataset(*one.spec["perturbed"].config.eval_sets["perturbed"]))


def test_sweep_hours_add_the_units_times_the_work() -> None:
    work = sweep_work(EXPERIMENTS.values(), SMOKE, 1)
    units = {f"train step {b}": 1.0 for b in work.train_steps} | {"label frame": 2.0, "semi step": 3.0}
    units |= {f"val sample {b}": 0.5 for b in work.train_steps}
    units |= {f"eval sample {s}": 4.0 for s in work.evaluations}
    sizes = dict.fromkeys(work.evaluations, 10)
    expected = sum(work.train_steps.values()) + 0.5 * sum(work.validated.values())
    expected += 2.0 * work.labelled_frames + 3.0 * work.semi_steps + sum(work.evaluations.values()) * 10 * 4.0
    assert sweep_hours(work, units, sizes) == pytest.approx(expected / 3600)
    more = sweep_hours(work, units, sizes | {"perturbed": 20})
    assert more - sweep_hours(work, units, sizes) == pytest.approx(7 * 10 * 4.0 / 3600)
    assert sweep_parts(work, units)["eval perturbed"] == pytest.approx(7 * work.set_sizes["perturbed"] * 4.0 / 3600)  # own sizes by default


def _checkpoint(folder: Path, done: int) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    torch.save({"model": {"w": torch.zeros(1)}, "optimizer": {}, "epoch": done - 1, "config": {}, "history": []}, folder / CHECKPOINT)


def test_a_store_leaves_out_what_it_holds(tmp_path: Path) -> None:
    """Table 2 at 3 supervised and 2 semi-supervised epochs: an empty store needs everything; a
    checkpoint of 1 epoch leaves 2 of that network's; a recorded oracle leaves out its evaluation; a
    kept first pass leaves out that pass, and a stage part-way its done epochs and their passes."""
    exp, overrides = [get_experiment("ho3d")], {"train.epochs": 3, "semi_train.epochs": 2}
    specs = {s.name: s for s in exp[0].specs(SMOKE, 1, overrides)}
    full = sweep_work(exp, SMOKE, 1, overrides)
    assert sweep_work(exp, SMOKE, 1, overrides, left_in=tmp_path) == full
    per_epoch, frames = SMOKE.train.max_steps_per_epoch, 4
    assert full.train_steps == {"pointnet2": 3 * per_epoch, "gcn_contact": 3 * per_epoch}
    assert full.labelled_frames == 2 * frames and full.evaluations == {"ho3d": 4}  # S2Contact's first pass and its second epoch's

    _checkpoint(model_dir(tmp_path, specs["ContactOpt"]), 1)
    oracle = next(s for n, s in specs.items() if "oracle" in n)
    RunStore(tmp_path / "runs").write(oracle, {"ho3d_joint_mm": 1.0}, {"total_s": 1.0})
    left = sweep_work(exp, SMOKE, 1, overrides, left_in=tmp_path)
    assert left.train_steps == {"pointnet2": 2 * per_epoch, "gcn_contact": 3 * per_epoch}
    assert left.evaluations == {"ho3d": 3} and left.labelled_frames == 2 * frames

    teacher = model_dir(tmp_path, specs["S2Contact"])
    _checkpoint(teacher, 3)
    (teacher / "passes").mkdir()
    np.savez(teacher / "passes" / "first.npz", x=np.zeros(1))
    left = sweep_work(exp, SMOKE, 1, overrides, left_in=tmp_path)
    assert left.train_steps == {"pointnet2": 2 * per_epoch, "gcn_contact": 0.0} and left.labelled_frames == frames
    _checkpoint(semi_dir(tmp_path, specs["S2Contact"]), 1)
    left = sweep_work(exp, SMOKE, 1, overrides, left_in=tmp_path)
    val = len(build_dataset(TRAIN_SET[0], VAL_SPLIT, profile="smoke"))
    assert left.semi_steps == per_epoch and left.labelled_frames == frames and left.validated["gcn_contact"] == val  # its last epoch


def test_unit_costs_read_back_with_where_they_were_measured(tmp_path: Path) -> None:
    path = tmp_path / "units.csv"
    path.write_text("unit,seconds,cpu,device,commit\ntrain step dgcnn,2.5,AMD EPYC,cpu,c226b6317887\n")
    assert read_units(path) == ({"train step dgcnn": 2.5}, "c226b6317887 on AMD EPYC")
    path.write_text("unit,seconds\ntrain step dgcnn,fast\n")
    with pytest.raises(ValueError, match="units.csv: unreadable unit costs"):
        read_units(path)


def test_a_status_generates_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """With no world generated yet (an empty cache), the time left says which folder is missing
    instead of generating it, and the cache stays empty."""
    from bench.core.progress import time_left

    cache = tmp_path / "cache"
    monkeypatch.setenv("S2CONTACT_CACHE", str(cache))
    units = tmp_path / "power" / "smoke" / "units.csv"
    units.parent.mkdir(parents=True)
    units.write_text("unit,seconds,cpu,device,commit\ntrain step gcn_contact,1,AMD EPYC,cpu,abc\n")
    line = time_left([get_experiment("ho3d")], SMOKE, 1, tmp_path)
    assert line.startswith(f"time left: no estimate ({cache}") and line.endswith("is not generated yet; the sweep generates it)")
    assert not cache.exists() or not any(p.is_dir() and not p.name.startswith(".") for p in cache.iterdir())


def test_a_world_not_generated_leaves_the_rest_of_the_sweep_priced(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """An experiment whose world is not generated yet is named as not counted, with the folder it
    needs; the others are priced as a sweep of them alone would be; with none priceable, no estimate."""
    from bench.core import progress
    from s2contact.util.io import NotGenerated

    real = progress.sweep_work

    def sweep_work(exps: list, *args: object, **kwargs: object) -> object:  # bench.core.work.sweep_work, failing for ho3d
        if any(e.name == "ho3d" for e in exps):
            raise NotGenerated("/cache/ho3d-train is not generated yet")
        return real(exps, *args, **kwargs)

    monkeypatch.setattr(progress, "sweep_work", sweep_work)
    exps = [get_experiment("ablation_k"), get_experiment("ho3d")]
    work = sweep_work(exps[:1], SMOKE, 1, None, left_in=tmp_path)
    rows = [f"{u} {b},1" for u in ("train step", "val sample") for b in work.train_steps] + [f"eval sample {s},1" for s in work.evaluations]
    units = tmp_path / "power" / "smoke" / "units.csv"
    units.parent.mkdir(parents=True)
    units.write_text("unit,seconds,cpu,device,commit\n" + "".join(f"{r},AMD EPYC,cpu,abc\n" for r in rows))
    hours = sweep_hours(work, read_units(units)[0])
    line = progress.time_left(exps, SMOKE, 1, tmp_path)
    assert hours > 0 and line.startswith(f"time left: about {hours:.1f} h of work")
    assert line.endswith("; not counted: ho3d (/cache/ho3d-train is not generated yet; the sweep generates it)")
    none = progress.time_left(exps[1:], SMOKE, 1, tmp_path)
    assert none == "time left: no estimate (/cache/ho3d-train is not generated yet; the sweep generates it)"
