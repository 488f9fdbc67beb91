"""bench.cost.table and bench.cost.counting: counting conventions on analytic cases, the CLI's outputs and printed claim verdicts."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import pandas as pd
import pytest
import torch
from torch import nn

from backbones import build_contact_model
from bench.core import machine
from bench.core.store import git_commit, short_commit
from bench.cost import table as cost
from bench.cost.counting import MemoryAccessCounter, Workload, ceiling_share, count_flops, count_memory_access, peak_memory
from bench.report import claims as paper_claims
from bench.report.claims.cost import MAC_FLAT_TOLERANCE
from s2contact.util.device import resolve_device
from s2contact.util.io import read_csv_checked, write_bytes_atomic, write_dir_atomic, write_text_atomic
from s2contact.util.runtime import cpu_kernels

SMALL = Workload(batch=2, hand_points=50, object_points=100)


class _OpsModel(nn.Module):
    """Uses each op fvcore skips by default, with sizes whose counts are known in closed form."""

    def forward(self, pos: torch.Tensor, feat: torch.Tensor) -> torch.Tensor:
        d = torch.baddbmm(pos.new_zeros(1), pos, pos.transpose(1, 2))  # B·N·N·3 multiply-adds
        idx = d.topk(4, dim=-1).indices  # B·N·N compared
        g = feat.reshape(-1, feat.shape[-1]).index_select(0, idx.reshape(-1))  # B·N·4·F gathered
        acc = g.new_zeros(feat.shape[1], feat.shape[-1]).index_add(0, idx.reshape(-1) % feat.shape[1], g)
        return g.amax(dim=0) + acc.sum(0)  # amax: B·N·4·F compared; index_add: B·N·4·F sources


def test_flop_handlers_count_the_skipped_ops() -> None:
    B, N, F = 2, 30, 5
    total, by_op = count_flops(_OpsModel(), torch.rand(B, N, 3), torch.rand(B, N, F))
    assert by_op["baddbmm"] == B * N * N * 3
    assert by_op["topk"] == B * N * N
    assert by_op["index_select"] == B * N * 4 * F
    assert by_op["amax"] == B * N * 4 * F
    assert by_op["index_add"] == B * N * 4 * F
    assert total == sum(by_op.values())


def test_flops_are_linear_in_batch() -> None:
    """`measure_case` counts at batch 1 and scales: valid only if every counted op is per sample."""
    model = build_contact_model("gcn_contact")
    one, _ = count_flops(model, *SMALL.inputs(batch=1))
    three, _ = count_flops(model, *SMALL.inputs(batch=3))
    assert three == 3 * one


@pytest.mark.usefixtures("sweep_cache")
def test_world_inputs_are_the_worlds_test_samples() -> None:
    """``source="world"``: the embedded world's first test samples as the network sees them (hand
    first, contact frame), the same on every call, and the same network inputs a sweep batch of
    those samples gives; shapes the world cannot fill are refused by name."""
    from s2contact.data.batch import BatchConfig, make_batch
    from s2contact.data.registry import build_dataset

    work = Workload(batch=3, object_points=64, source="world", world_profile="smoke")  # the quick world's mechanics, smaller
    pos, feat = work.inputs()
    assert pos.shape == (3, 778 + 64, 3) and feat.shape == (3, 778 + 64, 25)
    again = work.inputs()
    assert torch.equal(pos, again[0]) and torch.equal(feat, again[1])
    ds = build_dataset("synth_perturbed_contactpose", "test", profile="smoke")
    want = make_batch([ds[i % len(ds)] for i in range(3)], BatchConfig(obj_points=64), torch.Generator().manual_seed(0))
    assert torch.equal(pos, want.pos) and torch.equal(feat, want.feat)
    with pytest.raises(ValueError, match="hand_points=50"):
        Workload(hand_points=50, source="world")
    with pytest.raises(ValueError, match="source must be one of"):
        Workload(source="real")  # type: ignore[arg-type]


def test_memory_access_of_a_linear_layer() -> None:
    """y = x Wᵀ + b reads x, W, b and writes y; the reshape views around it cost nothing."""
    lin = nn.Linear(8, 16)
    x = torch.rand(4, 3, 8)
    with torch.no_grad(), MemoryAccessCounter() as counter:
        lin(x.view(12, 8)).view(4, 3, 16)
    expected = 4 * (12 * 8 + 16 * 8 + 16 + 12 * 16)
    assert counter.total == expected


def test_memory_access_grows_with_batch_and_is_deterministic() -> None:
    a = count_memory_access("dgcnn", {}, SMALL)
    assert a == count_memory_access("dgcnn", {}, SMALL)
    assert count_memory_access("dgcnn", {}, Workload(batch=4, hand_points=50, object_points=100)) > 1.9 * a


def test_peak_memory_orders_and_includes_parameters() -> None:
    params = sum(p.numel() for p in build_contact_model("gcn_contact").parameters()) * 4
    fwd = peak_memory("gcn_contact", {}, SMALL, train=False)
    train = peak_memory("gcn_contact", {}, SMALL, train=True)
    assert params < fwd < train
    big = peak_memory("gcn_contact", {}, Workload(batch=8, hand_points=50, object_points=100), train=True)
    assert big - params > 3 * (train - params)  # activations scale with the batch


def test_cli_writes_tables(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = [
        "--backbones",
        "pointnet2,gcn_contact,dgcnn",
        "--batch",
        "2",
        "--hand-points",
        "50",
        "--object-points",
        "100",
        "--repeats",
        "0",
        "--out",
        str(tmp_path),
    ]
    assert cost.main(argv) == 0
    df = read_csv_checked(tmp_path / "cost.csv")
    assert list(df["model"]) == ["pointnet2", "gcn_contact", "dgcnn"]
    assert list(df["params"]) == [1_424_138, 587_658, 530_442]
    assert set(df["inputs"]) == {"random"}
    assert df.loc[df["model"] == "pointnet2", "params_x"].item() == 1.0
    commit = short_commit(git_commit())
    assert set(df["commit"]) == {commit}  # every file names the command and commit that made it
    tex = (tmp_path / "cost.tex").read_text()
    assert tex.splitlines()[0] == f"% python -m bench.cost {' '.join(argv)}; commit {commit}"
    assert r"\toprule" in tex and r"\bottomrule" in tex and "\nGCN-Contact & " in tex and "gcn" not in tex.partition("\n")[2]
    by_d = pd.read_csv(tmp_path / paper_claims.MAC_BY_D)
    assert list(by_d["d"]) == list(cost.SWEEP_VALUES["d"]) and set(by_d["form"]) == {"default"}
    assert set(by_d["backbone"]) == {"gcn_contact"} and set(by_d["batch"]) == {2} and set(by_d["commit"]) == {commit}
    assert not (tmp_path / "cost_claims.csv").exists()
    # the verdicts of COST_CLAIMS on the table just measured, one line each, through bench.report.claims' evaluator
    out = capsys.readouterr().out
    verdicts = paper_claims.evaluate_cost_claims(pd.read_csv(tmp_path / "cost.csv"), by_d)
    lines = [line for line in out.splitlines() if line.startswith("  [")]
    assert len(lines) == len(paper_claims.COST_CLAIMS) and "Paper cost claims (bench.report.claims.COST_CLAIMS)" in out
    for line, v in zip(lines, verdicts.itertuples(), strict=True):
        assert line.startswith(f"  [{v.status}] {v.key} (line {v.line}): {v.claim}: ")
    status = dict(zip(verdicts["key"], verdicts["status"], strict=True))
    flat = by_d["mac_gb"].max() / by_d["mac_gb"].min() <= 1 + MAC_FLAT_TOLERANCE  # the counts are deterministic: so is this
    assert status["cost-params-2.4x"] == "holds" and status["cost-mac-flat-d"] == ("holds" if flat else "contradicted")
    assert status["cost-efficient"] == "not testable"  # no latency at --repeats 0
    assert status["cost-memory-dgcnn:peak_train_mib:reference"] == "not testable"  # no reference rows


def _edge_conv_macs_gap(points: int, convs: list[tuple[int, int, int]]) -> int:
    """Multiply-adds the reference EdgeConv does beyond the factorised one, per sample, for each
    (C, C1, K): its first Linear on N·K messages of 2C against two per-point Linears of C, and
    a gather of C instead of C1 channels per edge (fvcore counts elementwise ops as zero)."""
    return sum(points * k * 2 * c * c1 - 2 * points * c * c1 + points * k * (c - c1) for c, c1, k in convs)


def test_cli_reference_rows(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """--impl default,reference: a reference row beside each backbone that has one, with the same
    parameters, exactly the extra multiply-adds of its unfactorised edge layers, more memory, and
    the GCN-Contact / DGCNN claims testable on both forms."""
    argv = ["--backbones", "pointnet2,dgcnn,gcn_contact", "--impl", "default,reference", "--batch", "2"]
    argv += ["--hand-points", "50", "--object-points", "100", "--repeats", "0", "--out", str(tmp_path)]
    assert cost.main(argv) == 0
    df = pd.read_csv(tmp_path / "cost.csv").set_index("model")
    assert list(df.index) == ["pointnet2", "dgcnn", "dgcnn (reference)", "gcn_contact", "gcn_contact (reference)"]
    assert df.loc["dgcnn (reference)", "config"] == "impl=reference" and pd.isna(df.loc["dgcnn", "config"])
    N = SMALL.points
    gaps = {
        "dgcnn": _edge_conv_macs_gap(N, [(28, 64, 15), (64, 64, 15), (64, 64, 15)]),
        "gcn_contact": _edge_conv_macs_gap(N, [(3, 64, 10), (3, 64, 10), (25, 64, 10), (25, 64, 10)]),
    }
    for name, gap in gaps.items():
        ref, default = df.loc[f"{name} (reference)"], df.loc[name]
        assert ref["params"] == default["params"]
        assert ref["gmacs"] * 1e9 == pytest.approx(default["gmacs"] * 1e9 + 2 * gap, abs=1)
        assert ref["peak_train_mib"] > default["peak_train_mib"] and ref["mac_gb"] > default["mac_gb"]
    by_d = pd.read_csv(tmp_path / paper_claims.MAC_BY_D)
    assert list(by_d["form"]) == ["default"] * len(cost.SWEEP_VALUES["d"]) + ["reference"] * len(cost.SWEEP_VALUES["d"])
    out = capsys.readouterr().out
    assert "dgcnn (reference)" in out and "GCN-Contact (reference) memory access (GB) by d" in out
    # every GCN-Contact / DGCNN claim is testable on both forms; the reference claims read the reference rows
    verdicts = paper_claims.evaluate_cost_claims(pd.read_csv(tmp_path / "cost.csv"), by_d).set_index("key")
    for key in ("cost-memory-dgcnn:peak_train_mib", "cost-dgcnn-efficient:gmacs", "cost-mac-flat-d"):
        assert verdicts.at[key, "status"] != "not testable" and verdicts.at[key + ":reference", "status"] != "not testable"
        assert f"[{verdicts.at[key + ':reference', 'status']}] {key}:reference (line" in out
    for key, form in (("cost-memory-dgcnn:peak_train_mib", "dgcnn"), ("cost-memory-dgcnn:peak_train_mib:reference", "dgcnn (reference)")):
        gcn = form.replace("dgcnn", "gcn_contact")
        assert verdicts.at[key, "effect"] == df.loc[form, "peak_train_mib"] / df.loc[gcn, "peak_train_mib"]


def test_cli_rejects_unknown_impl(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_:
        cost.main(["--impl", "default,fast", "--repeats", "0", "--out", str(tmp_path)])
    assert exit_.value.code == 2 and "--impl: unknown form(s) fast; choose from default, reference" in capsys.readouterr().err


def test_cli_sweep_d(tmp_path: Path) -> None:
    argv = ["--sweep", "d", "--batch", "1", "--hand-points", "50", "--object-points", "100", "--repeats", "0", "--out", str(tmp_path)]
    assert cost.main(argv) == 0
    df = pd.read_csv(tmp_path / "cost_sweep_d.csv")
    assert list(df["config"]) == [f"d={d}" for d in cost.SWEEP_VALUES["d"]]
    assert df["params"].nunique() == 1


def test_cli_sweep_d_both_forms(tmp_path: Path) -> None:
    """--impl applies to the sweep too: each d once per form, the reference rows costing more."""
    argv = ["--sweep", "d", "--impl", "default,reference", "--batch", "1", "--hand-points", "50", "--object-points", "100"]
    assert cost.main([*argv, "--repeats", "0", "--out", str(tmp_path)]) == 0
    df = pd.read_csv(tmp_path / "cost_sweep_d.csv")
    ds = cost.SWEEP_VALUES["d"]
    assert list(df["config"]) == [f"d={d}" for d in ds] + [f"impl=reference,d={d}" for d in ds]
    assert list(df["model"])[len(ds)] == "gcn_contact (reference) d=1"
    default, reference = df.iloc[: len(ds)], df.iloc[len(ds) :]
    assert (reference["gmacs"].to_numpy() > default["gmacs"].to_numpy()).all()


def test_cli_rejects_unknown_backbone(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_:
        cost.main(["--backbones", "nope", "--repeats", "0", "--out", str(tmp_path)])
    assert exit_.value.code == 2 and "unknown backbone(s) nope" in capsys.readouterr().err
    assert not (tmp_path / "cost.csv").exists()


def test_write_text_atomic_leaves_no_partial_file(tmp_path: Path) -> None:
    target = tmp_path / "t.csv"
    write_text_atomic(target, "old")

    with pytest.raises(TypeError):
        write_bytes_atomic(target, 123)  # type: ignore[arg-type]  (fails inside the write)
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["t.csv"]
    assert target.stat().st_mode & 0o044 == 0o044  # readable by group and others, unlike mkstemp's 0600


def test_a_commit_that_reads_as_a_number_stays_text(tmp_path: Path) -> None:
    """Commits such as 33501e513373 (digits, one e, digits) are floats to pandas (inf); the project's
    reader keeps them, and the commits lists the tables write, as text."""
    path = tmp_path / "t.csv"
    write_text_atomic(path, "model,commit,commits,params\nx,33501e513373,1234e56 33501e513373,5\n")
    df = read_csv_checked(path, ("commit",))
    assert df["commit"].tolist() == ["33501e513373"] and df["commits"].tolist() == ["1234e56 33501e513373"]
    assert df["params"].tolist() == [5]  # other columns keep their inferred types


def test_write_dir_atomic_replaces_a_folder_whole(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The new folder replaces the old one whole and leaves no sibling; when the last rename fails,
    the old folder is back under its name, complete, and the new one's temporary is gone; a link
    where the folder was is replaced, and what it pointed to kept."""
    import os

    root = tmp_path / "world"
    for contents in ("old", "new"):
        with write_dir_atomic(root) as tmp:
            (tmp / f"{contents}.txt").write_text(contents)
    assert [p.name for p in tmp_path.iterdir()] == ["world"] and [p.name for p in root.iterdir()] == ["new.txt"]
    replace = os.replace

    def new_one_fails(src: str | os.PathLike[str], dst: str | os.PathLike[str]) -> None:
        if Path(dst) == root and not Path(src).name.startswith(".world.tmp-old-") and Path(src).name.startswith(".world.tmp-"):
            raise OSError("disk")
        replace(src, dst)

    monkeypatch.setattr(os, "replace", new_one_fails)
    with pytest.raises(OSError, match="disk"), write_dir_atomic(root) as tmp:
        (tmp / "newer.txt").write_text("newer")
    assert [p.name for p in tmp_path.iterdir()] == ["world"] and [p.name for p in root.iterdir()] == ["new.txt"]

    # a link where the folder was: the new folder takes its name and the link goes, not what it points to
    monkeypatch.setattr(os, "replace", replace)
    target = tmp_path / "elsewhere"
    target.mkdir()
    (target / "keep.txt").write_text("keep")
    shutil.rmtree(root)
    root.symlink_to(target)
    with write_dir_atomic(root) as tmp:
        (tmp / "fresh.txt").write_text("fresh")
    assert not root.is_symlink() and [p.name for p in root.iterdir()] == ["fresh.txt"] and (target / "keep.txt").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["elsewhere", "world"]


