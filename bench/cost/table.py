"""``python -m bench.cost``: parameters, FLOPs, memory access, peak memory and latency per backbone.

Writes ``cost.csv`` / ``cost.tex`` and ``cost_mac_by_d.csv`` (GCN-Contact's memory access across d, per
form) under ``--out``, prints the table with ratios against the PointNet++ baseline, and prints the
verdicts of the paper's cost claims (`bench.report.claims.COST_CLAIMS`, their one definition) on what it measured.
``--sweep k|d`` reports GCN-Contact across K or d instead (``cost_sweep_k.*`` / ``cost_sweep_d.*``).
``--impl default,reference`` adds rows (and sweep rows) for the backbones that have a reference form (DGCNN and
GCN-Contact computed as the public code does: dense distance matrices, concatenated edge messages;
`backbones.layers.EdgeConv`), labelled ``<name> (reference)``, which the GCN-Contact / DGCNN claims'
reference forms read: as the authors' code ran.
See `bench.cost.counting` for what each number counts.
"""

from __future__ import annotations

import argparse
import logging
import math
import shlex
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd
import torch

from backbones import build_contact_model, get_backbone_spec, list_backbones
from backbones.layers import IMPLS
from bench.core.cli import backbone_names, shared_parser
from bench.core.machine import cpu_isa, cpu_model, cpu_peak
from bench.core.store import USER_DIR, git_commit, short_commit
from bench.cost.counting import (
    Workload,
    ceiling_share,
    count_flops,
    count_memory_access,
    gemm_gflops,
    interleaved_latency,
    peak_memory,
)
from bench.cost.latex import BLOCKS, cost_latex
from bench.report.claims import FORMS, MAC_BY_D, NOT_TESTABLE, TIMINGS, evaluate_cost_claims
from bench.report.names import model_name
from bench.report.tables import write_table
from s2contact.util.cli import non_negative_int, parse_with_plugins, refuses, writable_dir
from s2contact.util.device import resolve_device
from s2contact.util.io import write_text_atomic
from s2contact.util.logs import progress
from s2contact.util.runtime import cpu_kernels, openmp_spin, tune_allocator

BASELINE = "pointnet2"
SWEEP_VALUES: dict[str, tuple[int, ...]] = {"k": (5, 10, 15, 20, 25), "d": (1, 2, 4, 6, 8)}
MiB = 2**20


log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CostCase:
    """One row: a label, a registered backbone and its config overrides."""

    label: str
    backbone: str
    cfg: dict[str, Any]


def machine_columns(device: torch.device) -> dict[str, Any]:
    """What the latency and its ceiling ran on: CPU, its vector ISA, threads, theoretical fp32 peak
    (at the ISA the kernels may use, `kernel_isa`)."""
    peak = cpu_peak(torch.get_num_threads())
    cols: dict[str, Any] = {
        "device": str(device),
        "cpu_model": cpu_model(),
        "cpu_isa": cpu_isa(),
        "threads": peak.threads,
        "cpu_ghz": peak.ghz,
        "cpu_ghz_source": peak.ghz_source,
        "peak_gflops": peak.gflops if device.type == "cpu" else math.nan,
    }
    if device.type == "cuda":
        cols["device"] = f"{device} ({torch.cuda.get_device_name(device)})"
    return cols


def count_case(case: CostCase, work: Workload) -> dict[str, Any]:
    """Every counted cost column of one configuration: exact, and the same on every device."""
    torch.manual_seed(0)
    model = build_contact_model(case.backbone, **case.cfg)
    pos1, feat1 = work.inputs(batch=1)
    macs_one, _ = count_flops(model, pos1, feat1)
    return {
        "model": case.label,
        "backbone": case.backbone,
        "config": ",".join(f"{k}={v}" for k, v in case.cfg.items()),
        "batch": work.batch,
        "points": work.points,
        "inputs": work.source,
        "params": sum(p.numel() for p in model.parameters()),
        "gmacs": macs_one * work.batch / 1e9,  # exact: every counted op is per sample
        "mac_gb": count_memory_access(case.backbone, case.cfg, work) / 1e9,
        "peak_forward_mib": peak_memory(case.backbone, case.cfg, work, train=False) / MiB,
        "peak_train_mib": peak_memory(case.backbone, case.cfg, work, train=True) / MiB,
    }


