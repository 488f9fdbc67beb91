"""The sweep core: experiment registry, run store use, resume, determinism and tables."""

from __future__ import annotations

import json
import logging
import shutil
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from _helpers import refusal

from bench import sweep
from bench.core.experiments import EXPERIMENTS, SWEEP_PROFILES, get_experiment
from bench.core.store import RunStore
from bench.report.experiment import build_table, compute_summary, latex
from s2contact.train.stages import RunExtra

pytestmark = pytest.mark.usefixtures("sweep_cache")


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("results")
    assert sweep.main(["ablation_k", "--profile", "smoke", "--out", str(out)]) == 0
    return out


def test_records_keep_per_sample_values(smoke_run: Path) -> None:
    """Every run of a table is evaluated on the same samples, and its record keeps each value."""
    records = RunStore(smoke_run / "runs").records("ablation_k")
    for set_name in ("contactpose", "ho3d"):
        ids = {tuple(r.extra.per_sample[set_name]["id"]) for r in records}
        assert len(ids) == 1 and len(next(iter(ids))) > 1
        for r in records:
            values = np.array([np.nan if v is None else v for v in r.extra.per_sample[set_name]["joint_mm"]])
            assert np.nanmean(values) == pytest.approx(r.metrics[f"{set_name}_joint_mm"], rel=1e-5)