def test_resolve_device() -> None:
    assert resolve_device("cpu").type == "cpu"
    assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    with pytest.raises(ValueError, match="device must be one of"):
        resolve_device("tpu")
    if not torch.cuda.is_available():
        with pytest.raises(RuntimeError, match="no CUDA device"):
            resolve_device("cuda")


def test_theoretical_peak_is_units_lanes_two_clock_threads() -> None:
    assert machine.CPUPeak("AVX512", 16, 2, 2.5, "test", 2).gflops == 2 * 16 * 2 * 2.5 * 2
    assert math.isnan(machine.CPUPeak("AVX512", 16, 2, None, "unknown", 2).gflops)
    assert math.isnan(machine.CPUPeak("DEFAULT", None, None, 2.5, "test", 2).gflops)
    here = machine.cpu_peak(3)
    assert here.isa == machine.kernel_isa() and here.threads == 3


def test_the_peak_is_at_the_level_the_kernels_are_held_at(monkeypatch: pytest.MonkeyPatch) -> None:
    """An AVX-512 CPU with its kernels held at AVX2 has AVX2's peak (8 lanes); the lower level wins."""
    for cpu, kernels, want in [
        ("AVX512", "AVX2", "AVX2"),
        ("AVX512", "AVX512", "AVX512"),
        ("AVX2", "AVX2", "AVX2"),
        ("AVX2", "DEFAULT", "DEFAULT"),
    ]:
        monkeypatch.setattr(machine, "cpu_isa", lambda cpu=cpu: cpu)
        monkeypatch.setattr(machine, "torch_kernels", lambda kernels=kernels: kernels)
        assert machine.kernel_isa() == want
        assert machine.cpu_peak(2).lanes == machine.ISA_FMA.get(want, (None, None))[0]