def time_cases(cases: list[CostCase], rows: list[dict[str, Any]], work: Workload, device: torch.device, repeats: int) -> pd.DataFrame:
    """Time every case `repeats` times, interleaved in this process (`interleaved_latency`), and add the
    latency columns to its row of `rows`: medians, the achieved rate and its share of the GEMM ceiling
    (the better of one taken before and one after all the timings, on the networks' thread count).
    Returns every repeat's times, one row per case and repeat (`TIMINGS`)."""
    machine = machine_columns(device)
    before = gemm_gflops(device, machine["threads"])
    models = {}
    for case in cases:
        torch.manual_seed(0)
        models[case.label] = (build_contact_model(case.backbone, **case.cfg).to(device), *work.inputs(device))
    timed = interleaved_latency(models, repeats=repeats)
    ceiling = max(before, gemm_gflops(device, machine["threads"]))
    for row in rows:
        lat = timed[row["model"]]
        achieved = 2 * row["gmacs"] / lat.median_forward_s
        share, note = ceiling_share(achieved, ceiling, machine["peak_gflops"])
        if note:
            log.warning("%s: %s", row["model"], note)
        row |= machine | {
            "allocator": tune_allocator(),
            "openmp": openmp_spin(),
            "cpu_kernels": cpu_kernels(),
            "repeats": repeats,
            "gemm_gflops_ceiling": ceiling,
            "forward_ms": lat.median_forward_s * 1e3,
            "train_ms": lat.median_train_s * 1e3,
            "gflops": achieved,
            "gemm_fraction": share,
            "ceiling_of_peak": ceiling / machine["peak_gflops"],
            "ceiling_note": note,
        }
        if lat.cuda_peak_forward is not None:
            row |= {"cuda_peak_forward_mib": lat.cuda_peak_forward / MiB, "cuda_peak_train_mib": (lat.cuda_peak_train or 0) / MiB}
    return pd.DataFrame(
        [
            {"model": label, "repeat": r, "forward_ms": f * 1e3, "train_ms": t * 1e3}
            for label, lat in timed.items()
            for r, (f, t) in enumerate(zip(lat.forward_s, lat.train_s, strict=True))
        ],
        columns=["model", "repeat", "forward_ms", "train_ms"],
    )


def form_cfg(impl: str) -> dict[str, str]:
    """Config overrides of form `impl`: none for the default (its rows keep an empty `config`)."""
    return {} if impl == "default" else {"impl": impl}


def cases_for(names: Sequence[str], impls: Sequence[str]) -> list[CostCase]:
    """One row per backbone and form: `impls` for the backbones whose config has `impl`, the
    default form for the others (PointNet, PointNet++ have one form)."""
    cases = []
    for name in names:
        has_impl = "impl" in get_backbone_spec(name).config_keys()
        for impl in impls if has_impl else ("default",):
            cases.append(CostCase(name + FORMS[impl][0], name, form_cfg(impl)))
    return cases


def add_ratios(df: pd.DataFrame, reference: str) -> pd.DataFrame:
    """Columns ``<col>_x``: each row's value over the `reference` row's, for the main cost columns."""
    ref = df.loc[df["model"] == reference]
    if ref.empty:
        return df
    for col in ("params", "gmacs", "mac_gb", "peak_train_mib", "forward_ms", "train_ms"):
        if col in df:
            df[f"{col}_x"] = df[col] / float(ref[col].iloc[0])
    return df


def mac_by_d(impls: Sequence[str], work: Workload) -> pd.DataFrame:
    """GCN-Contact's memory access (GB) at each d of `SWEEP_VALUES` in each form of `impls` at `work`:
    what the claim "constant in d" reads (`MAC_BY_D`). Counted, not timed."""
    rows = [
        {
            "backbone": "gcn_contact",
            "form": impl,
            "d": d,
            "mac_gb": count_memory_access("gcn_contact", {**form_cfg(impl), "d": d}, work) / 1e9,
            "batch": work.batch,
            "points": work.points,
            "inputs": work.source,
        }
        for impl in impls
        for d in SWEEP_VALUES["d"]
    ]
    return pd.DataFrame(rows, columns=["backbone", "form", "d", "mac_gb", "batch", "points", "inputs"])


