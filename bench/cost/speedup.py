"""``python -m bench.cost.speedup --before REV``: this checkout's backbones against those of git revision REV.

On a shared machine a before/after ratio means something only when both sides run in one process,
interleaved, on the same inputs and weights. The `backbones` package of REV is extracted with
``git archive`` into a temporary folder and imported under another name; each pair of models gets
the same state dict, their outputs and gradients are compared (gradients with dropout off: the two
sides may draw their masks from different random streams), then eval forwards and training steps
of the two alternate `--repeats` times. Writes
``speedup.csv`` under ``--out`` and prints medians and ratios (before / after).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import io
import logging
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from types import ModuleType
from typing import Any

import pandas as pd
import torch

from backbones import ContactModel, build_contact_model
from bench.core.cli import backbone_names, shared_parser
from bench.core.machine import process_line
from bench.cost.counting import Workload, contact_loss
from s2contact.util.cli import parse_with_plugins, positive_int, refuse, refuses, writable_dir
from s2contact.util.io import write_text_atomic
from s2contact.util.runtime import tune_allocator

ROOT = Path(__file__).resolve().parents[2]


log = logging.getLogger(__name__)


def check_revision(rev: str) -> str:
    """`rev` if git knows it as a commit of this checkout; ValueError naming it otherwise."""
    if not rev or rev.startswith("-"):
        raise ValueError(f"--before {rev!r}: not a git revision")
    found = subprocess.run(["git", "rev-parse", "--verify", "--quiet", f"{rev}^{{commit}}"], cwd=ROOT, capture_output=True, timeout=60)
    if found.returncode:
        raise ValueError(f"--before {rev!r}: no such git revision in {ROOT}")
    return rev


def import_backbones_at(rev: str, into: Path) -> ModuleType:
    """The `backbones` package as of git revision `rev`, imported as ``backbones_<rev>`` from `into`."""
    name = "backbones_" + "".join(c if c.isalnum() else "_" for c in rev)
    archive = subprocess.run(["git", "archive", rev, "backbones"], cwd=ROOT, capture_output=True, check=True, timeout=60).stdout
    with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
        tar.extractall(into, filter="data")
    (into / "backbones").rename(into / name)
    sys.path.insert(0, str(into))
    try:
        return importlib.import_module(name)
    finally:
        sys.path.remove(str(into))


def in_revision(names: Sequence[str], before: ModuleType, rev: str, asked: bool) -> list[str]:
    """The `names` that revision `rev`'s registry (`before`) has too. A backbone it lacks (a
    ``--import`` plug-in, one added since) is an error when ``--backbones`` named it (`asked`), else
    left out with a warning; ValueError too when none is left."""
    have = set(before.list_backbones())
    missing = [n for n in names if n not in have]
    if missing and asked:
        raise ValueError(f"--backbones: {', '.join(missing)} not registered at --before {rev} (it has {', '.join(sorted(have))})")
    kept = [n for n in names if n in have]
    if not kept:
        raise ValueError(f"--before {rev}: none of {', '.join(names)} is registered there")
    if missing:
        log.warning("left out %s: not registered at %s", ", ".join(missing), rev)
    return kept


def seconds(fn: Callable[..., object], *args: object) -> tuple[float, float]:
    """Wall and process CPU seconds of one call ``fn(*args)``."""
    wall, cpu = time.perf_counter(), time.process_time()
    fn(*args)
    return time.perf_counter() - wall, time.process_time() - cpu


def train_step(model: ContactModel, pos: torch.Tensor, feat: torch.Tensor) -> torch.Tensor:
    """One training forward + backward from a fixed seed; returns the loss."""
    torch.manual_seed(1)
    model.train().zero_grad(set_to_none=True)
    loss = contact_loss(model(pos, feat))
    loss.backward()
    return loss.detach()


@torch.no_grad()
def forward(model: ContactModel, pos: torch.Tensor, feat: torch.Tensor) -> torch.Tensor:
    torch.manual_seed(1)  # PointNet++ draws its FPS starts
    return model.eval()(pos, feat)


@contextlib.contextmanager
def dropout_off(*models: torch.nn.Module) -> Iterator[None]:
    """Every dropout layer of `models` at p = 0 inside (restored after)."""
    layers = [m for model in models for m in model.modules() if isinstance(m, torch.nn.Dropout)]
    before = [m.p for m in layers]
    for m in layers:
        m.p = 0.0
    try:
        yield
    finally:
        for m, p in zip(layers, before):
            m.p = p


def max_relative_gap(a: Sequence[torch.Tensor], b: Sequence[torch.Tensor]) -> float:
    """Largest ``|a − b| / max|b|`` over pairs of tensors: 0 when the two sides agree exactly."""
    return max(float((x - y).abs().max() / y.abs().max().clamp_min(1e-30)) for x, y in zip(a, b))


def compare(name: str, before: ModuleType, work: Workload, repeats: int) -> dict[str, Any]:
    """Same weights on both sides: output and gradient gaps, then interleaved median timings."""
    torch.manual_seed(0)
    new = build_contact_model(name)
    old = before.build_contact_model(name)
    old.load_state_dict(new.state_dict())
    pos, feat = work.inputs()
    gaps = {"forward_gap": max_relative_gap([forward(new, pos, feat)], [forward(old, pos, feat)])}
    with dropout_off(new, old):
        train_step(new, pos, feat)
        train_step(old, pos, feat)
    gaps["grad_gap"] = max_relative_gap([p.grad for p in new.parameters()], [p.grad for p in old.parameters()])
    times: dict[str, list[tuple[float, float]]] = {f"{side}_{step}": [] for step in ("forward", "train") for side in ("before", "after")}
    for _ in range(repeats):
        for side, model in (("before", old), ("after", new)):
            times[f"{side}_forward"].append(seconds(forward, model, pos, feat))
            times[f"{side}_train"].append(seconds(train_step, model, pos, feat))
    wall = {k: statistics.median(w for w, _ in v) for k, v in times.items()}
    cpu = {k: statistics.median(c for _, c in v) for k, v in times.items()}
    row: dict[str, Any] = {"model": name, "batch": work.batch, "inputs": work.source, **gaps}
    for step in ("forward", "train"):
        row |= {
            f"before_{step}_ms": wall[f"before_{step}"] * 1e3,
            f"after_{step}_ms": wall[f"after_{step}"] * 1e3,
            f"{step}_x": wall[f"before_{step}"] / wall[f"after_{step}"],
            f"{step}_cpu_x": cpu[f"before_{step}"] / cpu[f"after_{step}"],
        }
    return row


@refuses
def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m bench.cost.speedup", description=__doc__.splitlines()[0], parents=[shared_parser("out", "backbones")]
    )
    p.add_argument("--before", required=True, help="git revision whose backbones/ is the baseline")
    Workload.add_arguments(p, batch=8)
    p.add_argument("--repeats", type=positive_int, default=3, help="interleaved timed runs per side")
    args = parse_with_plugins(p, argv)
    with tempfile.TemporaryDirectory() as tmp:
        try:  # before any work: the revision, the names on both sides and the output folder
            check_revision(args.before)
            names = backbone_names(args.backbones)
            writable_dir(args.out)
            before = import_backbones_at(args.before, Path(tmp))
            names = in_revision(names, before, args.before, asked=args.backbones is not None)
        except ValueError as err:
            refuse(p, err, args.verbosity > 0)
        allocator = tune_allocator()
        work = Workload.from_args(p, args)
        print(f"# {process_line(allocator)}, batch {work.batch}, N = {work.points} ({work.source} inputs)")
        rows = [compare(n, before, work, args.repeats) for n in names]
    df = pd.DataFrame(rows).assign(before=args.before)
    print(df.drop(columns="before").to_string(index=False, float_format=lambda v: f"{v:.3g}"))
    log.info("wrote %s", write_text_atomic(Path(args.out) / f"speedup_b{work.batch}.csv", df.to_csv(index=False)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