def test_clock_comes_from_cpufreq_then_cpuinfo_else_unknown(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    freq, info = tmp_path / "cpuinfo_max_freq", tmp_path / "cpuinfo"
    monkeypatch.setattr(machine, "MAX_FREQ", freq)
    monkeypatch.setattr(machine._kernels, "CPUINFO", info)
    assert machine.cpu_ghz() == (None, "unknown")
    info.write_text("model name\t: Test CPU\ncpu MHz\t\t: 2600.000\n")
    assert machine.cpu_ghz() == (2.6, "/proc/cpuinfo cpu MHz") and machine.cpu_model() == "Test CPU"
    freq.write_text("3500000\n")  # kHz
    assert machine.cpu_ghz() == (3.5, "cpufreq cpuinfo_max_freq")


def test_no_share_above_the_ceiling() -> None:
    assert ceiling_share(50.0, 100.0) == (0.5, "")
    share, note = ceiling_share(150.0, 100.0)
    assert math.isnan(share) and "beat the GEMM ceiling 100.0: no share reported" in note
    share, note = ceiling_share(50.0, 100.0, peak=80.0)
    assert share == 0.5 and "above the theoretical peak 80.0" in note


def test_the_cost_caption_carries_the_measurements_notes() -> None:
    above = "GEMM ceiling 171.4 GFLOP/s above the theoretical peak 156.5: the peak's figures are wrong"
    beat = "forward 90.0 GFLOP/s beat the GEMM ceiling 80.0: no share reported"
    df = pd.DataFrame({"model": ["pointnet2", "gcn_contact", "dgcnn"], "ceiling_note": [above, f"{beat}; {above}", float("nan")]})
    notes = cost.ceiling_notes(df)
    assert notes == [above, f"GCN-Contact: {beat}"]  # once each, a model's own note under its paper name
    caption = cost.cost_caption("batch 64", 5, notes)
    assert caption.endswith(f"in bold. Note: {above}. Note: GCN-Contact: {beat}.")
    assert cost.ceiling_notes(df.drop(columns="ceiling_note")) == [] and cost.cost_caption("x", 0).endswith("in bold.")


def test_timed_row_names_its_machine_and_ceiling(tmp_path: Path) -> None:
    """Smoke-size timings: every model timed in turn, `--repeats` rounds in one process, each repeat
    written to `TIMINGS` and the median into cost.csv (no wall-clock assertion)."""
    argv = ["--backbones", "pointnet,gcn_contact", "--batch", "1", "--hand-points", "50", "--object-points", "100"]
    assert cost.main([*argv, "--repeats", "2", "--out", str(tmp_path)]) == 0
    df = pd.read_csv(tmp_path / "cost.csv").set_index("model")
    row = df.loc["pointnet"]
    assert row["cpu_isa"] == machine.cpu_isa() and row["threads"] == torch.get_num_threads()
    assert row["cpu_kernels"] == cpu_kernels()  # the level the libraries run at
    assert row["cpu_model"] == machine.cpu_model() and row["cpu_ghz_source"] == machine.cpu_ghz()[1]
    assert math.isfinite(row["gemm_gflops_ceiling"]) and row["gemm_gflops_ceiling"] > 0 and row["repeats"] == 2
    # a share of the ceiling, or none where a loaded machine's forward beat the ceiling (and the note says so)
    assert 0 < row["gemm_fraction"] <= 1 or (math.isnan(row["gemm_fraction"]) and "beat the GEMM ceiling" in row["ceiling_note"])
    timings = pd.read_csv(tmp_path / paper_claims.TIMINGS)
    assert list(zip(timings["model"], timings["repeat"])) == [("pointnet", 0), ("pointnet", 1), ("gcn_contact", 0), ("gcn_contact", 1)]
    for model, runs in timings.groupby("model"):
        assert df.at[model, "forward_ms"] == pytest.approx(runs["forward_ms"].median())
        assert df.at[model, "train_ms"] == pytest.approx(runs["train_ms"].median())
    assert df["gemm_gflops_ceiling"].nunique() == 1  # one ceiling around the interleaved timings