def cost_caption(setting: str, repeats: int, notes: Sequence[str] = ()) -> str:
    """The cost table's caption: what ran, what each number is, and the measurement's `notes` (a GEMM
    ceiling above the theoretical peak, a share not reported: `counting.ceiling_share`)."""
    return (
        f"Cost per backbone ({setting}). GMACs: fvcore multiply-adds; MAC: bytes every op reads and writes; peak: live "
        "tensors counted by PyTorch's MemTracker on fake tensors (the same on every device: not a device's memory); "
        + (f"times: medians of {repeats} repeats, every model timed in turn in one process; " if repeats > 0 else "")
        + "ratios against PointNet++; the least of each count and time in bold."
        + "".join(f" Note: {n}." for n in notes)
    )


def ceiling_notes(df: pd.DataFrame) -> list[str]:
    """The distinct notes of `df`'s ``ceiling_note`` column (none without timings); a note on one
    model's forward rate names the model."""
    if "ceiling_note" not in df:
        return []
    notes: dict[str, None] = {}
    for model, note in zip(df["model"], df["ceiling_note"], strict=True):
        for part in note.split("; ") if isinstance(note, str) and note else ():
            notes[f"{model_name(model)}: {part}" if part.startswith("forward") else part] = None
    return list(notes)


def print_claims(verdicts: pd.DataFrame) -> None:
    """One line per cost claim: verdict, text, paper line, and the measured value against its test (or why not testable)."""
    print("\nPaper cost claims (bench.report.claims.COST_CLAIMS), measured:")
    for r in verdicts.itertuples():
        shown = r.why if r.status == NOT_TESTABLE else f"{r.effect:.3f} ({r.bound}; {r.why})"
        print(f"  [{r.status}] {r.key} (line {r.line}): {r.claim}: {shown}")


def display_table(df: pd.DataFrame) -> tuple[pd.DataFrame, dict[str, str]]:
    """The model and the LaTeX table's columns (`BLOCKS`) present in `df`, under their group and
    header in one line ("peak (MiB) train"), with their number formats."""
    present = [(key, " ".join(t for t in path if t), fmt) for block in BLOCKS for key, path, fmt, _ in block if key in df]
    view = df[["model", *(c for c, _, _ in present)]].rename(columns={c: h for c, h, _ in present})
    return view, dict((h, f) for _, h, f in present)


def print_table(df: pd.DataFrame) -> None:
    view, formats = display_table(df)
    text = view.copy()
    for col, fmt in formats.items():
        text[col] = [("--" if pd.isna(v) else format(v, fmt)) for v in view[col]]
    print(text.to_string(index=False))


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        prog="python -m bench.cost", description=__doc__.splitlines()[0], parents=[shared_parser("out", "device", "backbones")]
    )
    Workload.add_arguments(p, batch=64)
    p.add_argument("--repeats", type=non_negative_int, default=3, help="timed runs per latency (0: skip latency)")
    p.add_argument("--sweep", choices=sorted(SWEEP_VALUES), help="GCN-Contact across K or d instead")
    p.add_argument(
        "--impl",
        default="default",
        help="comma-separated forms: default (this harness) and/or reference (as the public code computes; DGCNN and GCN-Contact)",
    )
    args = parse_with_plugins(p, argv)
    try:
        args.backbone_names = backbone_names(args.backbones)
    except ValueError as err:
        p.error(str(err))
    args.impls = [n.strip() for n in args.impl.split(",") if n.strip()]
    bad = sorted(set(args.impls) - set(IMPLS)) or ([] if args.impls else [repr(args.impl)])
    if bad:
        p.error(f"--impl: unknown form(s) {', '.join(bad)}; choose from {', '.join(IMPLS)}")
    args.work = Workload.from_args(p, args)
    try:
        writable_dir(args.out)
    except ValueError as err:
        p.error(str(err))
    return args


def measure_cases(cases: list[CostCase], work: Workload, device: torch.device, repeats: int) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The cost table of `cases` (counts; latency where `repeats` > 0) and every repeat's times."""
    rows = [count_case(c, work) for c in progress(cases, desc="cost", unit="model")]
    timings = (
        time_cases(cases, rows, work, device, repeats)
        if repeats > 0
        else pd.DataFrame(columns=["model", "repeat", "forward_ms", "train_ms"])
    )
    return pd.DataFrame(rows), timings


