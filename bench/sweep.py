"""``python -m bench.sweep NAME [--profile smoke|quick|paper] [--seeds N] [--device auto|cpu|cuda]
[--force] [--out results/]``, or ``--list``; ``NAME = all`` runs every experiment, then the cost
table (`bench.cost`), the figures (`bench.plots`) and the claims report (`bench.claims`).

Runs the experiment's grid, one run record per (variant, seed) in ``<out>/runs/`` written
atomically; a rerun skips recorded runs and only rebuilds the table, ``--force`` reruns them. A
sweep killed at any moment loses at most the run in flight. Then writes ``<out>/<table>.csv`` and
``.tex`` from the records alone and prints the table.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from s2contact.device import resolve_device
from s2contact.runtime import tune_allocator

from . import claims, cost, plots
from .experiments import EXPERIMENTS, PROFILES, Experiment, SweepProfile, get_experiment
from .report import text_table, write_experiment_table
from .runner import execute
from .store import RunStore


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.sweep", description="Run an experiment of the S2Contact paper and write its table.")
    ap.add_argument("name", nargs="?", help="experiment (see --list), or all")
    ap.add_argument("--list", action="store_true", help="list the experiments, one line each")
    ap.add_argument("--profile", default="quick", choices=sorted(PROFILES))
    ap.add_argument("--seeds", type=int, default=1, help="seeds 0 .. N-1 per variant")
    ap.add_argument("--device", default="auto", help="auto | cpu | cuda")
    ap.add_argument("--force", action="store_true", help="rerun runs that are already recorded")
    ap.add_argument("--out", type=Path, default=Path("results"))
    args = ap.parse_args(argv)
    if args.list:
        for exp in EXPERIMENTS.values():
            print(f"{exp.name:<20} {exp.summary}")
        print(f"{'all':<20} every experiment above, then python -m bench.cost, bench.plots and bench.claims")
        return 0
    if not args.name:
        ap.error("give an experiment NAME or --list")
    try:
        experiments = list(EXPERIMENTS.values()) if args.name == "all" else [get_experiment(args.name)]
    except KeyError as err:
        ap.error(str(err.args[0]))
    if args.seeds < 1:
        ap.error("--seeds must be at least 1")
    device = resolve_device(args.device)
    print(f"allocator: {tune_allocator()}; device: {device}")
    profile = PROFILES[args.profile]
    for exp in experiments:
        run_experiment(exp, profile, args.seeds, args.out, device, args.force)
    if args.name == "all":
        cost.main(["--out", str(args.out), "--device", args.device])
        for path in plots.write_figures(args.out, profile, args.seeds):
            print(f"wrote {path}")
        claims.main(["--profile", args.profile, "--seeds", str(args.seeds), "--out", str(args.out)])
    return 0


def run_experiment(exp: Experiment, profile: SweepProfile, seeds: int, out: Path, device: object, force: bool) -> None:
    """Run `exp`'s missing runs (all with `force`), then write and print its table."""
    store = RunStore(out / "runs")
    specs = exp.specs(profile, seeds)
    for i, spec in enumerate(specs, 1):
        if force:
            store.remove(spec)
        if store.has(spec):
            print(f"[{i}/{len(specs)}] {spec.name} seed {spec.seed}: recorded, skipped")
            continue
        print(f"[{i}/{len(specs)}] {spec.name} seed {spec.seed}: running", flush=True)
        t0 = time.perf_counter()
        metrics, timings, extra = execute(spec, out, device)
        timings["total_s"] = time.perf_counter() - t0
        store.write(spec, metrics, timings, extra)
    df, csv, tex = write_experiment_table(exp, profile, seeds, store, out)
    print(text_table(exp, df))
    print(f"wrote {csv} and {tex}")


if __name__ == "__main__":
    sys.exit(main())