def test_training_curves_for_tensorboard(smoke_run: Path) -> None:
    """Every trained run of the sweep has its curves as event files under <out>/tensorboard/<run id>/."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    for r in RunStore(smoke_run / "runs").records("ablation_k"):
        folder = smoke_run / "tensorboard" / r.run_id
        events = EventAccumulator(str(folder))
        events.Reload()
        tags = set(events.Tags()["scalars"])
        assert {f"eval/{k}" for k in r.metrics} <= tags
        assert bool(r.extra.history) == (r.config.train is not None)  # every trained run has its history
        if r.extra.history:
            losses = [e.value for e in events.Scalars("supervised/train/loss")]
            assert losses == pytest.approx([h.train["loss"] for h in r.extra.history])
            assert "supervised/val/loss" in tags


def test_help_shows_defaults_and_examples(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        sweep.main(["--help"])
    text = capsys.readouterr().out
    assert "seeds 0 .. N-1 per row (default: 1)" in text and "(default: quick)" in text
    assert "\n  python -m bench.sweep ablation_k train.epochs=8 model.k=15 --seeds 3\n" in text  # examples kept line by line
    assert "(default: None)" not in text and "(default: [])" not in text


def test_list(capsys: pytest.CaptureFixture[str]) -> None:
    assert sweep.main(["--list"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert [line.split()[0] for line in lines] == [*EXPERIMENTS, "all"]
    assert {"contactpose", "ablation_k", "ablation_d", "ablation_combined"} <= set(EXPERIMENTS)


def test_unknown_experiment_and_bad_seeds() -> None:
    assert "unknown experiment 'table99'; available: contactpose" in refusal(sweep.main, ["table99"])
    with pytest.raises(KeyError, match="available: contactpose"):
        get_experiment("table99")
    assert "--seeds: must be a whole number >= 1, got 0" in refusal(sweep.main, ["ablation_k", "--seeds", "0"])


def test_smoke_sweep_writes_records_and_tables(smoke_run: Path) -> None:
    exp = get_experiment("ablation_k")
    store = RunStore(smoke_run / "runs")
    specs = exp.specs(SWEEP_PROFILES["smoke"], 1)
    assert len(specs) == 5 and all(store.has(s) for s in specs)
    record = store.read(specs[0])
    assert {"contactpose_joint_mm", "contactpose_mesh_mm", "contactpose_before_joint_mm", "contactpose_contact_f1"} <= set(record.metrics)
    assert {"ho3d_joint_mm", "ho3d_add_avg", "ho3d_before_add_avg", "ho3d_coverage", "ho3d_intersection_cm3"} <= set(record.metrics)
    assert record.timings["train_s"] > 0 and record.config.model == {"k": 5, "d": 1}
    csv = (smoke_run / "table4a_ablation_k.csv").read_text()
    tex = (smoke_run / "table4_ablation.tex").read_text()
    companion = (smoke_run / "table4_ablation_companion.tex").read_text()
    assert "K=10" in csv and "contactpose_joint_mm_paper" in csv
    assert r"\toprule" in tex and "(\\textbf{6.691})" in tex and "(\\textbf{68.71})" in tex  # the paper's K=10, both datasets
    assert "not run" in tex  # blocks (b) and (c): their sweeps have not run in this store
    assert "untrained $K=10$" in companion and "oracle (true contact)" in companion and "before refinement" in companion
    assert "untrained" not in tex and "oracle" not in tex.split("\\begin{tabular}")[1]
    oracle = store.read(next(s for s in specs if s.name == "ground-truth contact (oracle)"))
    assert oracle.config.backbone is None and oracle.config.train is None and oracle.extra.params == 0
    # the ceiling: the oracle's refined HO-3D-like hands beat the estimates they start from, in the
    # paper's HO-3D convention (Procrustes-aligned); its ContactPose-like hands start at the truth
    assert oracle.metrics["ho3d_joint_mm"] < oracle.metrics["ho3d_before_joint_mm"]


def test_rerun_skips_and_quiet_prints_the_table_alone(smoke_run: Path, capsys: pytest.CaptureFixture[str]) -> None:
    tex = (smoke_run / "table4_ablation.tex").read_bytes()
    capsys.readouterr()
    sweep.main(["ablation_k", "--profile", "smoke", "--out", str(smoke_run)])
    err = capsys.readouterr().err
    assert err.count("recorded, skipped") == 5  # progress is logged (stderr)
    assert "compute in its records: " in err and " over 5 runs" in err  # and what the table's runs took
    assert (smoke_run / "table4_ablation.tex").read_bytes() == tex
    sweep.main(["ablation_k", "--profile", "smoke", "--out", str(smoke_run), "-q"])
    quiet = capsys.readouterr()
    assert quiet.err == "" and "untrained K=10" in quiet.out  # -q: the table alone


def test_force_reruns_and_an_interrupted_force_loses_no_record(smoke_run: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from bench.core import executors

    out = tmp_path / "store"
    shutil.copytree(smoke_run, out)
    store = RunStore(out / "runs")
    specs = get_experiment("ablation_k").specs(SWEEP_PROFILES["smoke"], 1)
    before = {s.run_id: store.path(s).read_bytes() for s in specs}
    real, calls = executors.execute, []

    def stops_at_second(spec, out, device, reevaluate=None):
        calls.append(reevaluate)
        if len(calls) == 2:
            raise KeyboardInterrupt  # Ctrl-C during the second forced run
        return real(spec, out, device, reevaluate)

    monkeypatch.setattr(executors, "execute", stops_at_second)
    with pytest.raises(KeyboardInterrupt):
        sweep.main(["ablation_k", "--profile", "smoke", "--out", str(out), "--force"])
    assert calls[0] is not None and calls == [calls[0]] * 2  # recorded runs ran again, evaluations older than the sweep's start made again
    assert all(store.has(s) for s in specs)  # the records not yet rerun are kept, not deleted up front
    assert [s.name for s in specs if store.path(s).read_bytes() != before[s.run_id]] == [specs[0].name]


@pytest.mark.slow
def test_same_seed_gives_byte_identical_tables(smoke_run: Path, tmp_path: Path) -> None:
    assert sweep.main(["ablation_k", "--profile", "smoke", "--out", str(tmp_path)]) == 0
    for name in ("table4a_ablation_k.csv", "table4_ablation.tex", "table4_ablation_companion.tex"):
        assert (tmp_path / name).read_bytes() == (smoke_run / name).read_bytes()


@pytest.mark.slow
def test_a_killed_sweep_loses_only_the_run_in_flight(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    calls = {"n": 0}
    from bench.core import executors

    real = executors.execute

    def dies_on_second(spec, out, device, reevaluate=None):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt
        return real(spec, out, device, reevaluate)

    monkeypatch.setattr(executors, "execute", dies_on_second)
    with pytest.raises(KeyboardInterrupt):
        sweep.main(["ablation_d", "--profile", "smoke", "--out", str(tmp_path)])
    store = RunStore(tmp_path / "runs")
    specs = get_experiment("ablation_d").specs(SWEEP_PROFILES["smoke"], 1)
    assert [store.has(s) for s in specs] == [True, False, False, False]  # d=2 recorded; d=4 in flight; d=6, the oracle
    assert not list((tmp_path / "runs").rglob("*.tmp"))
    monkeypatch.setattr(executors, "execute", real)
    sweep.main(["ablation_d", "--profile", "smoke", "--out", str(tmp_path)])
    assert all(store.has(s) for s in specs)


def test_prune_deletes_only_stale_records_of_the_profile(tmp_path: Path) -> None:
    from dataclasses import replace

    from bench.core.store import RunSpec

    exp, profile = get_experiment("ablation_d"), SWEEP_PROFILES["smoke"]
    store = RunStore(tmp_path)
    current = exp.specs(profile, 1)
    old = RunSpec(exp.name, "d=2", replace(current[0].config, model={"d": 3}), 0)
    more_seeds = replace(current[0], seed=1)
    other_profile = exp.specs(SWEEP_PROFILES["quick"], 1)[0]
    for spec in (*current, old, more_seeds, other_profile):
        store.write(spec, {"contactpose_joint_mm": 1.0}, {"total_s": 1.0})
    # a record of an older config layout, which the current RunConfig no longer reads, is pruned too
    data = json.loads(store.path(old).read_text())
    data["config"]["eval"] = {"an": "older config"}
    store.path(old).write_text(json.dumps(data))
    (tmp_path / exp.name / "not-a-record.json").write_text("[1, 2]")  # logged and left alone
    (tmp_path / exp.name / "truncated.json").write_text('{"config": ')
    assert sweep.prune(store, exp, profile, 1) == [old.run_id]
    assert not store.path(old).exists() and all(store.has(s) for s in (*current, more_seeds, other_profile))
    assert (tmp_path / exp.name / "not-a-record.json").exists() and (tmp_path / exp.name / "truncated.json").exists()


@pytest.mark.parametrize(("executor", "module"), [("ray", "ray"), ("slurm", "submitit")])
def test_an_executor_whose_package_is_missing_is_refused_before_any_work(
    executor: str, module: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import importlib.util

    found = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == module else found(name, *a))
    with pytest.raises(SystemExit) as err:
        sweep.main(["ablation_d", "--profile", "smoke", "--out", str(tmp_path / "out"), "--executor", executor])
    message = f"--executor {executor} needs {module}, which is not installed: pip install 's2contact-bench[{executor}]'"
    assert err.value.code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_train_row_trains_the_sweeps_model_of_its_seed() -> None:
    from bench.train_row import row_spec

    profile = SWEEP_PROFILES["smoke"]
    grid = {(s.name, s.seed): s for s in get_experiment("ablation_d").specs(profile, 3)}
    for seed in (0, 2):
        spec = row_spec("ablation_d", "d=4", profile, seed)
        assert spec == grid[("d=4", seed)] and spec.run_id == grid[("d=4", seed)].run_id
    assert row_spec("ablation_d", "d=4", profile, 2**32 - 1).seed == 2**32 - 1
    with pytest.raises(KeyError, match="ablation_d has no row 'd=9'; it has d=2, d=4, d=6"):
        row_spec("ablation_d", "d=9", profile, 0)


def test_train_row_refuses_a_model_folder_another_process_trains(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """With the folder's generation lock held (as a sweep's worker holds it while training that row),
    train_row says so and stops before loading any data, rather than writing the same checkpoint in turn."""
    from filelock import FileLock

    from bench import train_row
    from bench.core.runner import model_dir
    from s2contact.util.io import lock_file

    folder = model_dir(tmp_path, train_row.row_spec("ablation_d", "d=4", SWEEP_PROFILES["smoke"], 0))
    folder.parent.mkdir(parents=True)
    with FileLock(lock_file(folder)):
        code = train_row.main(["ablation_d", "--row", "d=4", "--profile", "smoke", "--out", str(tmp_path), "--device", "cpu"])
    assert code == 1 and f"{folder} is being trained by another process" in capsys.readouterr().err
    assert not folder.exists()


def test_prune_with_overrides_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """An overridden grid would count every default record as stale; the sweep refuses before any work."""
    with pytest.raises(SystemExit) as err:
        sweep.main(["ablation_d", "--profile", "smoke", "--out", str(tmp_path / "out"), "--prune", "train.epochs=2"])
    assert err.value.code == 2 and "--prune compares the records with the default grid" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_a_broken_reference_table_loses_only_its_column(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    """Every run recorded, the sweep writes the table from the records; a reference CSV it cannot
    read (a merge conflict left in it) is named in one warning and the table prints without it."""
    exp, profile = get_experiment("ablation_d"), SWEEP_PROFILES["smoke"]
    store = RunStore(tmp_path / "out" / "runs")
    for spec in exp.specs(profile, 1):
        store.write(spec, {"contactpose_joint_unaligned_mm": 5.0}, {"total_s": 1.0})
    reference = tmp_path / "reference"
    reference.mkdir()
    # a merge conflict that still parses: the marker lines are rows, the changed row is there twice
    (reference / "table4b_ablation_d.csv").write_text("row,x\n<<<<<<< HEAD\nd=2,1\n=======\nd=2,2\n>>>>>>> other\n")
    monkeypatch.setattr(sweep, "REFERENCE_DIR", reference)
    sweep.run_experiments([exp], profile, 1, tmp_path / "out", "cpu", False)
    assert f"printed without the reference column: {reference / 'table4b_ablation_d.csv'}: a row appears twice" in caplog.text
    assert (tmp_path / "out" / "table4b_ablation_d.csv").is_file() and "(reference)" not in caplog.text


def test_sweep_all_keeps_a_measured_cost_table_unless_forced(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A resumed `sweep all` does not replace the cost table another machine measured; --force does."""
    from bench.cost import table as cost

    measured: list[Path] = []
    monkeypatch.setattr(cost, "run_cost", lambda run: measured.append(run.out))
    assert sweep.measure_cost(tmp_path, "cpu", False) and measured == [tmp_path]
    (tmp_path / "cost.csv").write_text("model\nx\n")
    assert not sweep.measure_cost(tmp_path, "cpu", False) and measured == [tmp_path]
    assert sweep.measure_cost(tmp_path, "cpu", True) and measured == [tmp_path, tmp_path]
    (tmp_path / "cost.csv").write_text("")  # unreadable: measured again rather than kept for plots and claims to refuse
    assert sweep.measure_cost(tmp_path, "cpu", False) and len(measured) == 3