@dataclass(frozen=True)
class CostRun:
    """What one cost measurement writes under `out`: the table of `backbones` (every registered one
    when empty) in the forms `impls`, or with `sweep` GCN-Contact across K or d instead."""

    out: Path = USER_DIR
    device: str = "auto"
    backbones: tuple[str, ...] = ()
    impls: tuple[str, ...] = ("default",)
    work: Workload = Workload()
    repeats: int = 3  # timed runs per latency (0: skip latency)
    sweep: str | None = None

    def command(self) -> str:
        """The `python -m bench.cost` line that makes the same measurement."""
        words = ["--out", str(self.out), "--device", self.device]
        words += ["--backbones", ",".join(self.backbones)] if self.backbones else []
        words += ["--impl", ",".join(self.impls)] if self.impls != ("default",) else []
        words += ["--repeats", str(self.repeats)] if self.repeats != 3 else []
        words += ["--sweep", self.sweep] if self.sweep else []
        return "python -m bench.cost " + shlex.join(words)


@refuses
def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    run = CostRun(args.out, args.device, tuple(args.backbone_names), tuple(args.impls), args.work, args.repeats, args.sweep)
    run_cost(run, f"python -m bench.cost {shlex.join(sys.argv[1:] if argv is None else argv)}")
    return 0


def run_cost(run: CostRun, command: str | None = None) -> list[Path]:
    """Measure `run`, print its table and write it (``cost.csv`` / ``.tex`` and `MAC_BY_D`, or
    ``cost_sweep_<key>``), then print the verdicts of `COST_CLAIMS` on it; `command` is the line
    named in each file (default: `run.command()`). Returns the paths written."""
    commit = short_commit(git_commit())
    made_by = f"% {command or run.command()}; commit {commit}\n"  # first line of each .tex (table_float adds the "% ")
    allocator = tune_allocator()
    device = resolve_device(run.device)
    work = run.work
    header = (
        f"# batch {work.batch}, N = {work.hand_points} + {work.object_points} ({work.source} inputs), "
        f"device {device}, allocator {allocator}, {openmp_spin()}, kernels {cpu_kernels()}"
    )
    if run.repeats > 0:
        m = machine_columns(device)
        peak = f"{m['peak_gflops']:.1f} GFLOP/s" if math.isfinite(m["peak_gflops"]) else "unknown"
        header += f", {m['cpu_model']} ({m['cpu_isa']}, {m['threads']} threads, {m['cpu_ghz_source']}), theoretical fp32 peak {peak}"
    print(header)

    if run.sweep:
        key = run.sweep
        cases = [
            CostCase(f"gcn_contact{FORMS[impl][0]} {key}={v}", "gcn_contact", {**form_cfg(impl), key: v})
            for impl in run.impls
            for v in SWEEP_VALUES[key]
        ]
        df, timings = measure_cases(cases, work, device, run.repeats)
        df = df.assign(commit=commit)
        tex = cost_latex(df, f"GCN-Contact cost across {key.upper()} ({header[2:]}).", f"tab:cost_sweep_{key}", made_by[2:-1])
        paths = [
            *write_table(df, run.out, f"cost_sweep_{key}", tex),
            write_text_atomic(run.out / f"cost_sweep_{key}_timings.csv", timings.to_csv(index=False)),
        ]
        print_table(df)
        log.info("wrote %s", " ".join(map(str, paths)))
        return paths

    names = list(run.backbones) or list_backbones()
    df, timings = measure_cases(cases_for(names, list(run.impls)), work, device, run.repeats)
    df = add_ratios(df, BASELINE).assign(commit=commit)
    by_d = mac_by_d(run.impls if "gcn_contact" in names else (), work).assign(commit=commit)
    tex = cost_latex(df, cost_caption(header[2:], run.repeats, ceiling_notes(df)), "tab:cost", made_by[2:-1])
    paths = [*write_table(df, run.out, "cost", tex)]
    paths.append(write_text_atomic(run.out / MAC_BY_D, by_d.to_csv(index=False)))
    paths.append(write_text_atomic(run.out / TIMINGS, timings.to_csv(index=False)))
    print_table(df)
    for impl, sweep in by_d.groupby("form", sort=False):
        values = ", ".join(f"d={int(r.d)}: {r.mac_gb:.2f}" for r in sweep.itertuples())
        print(f"\nGCN-Contact{FORMS[str(impl)][0]} memory access (GB) by d: {values}")
    print_claims(evaluate_cost_claims(df, by_d, timings))
    log.info("wrote %s", " ".join(map(str, paths)))
    return paths


if __name__ == "__main__":
    raise SystemExit(main())
