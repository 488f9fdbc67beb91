"""Where a sweep's runs execute: ``--executor local | process | ray | slurm``.

Every executor runs `run_and_record` for each pending run, which executes it (`bench.core.runner`) and
writes its record to the one run store ``<out>/runs`` atomically, in the worker. So a sweep can move
between executors and resume (recorded runs are skipped), and a killed sweep loses at most the runs
in flight. Runs are deterministic in their seed, so every executor gives the same metrics.

- ``local``: one after another in this process (the default).
- ``process``: a pool of `workers` processes on this machine, the cores split between them; a run
  that fails starts nothing more, and the runs in flight finish and record before the error is raised.
- ``ray``: one Ray task per run, on the cluster at `address` or on a local Ray instance started for
  the sweep (``pip install 's2contact-bench[ray]'``).
- ``slurm``: one SLURM job per run through submitit (``pip install 's2contact-bench[slurm]'``); the
  output folder must be on a file system the nodes share. ``cluster="local"`` runs the jobs as local
  processes with submitit's own local executor (tests, a workstation).
"""

from __future__ import annotations

import importlib.util
import logging
import os
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path

from backbones.registry import Registry
from bench.core.curves import write_curves
from bench.core.runner import execute
from bench.core.store import RunSpec, RunStore
from s2contact.util.cli import import_plugins
from s2contact.util.device import resolve_device
from s2contact.util.logs import setup_logging

log = logging.getLogger(__name__)

Recorded = Callable[[RunSpec], None]  # told of each run once its record is written


def run_and_record(
    spec: RunSpec,
    out: str,
    device: str,
    threads: int | None = None,
    plugins: tuple[tuple[str, ...], tuple[str, ...]] = ((), ()),
    verbosity: int | None = None,
    reevaluate: str | None = None,
) -> str:
    """Execute `spec` and write its record under ``out/runs``; returns its run id (any process).
    `reevaluate` (``--force``: the sweep's token): run it even when recorded, replacing its record
    and the evaluations that sweep has not made yet.
    `plugins` are the user's modules and the folders they came from (``--import``): a worker in
    another process imports them first, so their backbones and experiments are registered there.
    A worker of another process logs at the sweep's `verbosity` (None: leave logging as it is)."""
    import torch

    import_plugins(*plugins)
    if verbosity is not None:
        setup_logging(verbosity)

    if threads:
        torch.set_num_threads(threads)
    store = RunStore(Path(out) / "runs")
    with store.claim(spec, force=reevaluate is not None) as todo:  # another sweep on this store may be running it
        if todo:
            t0 = time.perf_counter()
            metrics, timings, extra = execute(spec, Path(out), resolve_device(device), reevaluate)
            timings["total_s"] = time.perf_counter() - t0
            store.write(spec, metrics, timings, extra)
            write_curves(Path(out) / "tensorboard" / spec.run_id, store.read(spec))
        else:
            log.info("%s: recorded by another process meanwhile, not run again", spec.run_id)
    return spec.run_id


@dataclass(frozen=True)
class ExecutorConfig:
    """Options of the executors (each uses the ones that concern it)."""

    workers: int = 2  # process: pool size
    address: str | None = None  # ray: an existing cluster (None: a local instance)
    cluster: str | None = None  # slurm: submitit cluster (None: SLURM when available, "local": local processes)
    partition: str | None = None  # slurm partition
    timeout_min: int = 240  # slurm job time limit
    cpus_per_run: int = 2
    gpus_per_run: int = 0
    plugins: tuple[tuple[str, ...], tuple[str, ...]] = ((), ())  # (--import modules, their folders) for workers
    verbosity: int = 0  # -q / -v of the sweep, for workers in other processes
    reevaluate: str | None = None  # --force: the sweep's token; recorded runs run again, evaluations it did not make are made again


def _local(specs: list[RunSpec], out: Path, device: str, cfg: ExecutorConfig, report: Callable[[str], None], recorded: Recorded) -> None:
    for i, spec in enumerate(specs, 1):
        report(f"[{i}/{len(specs)}] {spec.name} seed {spec.seed}: running")
        run_and_record(spec, str(out), device, plugins=cfg.plugins, reevaluate=cfg.reevaluate)
        recorded(spec)