def test_table_mean_and_std_over_seeds(tmp_path: Path) -> None:
    """Constructed records: the table is their mean ± sample std, best measured value in bold."""
    exp, profile = get_experiment("ablation_d"), SWEEP_PROFILES["smoke"]
    store = RunStore(tmp_path)
    # d=6 deterministic: its seeds differ by one float rounding, as a per-sample sum in another order does
    values = {"d=2": (6.0, 8.0), "d=4": (5.0, 5.5), "d=6": (7.0, float(np.nextafter(7.0, 8.0)))}
    for spec in exp.specs(profile, 2):
        if spec.name not in values:  # the oracle row stays "not run"
            continue
        v = values[spec.name][spec.seed]
        store.write(
            spec,
            {
                "contactpose_joint_unaligned_mm": v,  # Table 4's ContactPose headline: unaligned
                "contactpose_mesh_unaligned_mm": v + 1,
                "contactpose_before_joint_unaligned_mm": 9.0,  # the input: worse than every model
                "contactpose_before_mesh_unaligned_mm": 9.5,
            },
            {"total_s": 1.0},
        )
    df = build_table(exp, profile, 2, store).set_index("row")
    assert df.loc["d=2", "contactpose_joint_unaligned_mm"] == pytest.approx(7.0)
    assert df.loc["d=2", "contactpose_joint_unaligned_mm_std"] == pytest.approx(np.std([6.0, 8.0], ddof=1))
    assert df.loc["d=6", "contactpose_joint_unaligned_mm_std"] == 0.0  # not 6e-16: no "7.000 ± 0.000"
    assert df.loc["d=4", "contactpose_joint_unaligned_mm_paper"] == pytest.approx(5.878)
    assert np.isnan(df.loc["d=4", "ho3d_joint_mm"])
    tex, _ = latex(exp, df.reset_index(), profile, 2)
    # means at their standard error's first digit: d=4 (5.0, 5.5): se 0.25 -> 5.2; d=2 (6, 8): se 1 -> 7
    assert r"$d=4$ & \textbf{5.2} (\textbf{5.878})" in tex and r"$d=2$ & 7 (5.959)" in tex
    # d=6 deterministic: the paper's 3 decimals, no "± 0"; compared at the group's coarsest precision
    assert r"$d=6$ & 7.000 (5.911)" in tex and r"\pm$ 0" not in tex


