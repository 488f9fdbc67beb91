"""``python -m bench.sweep NAME [KEY=VALUE ...] [--data NAME=FOLDER] [--profile smoke|quick|converged|paper]
[--seeds N] [--device auto|cpu|cuda] [--force] [--status] [--out results/] [--executor local|process|ray|slurm ...]
[--import MODULE]``, or ``--list``; ``NAME = all`` runs every experiment, then the cost table
(`bench.cost.table`, measured where ``<out>/cost.csv`` is missing or with ``--force``), the figures
(`bench.report.plots`) and the claims report (`bench.report.claims`). ``KEY=VALUE``
overrides change every run's config (`bench.core.run_config`: ``train.epochs=2 model.k=15``) and with
it the run ids, so overridden runs never mix with default ones; ``--data ho3d=/data/HO3D_v2`` reads a
real dataset in place of its synthetic stand-in (``S2CONTACT_MANO_DIR`` names MANO's folder).

Runs the experiment's grid with an executor (`bench.core.executors`), one run record per (variant,
seed) in ``<out>/runs/`` written atomically by the worker that ran it; a rerun skips recorded runs
and only rebuilds the table, ``--force`` reruns them. A sweep killed at any moment loses at most
the run in flight; ``--status`` says where a sweep stands (`bench.core.progress`). Then writes
``<out>/<table>.csv`` and ``.tex`` from the records alone and prints the table.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import uuid
from dataclasses import replace
from datetime import UTC, datetime
from pathlib import Path

from bench.core.cli import shared_parser
from bench.core.executors import EXECUTORS, ExecutorConfig, check_executor, run_specs
from bench.core.experiments import EXPERIMENTS, SWEEP_PROFILES, Experiment, SweepProfile, get_experiment
from bench.core.progress import run_states, status_lines, time_left
from bench.core.run_config import add_run_arguments, check_real_data, run_overrides
from bench.core.store import REFERENCE_DIR, RunSpec, RunStore
from bench.report.experiment import TERMINAL_WIDTH, Overrides, compute_summary, text_table, write_experiment_table
from s2contact.data.generate import cache_root
from s2contact.util.cli import HelpFormatter, bounded_int, non_negative_int, parse_with_plugins, positive_int, refuses, writable_dir
from s2contact.util.device import resolve_device
from s2contact.util.io import read_csv_checked
from s2contact.util.runtime import cpu_kernels, openmp_spin, tune_allocator
from s2contact.util.safe_pickle import LoaderError

log = logging.getLogger(__name__)


EXAMPLES = """examples:
  python -m bench.sweep ablation_k                          # Table 4a at the quick profile, into outputs/
  python -m bench.sweep ablation_k train.epochs=8 model.k=15 --seeds 3
  python -m bench.sweep contactpose --data perturbed_contactpose=/data/cpo --data contactpose=/data/ContactPose
  python -m bench.sweep all --profile paper --executor process --workers 2 -q
  python -m bench.sweep all --profile converged --seeds 3 --out results --status   # where that sweep stands