def _process(specs: list[RunSpec], out: Path, device: str, cfg: ExecutorConfig, report: Callable[[str], None], recorded: Recorded) -> None:
    threads = max(1, (os.cpu_count() or 1) // cfg.workers)
    report(f"{len(specs)} runs on {cfg.workers} worker processes, {threads} thread(s) each")
    queue, flight, failed = list(specs), {}, None

    def hand_out() -> None:  # a run is handed over when a worker is free; one that failed stops the handing
        while queue and failed is None and len(flight) < cfg.workers:
            spec = queue.pop(0)
            flight[pool.submit(run_and_record, spec, str(out), device, threads, cfg.plugins, cfg.verbosity, cfg.reevaluate)] = spec

    with ProcessPoolExecutor(cfg.workers) as pool:
        hand_out()
        while flight:
            done, _ = wait(flight, return_when=FIRST_COMPLETED)
            finished = []
            for f in done:
                spec = flight.pop(f)
                if (err := f.exception()) is None:
                    finished.append(spec)
                    continue
                report(f"{spec.name} seed {spec.seed} failed: the runs in flight finish, no other starts")
                failed = failed or err
            hand_out()  # before the callbacks (a table written), so that no worker waits on them
            for spec in finished:
                report(f"{spec.name} seed {spec.seed}: recorded")
                recorded(spec)
    if failed is not None:
        raise failed


def _ray(specs: list[RunSpec], out: Path, device: str, cfg: ExecutorConfig, report: Callable[[str], None], recorded: Recorded) -> None:
    import ray

    started = not ray.is_initialized()
    if started:
        ray.init(address=cfg.address, include_dashboard=False, log_to_driver=True)
    try:
        task = ray.remote(num_cpus=cfg.cpus_per_run, num_gpus=cfg.gpus_per_run)(run_and_record)
        refs = [task.remote(s, str(out.resolve()), device, cfg.cpus_per_run, cfg.plugins, cfg.verbosity, cfg.reevaluate) for s in specs]
        report(f"{len(specs)} Ray tasks submitted ({'cluster ' + cfg.address if cfg.address else 'local instance'})")
        for spec, ref in zip(specs, refs):
            ray.get(ref)
            report(f"{spec.name} seed {spec.seed}: recorded")
            recorded(spec)
    finally:
        if started:
            ray.shutdown()


def _slurm(specs: list[RunSpec], out: Path, device: str, cfg: ExecutorConfig, report: Callable[[str], None], recorded: Recorded) -> None:
    import submitit

    executor = submitit.AutoExecutor(folder=out / "slurm" / "%j", cluster=cfg.cluster)
    params: dict[str, object] = {"timeout_min": cfg.timeout_min, "cpus_per_task": cfg.cpus_per_run}
    if executor.cluster == "slurm":
        params |= (
            {"slurm_partition": cfg.partition, "gpus_per_node": cfg.gpus_per_run} if cfg.partition else {"gpus_per_node": cfg.gpus_per_run}
        )
    executor.update_parameters(**params)
    with executor.batch():
        jobs = [
            executor.submit(run_and_record, s, str(out.resolve()), device, cfg.cpus_per_run, cfg.plugins, cfg.verbosity, cfg.reevaluate)
            for s in specs
        ]
    report(f"{len(jobs)} {executor.cluster} jobs submitted; logs in {out / 'slurm'}")
    for spec, job in zip(specs, jobs):
        job.result()
        report(f"{spec.name} seed {spec.seed}: recorded (job {job.job_id})")
        recorded(spec)


EXECUTORS: Registry[Callable[..., None]] = Registry("executor", {"local": _local, "process": _process, "ray": _ray, "slurm": _slurm})
NEEDS = {"ray": ("ray", "s2contact-bench[ray]"), "slurm": ("submitit", "s2contact-bench[slurm]")}  # executor: (module, extra)


def check_executor(name: str) -> None:
    """ValueError, before any work, when executor `name` is unknown or its package is not installed."""
    try:
        EXECUTORS[name]
    except KeyError as err:  # the registry's message: the name and the executors it has
        raise ValueError(err.args[0]) from None
    module, extra = NEEDS.get(name, (None, ""))
    if module is not None and importlib.util.find_spec(module) is None:
        raise ValueError(f"--executor {name} needs {module}, which is not installed: pip install '{extra}'")


def run_specs(
    name: str,
    specs: list[RunSpec],
    out: Path,
    device: str,
    cfg: ExecutorConfig = ExecutorConfig(),
    report: Callable[[str], None] = log.info,
    recorded: Recorded = lambda spec: None,
) -> None:
    """Run `specs` with executor `name` (in their order as workers come free), each record written
    to ``out/runs`` by its worker; `recorded(spec)` after each (a sweep writes a table once its runs are in)."""
    check_executor(name)
    if specs:
        EXECUTORS[name](specs, out, device, cfg, report, recorded)