def test_compute_summary_sums_recorded_time_and_names_machines() -> None:
    xeon = {"cpu_model": "Xeon", "cpu_isa": "AVX512", "threads": 2, "device": None}
    epyc = {**xeon, "cpu_model": "EPYC", "cpu_isa": "AVX2", "device": "cuda:0"}
    records = [  # what compute_summary reads of a RunRecord
        SimpleNamespace(timings={"total_s": 1800.0}, extra=RunExtra(resumed_from_epoch=0), versions=xeon),
        SimpleNamespace(timings={"total_s": 3600.0}, extra=RunExtra(resumed_from_epoch=4), versions=xeon),
        SimpleNamespace(timings={"total_s": 1800.0}, extra=RunExtra(), versions=epyc),
    ]
    assert compute_summary(records) == (
        "2.00 h over 3 runs, 1 of them from a saved checkpoint (the training before it not counted); "
        "on EPYC (AVX2, 2 threads, cuda:0); Xeon (AVX512, 2 threads, cpu)"
    )
    assert compute_summary([]) == "0.00 h over 0 runs; on no machine recorded"


def test_the_same_model_is_trained_once_across_experiments() -> None:
    """Table 1's GCN-Contact (defaults) and Table 4b's d = 4 (spelled out) share one trained model."""
    from bench.core.runner import model_dir

    quick = SWEEP_PROFILES["quick"]
    table1 = {s.name: s for s in get_experiment("contactpose").specs(quick, 1)}
    table4b = {s.name: s for s in get_experiment("ablation_d").specs(quick, 1)}
    assert model_dir(Path("r"), table1["GCN-Contact"]) == model_dir(Path("r"), table4b["d=4"])
    assert model_dir(Path("r"), table4b["d=2"]) != model_dir(Path("r"), table4b["d=4"])
    # Table 5's semi-supervised rows start from one pre-trained model, so they keep their labelling
    # passes in one folder (models/<model>/passes/) and refine their shared first pass once
    table5 = {s.name: s for s in get_experiment("ablation_ssl").specs(quick, 1)}
    semi_rows = [name for name, spec in table5.items() if spec.config.semi is not None]
    assert len(semi_rows) >= 5 and len({model_dir(Path("r"), table5[name]) for name in semi_rows}) == 1