"""


@refuses
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m bench.sweep",
        description="Run an experiment of the S2Contact paper and write its table.",
        formatter_class=HelpFormatter,
        epilog=EXAMPLES,
        parents=[shared_parser("out", "profile", "seeds", "device")],
    )
    ap.add_argument("name", nargs="?", help="experiment (see --list), or all")
    add_run_arguments(ap)
    ap.add_argument("--list", action="store_true", help="list the experiments, one line each")
    ap.add_argument("--wide", action="store_true", help="print every column of the table (default: the headline ones, 100 characters wide)")
    ap.add_argument(
        "--status",
        action="store_true",
        help="say which runs of NAME's grid are recorded (and where), running, trained to a checkpoint or not started, and stop",
    )
    ap.add_argument(
        "--force",
        action="store_true",
        help="rerun runs that are already recorded, evaluating their networks again (with all: measure the cost table again too)",
    )
    ap.add_argument(
        "--prune",
        action="store_true",
        help="delete the experiment's records at this profile that no longer match its default grid (made with an older "
        "config, or with KEY=VALUE overrides); not together with overrides",
    )
    ap.add_argument("--executor", default="local", choices=list(EXECUTORS), help="where runs execute (bench.core.executors)")
    ap.add_argument("--workers", type=bounded_int(1, 1024), default=2, help="process executor: worker processes")
    ap.add_argument("--address", help="ray executor: address of an existing cluster (default: a local instance)")
    ap.add_argument("--cluster", help="slurm executor: submitit cluster (default: SLURM; 'local' for local processes)")
    ap.add_argument("--partition", help="slurm executor: partition")
    ap.add_argument("--timeout-min", type=positive_int, default=240, help="slurm executor: job time limit")
    ap.add_argument("--cpus-per-run", type=positive_int, default=2, help="ray / slurm executors: CPUs per run")
    ap.add_argument("--gpus-per-run", type=non_negative_int, default=0, help="ray / slurm executors: GPUs per run")
    args = parse_with_plugins(ap, argv, intermixed=True)
    plugins = (tuple(args.imports), tuple(args.plugin_paths))
    if args.list:
        for exp in EXPERIMENTS.values():
            print(f"{exp.name:<20} {exp.summary}")
        print(f"{'all':<20} every experiment above, then python -m bench.cost, bench.report.plots and bench.report.claims")
        return 0
    if not args.name:
        ap.error("give an experiment NAME or --list")
    try:
        experiments = list(EXPERIMENTS.values()) if args.name == "all" else [get_experiment(args.name)]
    except KeyError as err:
        ap.error(str(err.args[0]))
    try:
        overrides = run_overrides(args)
        if args.prune and overrides:  # the overridden grid would count every default record as stale
            raise ValueError("--prune compares the records with the default grid; give it without KEY=VALUE overrides and --data")
        # every row's config before any work (model.* keys per backbone), and the real data it reads
        configs = [s.config for exp in experiments for s in exp.specs(SWEEP_PROFILES[args.profile], 1, overrides)]
        for cfg in {json.dumps(c.to_json(), sort_keys=True): c for c in configs}.values():
            cfg.check_points()
        check_real_data(configs, overrides)
        writable_dir(args.out)
        check_executor(args.executor)
        cache_root()  # $S2CONTACT_CACHE names a folder
    except ValueError as err:
        ap.error(str(err))
    profile = SWEEP_PROFILES[args.profile]
    if args.status:
        print("\n".join(status_lines([s for exp in experiments for s in run_states(exp, profile, args.seeds, args.out, overrides)])))
        print(time_left(experiments, profile, args.seeds, args.out, overrides))
        return 0
    log.info(
        "allocator: %s; %s; kernels %s; device: %s; executor: %s",
        tune_allocator(),
        openmp_spin(),
        cpu_kernels(),
        resolve_device(args.device),
        args.executor,
    )
    executor = (
        args.executor,
        ExecutorConfig(
            args.workers,
            args.address,
            args.cluster,
            args.partition,
            args.timeout_min,
            args.cpus_per_run,
            args.gpus_per_run,
            plugins=plugins,
            verbosity=args.verbosity,
        ),
    )
    if args.prune:
        for exp in experiments:
            for run_id in prune(RunStore(args.out / "runs"), exp, profile, args.seeds):
                log.info("pruned %s (its config is no longer in the grid)", run_id)
    run_experiments(experiments, profile, args.seeds, args.out, args.device, args.force, executor, overrides, args.wide)
    if args.name == "all":  # the user's --import modules are loaded in this process already
        from bench.report import claims, plots  # only for `all`: matplotlib and the counters load slowly

        measure_cost(args.out, args.device, args.force)
        for path in plots.write_figures(args.out, profile, args.seeds):
            log.info("wrote %s", path)
        claims.write_claims(args.out, profile, args.seeds)
    return 0


def measure_cost(out: Path, device: str, force: bool) -> bool:
    """Measure the cost table into `out` (`bench.cost.table`) unless `out` has one and not `force`:
    a resumed `sweep all` keeps the timings of the machine that measured them rather than replacing
    them unasked. Whether it measured."""
    from bench.cost import table as cost

    if (out / "cost.csv").is_file() and not force:
        try:
            read_csv_checked(out / "cost.csv", columns=("model",))
            log.info("kept %s; python -m bench.cost --out %s (or --force) measures it again", out / "cost.csv", out)
            return False
        except LoaderError as err:
            log.warning("measuring the cost table again: %s", err)
    cost.run_cost(cost.CostRun(out=out, device=device))
    return True


def prune(store: RunStore, exp: Experiment, profile: SweepProfile, seeds: int) -> list[str]:
    """Delete `exp`'s records of this profile's data and seeds < `seeds` whose config is not in the
    default grid any more (a changed default, or made with overrides); records of other profiles or
    more seeds stay."""
    keep = {s.run_id for s in exp.specs(profile, seeds)}
    stale = [
        run_id
        for run_id, r in store.raw_records(exp.name)  # a stale record may hold a config the current RunConfig no longer reads
        if isinstance(config := r.get("config"), dict)
        and config.get("data_profile") == profile.data
        and isinstance(seed := r.get("seed"), int)
        and seed < seeds
        and run_id not in keep
    ]
    for run_id in stale:
        store.remove(run_id)
    return stale


def run_experiments(
    experiments: list[Experiment],
    profile: SweepProfile,
    seeds: int,
    out: Path,
    device: str,
    force: bool,
    executor: tuple[str, ExecutorConfig] = ("local", ExecutorConfig()),
    overrides: Overrides = None,
    wide: bool = False,
) -> None:
    """Run the experiments' missing runs (all with `force`) with `executor`, all in one pool (no
    worker waits for another experiment's last run), and write and print each experiment's table
    as soon as its runs are in (its headline columns within 100 characters; `wide`: every column)."""
    store = RunStore(out / "runs")
    grids = {exp.name: exp.specs(profile, seeds, overrides) for exp in experiments}
    left: dict[str, set[str]] = {}
    pending = []
    for exp in experiments:
        specs = grids[exp.name]
        left[exp.name] = set()
        for i, spec in enumerate(specs, 1):
            if not force and store.has(spec):  # forced: the old record stays until its run replaces it
                log.info("[%d/%d] %s / %s seed %d: recorded, skipped", i, len(specs), exp.name, spec.name, spec.seed)
            else:
                left[exp.name].add(spec.run_id)
                pending.append(spec)
    by_name = {exp.name: exp for exp in experiments}

    def table(name: str) -> None:
        exp = by_name[name]
        df, csv, tex = write_experiment_table(exp, profile, seeds, store, out, overrides)
        reference_csv = REFERENCE_DIR / csv.name
        reference = None
        if reference_csv.is_file() and reference_csv.resolve() != csv.resolve():
            try:
                reference = read_csv_checked(reference_csv, columns=("row",))
                if not reference["row"].is_unique:  # a merge conflict left in it parses, its rows twice
                    raise LoaderError(f"{reference_csv}: a row appears twice; write it again with the command that made it")
            except LoaderError as err:  # the table just written stands; only the column beside it is lost
                log.warning("printed without the reference column: %s", err)
                reference = None
        print(text_table(exp, df, reference, width=None if wide else TERMINAL_WIDTH))
        print(f"full table: {csv} and {tex}")
        if reference is not None:
            log.info("(reference): the maintainers' %s at the profile and seeds it was made with", reference_csv)
        log.info("wrote %s and %s", csv, tex)
        log.info("compute in its records: %s", compute_summary([store.read(s) for s in grids[name] if store.has(s)]))

    def recorded(spec: RunSpec) -> None:
        left[spec.experiment].discard(spec.run_id)
        if not left[spec.experiment]:
            table(spec.experiment)

    for name in (n for n, ids in left.items() if not ids):  # nothing to run: the table from its records
        table(name)
    token = f"{datetime.now(UTC).isoformat()} {uuid.uuid4().hex}" if force else None  # --force: this sweep's evaluations carry it
    run_specs(executor[0], pending, out, device, replace(executor[1], reevaluate=token), recorded=recorded)


if __name__ == "__main__":
    sys.exit(main())
