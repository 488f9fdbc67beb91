"""Train one run's model, on one process or several: ``python -m bench.train_row EXPERIMENT --row ROW``.

``torchrun --nproc_per_node N -m bench.train_row ablation_d --row d=4 --profile quick [KEY=VALUE ...]`` trains the run's
supervised model with DistributedDataParallel (NCCL on GPUs, gloo on CPU; the batch is split over
the N processes, the effective batch stays the profile's) into the same model folder the sweep
uses, so a following ``python -m bench.sweep`` finds it trained and only evaluates.
"""

from __future__ import annotations

import argparse
import logging
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from filelock import FileLock, Timeout

from backbones import build_contact_model
from bench.core.cli import shared_parser
from bench.core.experiments import SWEEP_PROFILES, SweepProfile, get_experiment
from bench.core.run_config import add_run_arguments, check_real_data, run_overrides
from bench.core.runner import model_dir, training_sets
from bench.core.store import RunSpec
from s2contact.train.trainer import SupervisedObjective, Trainer
from s2contact.util.cli import HelpFormatter, parse_with_plugins, refuses, seed_int
from s2contact.util.device import resolve_device
from s2contact.util.io import lock_file

log = logging.getLogger(__name__)


def row_spec(experiment: str, row: str, profile: SweepProfile, seed: int, overrides: Mapping[str, Any] | None = None) -> RunSpec:
    """The sweep's spec of `experiment`'s `row` at `seed`, so that the model trained here is the one
    the sweep evaluates; KeyError naming the rows for an unknown one. A row's config is the same
    for every seed, so only seed 0's grid is built."""
    exp = get_experiment(experiment)
    configs = {s.name: s.config for s in exp.specs(profile, 1, overrides)}
    if row not in configs:
        raise KeyError(f"{exp.name} has no row {row!r}; it has {', '.join(configs)}")
    return RunSpec(exp.name, row, configs[row], seed)


def claim_folder(folder: Path, lock: FileLock, lead: bool, distributed: bool, device: torch.device) -> bool:
    """Whether the leading rank took `lock`, the model `folder`'s generation lock that a sweep trains
    under, without waiting: held through the training, it keeps this command and a sweep (or a second
    torchrun) from writing one checkpoint in turn. The leading rank says why not; every rank learns
    the answer before any other collective, so all stop together rather than wait on rank 0."""
    taken = torch.ones(1, device=device)
    if lead:
        try:
            folder.parent.mkdir(parents=True, exist_ok=True)
            lock.acquire(timeout=0)
        except Timeout:
            log.error(f"{folder} is being trained by another process (a sweep's worker or another train_row); rerun when it is done")
            taken.zero_()
        except OSError as err:
            log.error(f"{folder}: cannot take its lock {lock.lock_file} ({err.strerror or err})")
            taken.zero_()
    if distributed:
        torch.distributed.broadcast(taken, 0)
    return bool(taken.item())


@refuses
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m bench.train_row",
        description=__doc__.splitlines()[0],
        formatter_class=HelpFormatter,
        epilog="example: torchrun --nproc_per_node 2 -m bench.train_row ablation_d --row d=4 train.epochs=8",
        parents=[shared_parser("out", "profile", "device")],
    )
    ap.add_argument("experiment")
    add_run_arguments(ap)
    ap.add_argument("--row", required=True, help="the experiment's row to train (e.g. 'd=4')")
    ap.add_argument("--seed", type=seed_int, default=0)
    args = parse_with_plugins(ap, argv, intermixed=True, writes="--out")
    try:
        overrides = run_overrides(args)
        spec = row_spec(args.experiment, args.row, SWEEP_PROFILES[args.profile], args.seed, overrides)
        check_real_data([spec.config], overrides)
    except (KeyError, ValueError) as err:
        ap.error(str(err.args[0]))
    run = spec.config
    if run.train is None:
        ap.error(f"{args.row!r} is not trained")
    distributed = int(os.environ.get("WORLD_SIZE", "1")) > 1
    device = resolve_device(args.device)
    if distributed:
        local = int(os.environ.get("LOCAL_RANK", "0"))
        if device.type == "cuda":
            device = torch.device("cuda", local)
            torch.cuda.set_device(device)
        torch.distributed.init_process_group("nccl" if device.type == "cuda" else "gloo")
    lead = not distributed or torch.distributed.get_rank() == 0
    folder = model_dir(args.out, spec)
    lock = FileLock(lock_file(folder))
    try:
        if not claim_folder(folder, lock, lead, distributed, device):
            return 1
        cfg = run.train
        train, val = training_sets(spec)
        torch.manual_seed(spec.seed)
        model = build_contact_model(run.backbone, **run.model)
        objective = SupervisedObjective.for_training_set(train, cfg)
        result = Trainer(model, cfg, device, spec.seed, folder).fit(train, objective, val)
        if lead:
            last = result.history[-1] if result.history else None
            log.info(
                f"{spec.name}: {len(result.history)} epochs in {folder}" + (f", last train loss {last.train['loss']:.4f}" if last else "")
            )
    finally:
        lock.release()
        if distributed:
            torch.distributed.destroy_process_group()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