@pytest.mark.slow
def test_semi_supervised_sweep_end_to_end(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    """Table 2 at smoke size: three trained rows, the input row, Liu et al. as published only; the
    S2Contact run records its pseudo-label counts per epoch and exports its accepted labels."""
    from bench.core.runner import semi_dir
    from s2contact.data import build_dataset

    assert sweep.main(["ho3d", "--profile", "smoke", "--out", str(tmp_path)]) == 0
    exp = get_experiment("ho3d")
    store = RunStore(tmp_path / "runs")
    specs = {s.name: s for s in exp.specs(SWEEP_PROFILES["smoke"], 1)}
    record = store.read(specs["S2Contact"])
    stage = record.extra.semi_history[0].stage
    assert stage["pseudo_candidates"] == 4 and {"rejected_chamfer", "rejected_penetration", "rejected_ssim", "acceptance_rate"} <= set(
        stage
    )
    labels = build_dataset("pseudo_labels", "train", root=record.extra.pseudo_labels)
    assert len(labels) == stage["pseudo_accepted"]
    assert store.read(specs["GCN-Contact w/o semi"]).extra.semi_history is None
    df = build_table(exp, SWEEP_PROFILES["smoke"], 1, store).set_index("row")
    assert list(df.index) == [
        "ContactOpt",
        "GCN-Contact w/o semi",
        "S2Contact",
        "ground-truth contact (oracle)",
        "Initial Pose",
        "Liu et al. (published)",
    ]
    assert df.loc["Initial Pose", "ho3d_add_avg_paper"] == pytest.approx(74.5) and np.isfinite(df.loc["Initial Pose", "ho3d_add_avg"])
    assert np.isnan(df.loc["Liu et al. (published)", "ho3d_joint_mm"]) and df.loc[
        "Liu et al. (published)", "ho3d_add_potted_meat_can_paper"
    ] == pytest.approx(53.2)
    mean = [df.loc["S2Contact", f"ho3d_add_{o}"] for o in ("mustard_bottle", "potted_meat_can", "bleach_cleanser")]
    assert df.loc["S2Contact", "ho3d_add_avg"] == pytest.approx(np.mean(mean))
    tex = (tmp_path / "table2_ho3d.tex").read_text()
    assert r"Liu et al. & \textit{paper} & 9.9 & 9.5 & 69.6 & 53.2 & 86.9 & 69.9" in tex  # the paper's row, as printed
    from bench.report.plots import plot_qualitative

    png = plot_qualitative(tmp_path, "ho3d", SWEEP_PROFILES["smoke"]).read_bytes()  # the runs' own checkpoints
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000
    # a record whose network is gone (made on another machine): the figure draws the others and names it
    from bench.core.runner import trained_checkpoint

    trained_checkpoint(tmp_path, specs["ContactOpt"]).unlink()
    logging.getLogger().addHandler(caplog.handler)  # sweep.main's logging set-up replaced the root's handlers
    with caplog.at_level(logging.WARNING, logger="bench.report.plots"):
        assert plot_qualitative(tmp_path, "ho3d", SWEEP_PROFILES["smoke"]).read_bytes() != png
    assert "qualitative_ho3d: left out ContactOpt: no network under" in caplog.text
    # and one whose network was trained again to other weights than those its record evaluated
    path = store.path(specs["S2Contact"])
    path.write_text(path.read_text().replace(record.extra.weights, "0" * 40))
    with caplog.at_level(logging.WARNING, logger="bench.report.plots"):
        plot_qualitative(tmp_path, "ho3d", SWEEP_PROFILES["smoke"])
    assert "qualitative_ho3d: left out S2Contact: its network is not the one its record evaluated" in caplog.text
    logging.getLogger().removeHandler(caplog.handler)
    # Table 3's semi-supervised row and Table 5's w/ semi reuse Table 2's semi-supervised model
    quick = SWEEP_PROFILES["quick"]
    s2 = {s.name: s for s in exp.specs(quick, 1)}["S2Contact"]
    t3 = {s.name: s for s in get_experiment("dexycb").specs(quick, 1)}["semi-supervised"]
    t5 = {s.name: s for s in get_experiment("ablation_ssl").specs(quick, 1)}
    assert semi_dir(Path("r"), s2) == semi_dir(Path("r"), t3) == semi_dir(Path("r"), t5["w/ semi"]) != semi_dir(Path("r"), t5["w/o L_SSIM"])


def test_sweep_all_runs_every_experiment_then_cost_plots_and_claims(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    ran, cost_runs = [], []
    monkeypatch.setattr(sweep, "run_experiments", lambda exps, *args: ran.extend(e.name for e in exps))
    from bench.cost import table as cost

    monkeypatch.setattr(cost, "run_cost", lambda run: cost_runs.append(run) or [])
    assert sweep.main(["all", "--profile", "smoke", "--out", str(tmp_path)]) == 0
    assert ran == list(EXPERIMENTS) and cost_runs == [cost.CostRun(out=tmp_path, device="auto")]
    assert cost_runs[0].command() == f"python -m bench.cost --out {tmp_path} --device auto"
    assert "not run" in (tmp_path / "claims.md").read_text()  # no records: every claim says so


def test_help_does_not_load_the_slow_modules() -> None:
    """``bench.sweep --help`` parses without matplotlib or the cost counters (they serve `all` only)."""
    import subprocess
    import sys

    slow = ("matplotlib", "bench.cost.counting", "bench.report.claims")
    probe = (
        "import contextlib, io, sys, bench.sweep\n"
        "with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):\n"
        "    bench.sweep.main(['--help'])\n"
        f"print(sorted(m for m in {slow!r} if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def _tiny(monkeypatch: pytest.MonkeyPatch) -> None:
    """A one-run experiment (Table 4b's d = 4 on the ContactPose-like set) for the executor tests."""
    from dataclasses import replace

    exp = get_experiment("ablation_d")
    monkeypatch.setitem(
        EXPERIMENTS, "executor_check", replace(exp, name="executor_check", variants=exp.variants[1:2], eval_sets=("contactpose",))
    )


@pytest.mark.parametrize("executor", ["process", pytest.param("ray", marks=pytest.mark.slow), "slurm"])
def test_executors_give_the_records_of_local(executor: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A one-run sweep on each executor: the same metrics as `local` (to float rounding: workers run
    with other thread counts, which reorders float reductions; measured differences ~1e-8 relative)."""
    pytest.importorskip({"process": "concurrent.futures", "ray": "ray", "slurm": "submitit"}[executor])
    _tiny(monkeypatch)
    extra = {"process": ["--workers", "2"], "ray": ["--cpus-per-run", "1"], "slurm": ["--cluster", "local", "--cpus-per-run", "1"]}[
        executor
    ]
    for out, how in ((tmp_path / "local", []), (tmp_path / executor, ["--executor", executor, *extra])):
        assert sweep.main(["executor_check", "--profile", "smoke", "--out", str(out), *how]) == 0
    (spec,) = get_experiment("executor_check").specs(SWEEP_PROFILES["smoke"], 1)
    a, b = (RunStore(tmp_path / d / "runs").read(spec).metrics for d in (executor, "local"))
    assert a.keys() == b.keys() and all(a[k] == pytest.approx(b[k], rel=1e-5, abs=1e-9) for k in a)


def test_status_says_where_each_run_stands_and_runs_nothing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """--status reads the store alone: a record (its commit and CPU), a training part-way (its
    checkpoint's epoch), one trained but not evaluated, one a sweep holds now (its claim's lock)."""
    import torch

    from bench.core.progress import PENDING, RECORDED, RUNNING, STARTED, TRAINED, run_states
    from bench.core.runner import model_dir
    from bench.core.work import sweep_hours, sweep_work
    from s2contact.train.trainer import CHECKPOINT

    exp, profile, epochs = get_experiment("ho3d"), SWEEP_PROFILES["smoke"], 3
    overrides = {"train.epochs": epochs}
    specs, store = {s.name: s for s in exp.specs(profile, 1, overrides)}, RunStore(tmp_path / "runs")
    sweep_work([exp], profile, 1, overrides)  # the worlds the estimate reads, generated as a first sweep would (any test order)

    def checkpoint(name: str, done: int) -> None:
        folder = model_dir(tmp_path, specs[name])
        folder.mkdir(parents=True, exist_ok=True)
        torch.save({"model": {"w": torch.zeros(1)}, "optimizer": {}, "epoch": done - 1, "config": {}, "history": []}, folder / CHECKPOINT)

    checkpoint("ContactOpt", 1)
    checkpoint("GCN-Contact w/o semi", epochs)  # S2Contact's pre-trained network too
    oracle = next(n for n in specs if "oracle" in n)
    store.write(specs[oracle], {"ho3d_joint_mm": 1.0}, {"total_s": 1.0})
    with store.claim(specs["S2Contact"]):  # a sweep's claim on S2Contact, as a worker holds it
        states = {s.name: (s.state, s.detail) for s in run_states(exp, profile, 1, tmp_path, overrides)}
        assert sweep.main(["ho3d", f"train.epochs={epochs}", "--profile", "smoke", "--out", str(tmp_path), "--status"]) == 0
    assert states["ContactOpt"] == (STARTED, f"supervised 1/{epochs} epochs")
    assert states["GCN-Contact w/o semi"] == (TRAINED, f"supervised {epochs}/{epochs} epochs")
    assert states["S2Contact"] == (RUNNING, f"supervised {epochs}/{epochs} epochs, semi-supervised not started")
    assert states[oracle][0] == RECORDED and " on " in states[oracle][1]
    printed = capsys.readouterr().out.splitlines()
    assert printed[0].startswith("ho3d: 1/4 recorded (1 at ") and printed[-2] == "in all: 1/4 recorded; 1 running, 1 trained, 1 started"
    units = tmp_path / "power" / "smoke" / "units.csv"
    assert printed[-1].startswith(f"time left: no estimate ({units} holds no unit costs; python -m bench.studies.power")
    units.parent.mkdir(parents=True)
    units.write_text("unit,seconds,cpu,device,commit\ntrain step gcn_contact,3600,AMD EPYC,cpu,abc\n")
    assert sweep.main(["ho3d", f"train.epochs={epochs}", "--profile", "smoke", "--out", str(tmp_path), "--status"]) == 0
    assert capsys.readouterr().out.splitlines()[-1] == f"time left: no estimate ({units} has no unit 'train step pointnet2')"
    names = ["train step", "val sample"]
    rows = [f"{u} {b},1" for u in names for b in ("pointnet2", "gcn_contact")] + ["label frame,1", "semi step,1", "eval sample ho3d,1"]
    units.write_text("unit,seconds,cpu,device,commit\n" + "".join(f"{r},AMD EPYC,cpu,abc\n" for r in rows))
    assert sweep.main(["ho3d", f"train.epochs={epochs}", "--profile", "smoke", "--out", str(tmp_path), "--status"]) == 0
    hours = sweep_hours(sweep_work([exp], profile, 1, overrides, left_in=tmp_path), dict.fromkeys((r.split(",")[0] for r in rows), 1.0))
    line = capsys.readouterr().out.splitlines()[-1]
    assert line.startswith(f"time left: about {hours:.1f} h of work (training ") and f"of {units} (abc on AMD EPYC)" in line
    assert f"  started  ContactOpt seed 0: supervised 1/{epochs} epochs" in printed
    assert not (tmp_path / "table2_ho3d.csv").exists() and PENDING not in {s for s, _ in states.values()}


def test_experiments_run_in_one_pool_and_each_table_comes_when_its_runs_are_in(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Table 4b's and 4c's missing runs go to the executor in one call, in the grids' order; 4b's
    table is written as its last run is recorded, before any run of 4c, and an experiment with
    nothing to run has its table at once."""
    profile = SWEEP_PROFILES["smoke"]
    d, combined = get_experiment("ablation_d"), get_experiment("ablation_combined")
    store = RunStore(tmp_path / "runs")
    first = d.specs(profile, 1)[0]
    store.write(first, {"contactpose_joint_unaligned_mm": 5.0}, {"total_s": 1.0})
    calls, seen = [], []

    def fake_run_specs(name, specs, out, device, cfg, report=None, recorded=None) -> None:
        calls.append([s.run_id for s in specs])
        for s in specs:
            store.write(s, {"contactpose_joint_unaligned_mm": 5.0}, {"total_s": 1.0})
            recorded(s)
            seen.append((s.experiment, (out / "table4b_ablation_d.csv").exists(), (out / "table4c_ablation_combined.csv").exists()))

    monkeypatch.setattr(sweep, "run_specs", fake_run_specs)
    sweep.run_experiments([d, combined], profile, 1, tmp_path, "cpu", False)
    assert calls == [[s.run_id for s in d.specs(profile, 1)[1:] + combined.specs(profile, 1)]]
    n = len(d.specs(profile, 1)) - 1
    assert [t4b for _, t4b, _ in seen] == [False] * (n - 1) + [True] * (len(seen) - n + 1)
    assert [t4c for _, _, t4c in seen] == [False] * (len(seen) - 1) + [True]
    (tmp_path / "table4b_ablation_d.csv").unlink()
    sweep.run_experiments([d], profile, 1, tmp_path, "cpu", False)  # every run recorded: the table alone
    assert calls[1] == [] and (tmp_path / "table4b_ablation_d.csv").is_file()


def _fails_on_seed_1(spec, out, *args) -> str:
    if spec.seed == 1:
        raise RuntimeError("seed 1 broke")
    RunStore(Path(out) / "runs").write(spec, {"ho3d_joint_mm": 1.0}, {"total_s": 1.0})
    return spec.run_id


def test_a_failed_run_in_a_pool_starts_nothing_more_and_keeps_what_finished(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """One worker, runs in order: seed 0 records, seed 1 fails, seeds 2 and 3 never start; the error is raised."""
    from bench.core import executors

    monkeypatch.setattr(executors, "run_and_record", _fails_on_seed_1)
    specs = get_experiment("ho3d").specs(SWEEP_PROFILES["smoke"], 4)
    oracle = [s for s in specs if s.config.backbone is None]
    told: list[str] = []
    with pytest.raises(RuntimeError, match="seed 1 broke"):
        executors.run_specs(
            "process", oracle, tmp_path, "cpu", executors.ExecutorConfig(workers=1), told.append, lambda s: told.append(s.run_id)
        )
    store = RunStore(tmp_path / "runs")
    assert [store.has(s) for s in oracle] == [True, False, False, False]
    assert told[1:] == [
        "ground-truth contact (oracle) seed 0: recorded",
        oracle[0].run_id,
        "ground-truth contact (oracle) seed 1 failed: the runs in flight finish, no other starts",
    ]
