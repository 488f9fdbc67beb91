"""Cost of one network: FLOPs (fvcore), memory access, peak live memory, latency, GEMM ceiling.

Conventions
- FLOPs are fvcore's: one multiply-add counts as one (so "GMACs"). fvcore skips the ops point
  networks live on; handlers below count them: distances (`baddbmm`, `cdist`) as multiply-adds,
  `topk` and max reductions as one op per input element, gathers (`index_select`, `gather`,
  `index`) as one per output element, scatters (`index_add`, `scatter*`) as one per source element.
  K-NN is counted on its tiled torch path (the JIT trace cannot see SciPy's K-D tree).
- Memory access cost (MAC): bytes of every tensor each aten op of the eval-mode forward reads and
  writes, weights included (they are op inputs); views and metadata queries are free; gathers read
  only what they gather.
- Peak memory: the largest total of live tensors (parameters, gradients, activations, temporaries)
  during an eval forward and during a train forward + backward, counted by PyTorch's `MemTracker`
  on fake tensors: device-independent, and batch 64 needs no real memory.
"""

from __future__ import annotations

import argparse
import functools
import math
import statistics
import time
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Literal

import torch
import torch.nn.functional as F
from fvcore.nn import FlopCountAnalysis
from fvcore.nn.jit_handles import get_shape
from torch._subclasses.fake_tensor import FakeTensorMode
from torch.distributed._tools.mem_tracker import MemTracker
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils._pytree import tree_flatten

from backbones import CONTACT_BINS, ContactModel, build_contact_model
from s2contact.data.features import NUM_FEATURES
from s2contact.hand.base import HAND_VERTICES
from s2contact.util.cli import MAX_POINTS, bounded_int
from s2contact.util.runtime import torch_threads

InputSource = Literal["random", "world"]
INPUT_SOURCES: tuple[str, ...] = ("random", "world")
WORLD_DATASET = "synth_perturbed_contactpose"  # the world's Table 1 test set


@dataclass(frozen=True)
class Workload:
    """One cost measurement's input: batch B of N = hand + object points with F features.

    `source` ``"random"``: uniform points in a 20 cm cube and N(0, 1) features, the same on every
    machine and for any N. ``"world"``: the first B test samples of the embedded
    `synth_perturbed_contactpose` world (778 hand points and `object_points` drawn object points,
    ContactOpt's 25 features), the inputs the sweeps train on. The two differ in what
    data-dependent ops cost (K-NN selection, ball queries, K-D trees): real clouds are stored in
    spatial order and their neighbours cluster in index.
    """

    batch: int = 64
    hand_points: int = HAND_VERTICES
    object_points: int = 2048
    features: int = NUM_FEATURES
    source: InputSource = "random"
    world_profile: str = "quick"  # the data profile of the world inputs (the sweeps' default world)

    def __post_init__(self) -> None:
        if self.source not in INPUT_SOURCES:
            raise ValueError(f"Workload source must be one of {INPUT_SOURCES}, got {self.source!r}")
        if self.source == "world" and (self.hand_points != HAND_VERTICES or self.features != NUM_FEATURES):
            raise ValueError(
                f"world inputs have {HAND_VERTICES} hand points and {NUM_FEATURES} features; "
                f"got hand_points={self.hand_points}, features={self.features}"
            )

    @property
    def points(self) -> int:
        return self.hand_points + self.object_points

    @staticmethod
    def add_arguments(p: argparse.ArgumentParser, batch: int) -> None:
        """``--batch`` (default `batch`), ``--hand-points``, ``--object-points`` and ``--inputs``: the
        workload a cost command times."""
        p.add_argument("--batch", type=bounded_int(1, 4096, " (clouds per batch)"), default=batch)
        p.add_argument("--hand-points", type=bounded_int(1, MAX_POINTS), default=Workload.hand_points)
        p.add_argument("--object-points", type=bounded_int(1, MAX_POINTS), default=Workload.object_points)
        p.add_argument(
            "--inputs", choices=INPUT_SOURCES, default="random", help=f"random clouds, or the first test samples of {WORLD_DATASET}"
        )

    @classmethod
    def from_args(cls, p: argparse.ArgumentParser, args: argparse.Namespace) -> Workload:
        """The workload of `add_arguments`' flags; one that cannot be (``--inputs world`` with other
        ``--hand-points``) ends the command as a bad flag does."""
        try:
            return cls(batch=args.batch, hand_points=args.hand_points, object_points=args.object_points, source=args.inputs)
        except ValueError as err:
            p.error(str(err))

    def inputs(self, device: torch.device | str = "cpu", batch: int | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """(pos, feat) of shapes (B, N, 3) and (B, N, F), from `source`; the same on every call."""
        b = self.batch if batch is None else batch
        gen = torch.Generator().manual_seed(0)
        if self.source == "world":
            pos, feat = world_inputs(b, self.object_points, gen, self.world_profile)
        else:
            pos = torch.rand(b, self.points, 3, generator=gen) * 0.2
            feat = torch.randn(b, self.points, self.features, generator=gen)
        return pos.to(device), feat.to(device)


def world_inputs(batch: int, object_points: int, generator: torch.Generator, profile: str = "quick") -> tuple[torch.Tensor, torch.Tensor]:
    """The network inputs of the first `batch` test samples of `WORLD_DATASET` at data `profile`,
    cycling through the set when it has fewer: (B, 778 + object_points, 3) and (B, N, 25)."""
    from s2contact.data.batch import BatchConfig, make_batch
    from s2contact.data.registry import build_dataset

    ds = build_dataset(WORLD_DATASET, "test", profile=profile)
    b = make_batch([ds[i % len(ds)] for i in range(batch)], BatchConfig(obj_points=object_points), generator)
    return b.pos, b.feat


# ---------------------------------------------------------------- FLOPs (fvcore + handlers)
def _numel(shape: list[int] | None) -> int:
    return math.prod(shape) if shape else 0


def _baddbmm(inputs: list[Any], outputs: list[Any]) -> int:
    b, m, k = get_shape(inputs[1])
    n = get_shape(inputs[2])[-1]
    return b * m * k * n


def _cdist(inputs: list[Any], outputs: list[Any]) -> int:
    *_, m, c = get_shape(inputs[0])
    return _numel(get_shape(outputs[0])) * c


def _per_input(inputs: list[Any], outputs: list[Any]) -> int:
    return _numel(get_shape(inputs[0]))


def _per_output(inputs: list[Any], outputs: list[Any]) -> int:
    return _numel(get_shape(outputs[0]))


def _per_source(inputs: list[Any], outputs: list[Any]) -> int:
    """(self, dim, index, src, ...): one per source element; the index's size for a scalar src."""
    src = get_shape(inputs[3])
    return _numel(src) if src else _numel(get_shape(inputs[2]))


FLOP_HANDLERS: dict[str, Callable[[list[Any], list[Any]], int]] = {
    "aten::baddbmm": _baddbmm,
    "aten::cdist": _cdist,
    "aten::topk": _per_input,
    "aten::amax": _per_input,
    "aten::max": _per_input,
    "aten::max_pool1d": _per_input,
    "aten::max_pool2d": _per_input,
    "aten::adaptive_max_pool1d": _per_input,
    "aten::index_select": _per_output,
    "aten::gather": _per_output,
    "aten::index": _per_output,
    "aten::index_add": _per_source,
    "aten::index_add_": _per_source,
    "aten::scatter": _per_source,
    "aten::scatter_": _per_source,
    "aten::scatter_add": _per_source,
    "aten::scatter_add_": _per_source,
    "aten::scatter_reduce": _per_source,
}


def count_flops(model: ContactModel, pos: torch.Tensor, feat: torch.Tensor) -> tuple[int, Counter[str]]:
    """fvcore multiply-adds of one eval forward: (total, per operator)."""
    analysis = FlopCountAnalysis(model.eval(), (pos, feat))
    for op, fn in FLOP_HANDLERS.items():
        analysis.set_op_handle(op, fn)
    analysis.unsupported_ops_warnings(False).uncalled_modules_warnings(False).tracer_warnings("none")
    return int(analysis.total()), Counter(analysis.by_operator())


# ---------------------------------------------------------------- memory access (dispatch mode)
_GATHERS = {torch.ops.aten.index_select.default, torch.ops.aten.gather.default, torch.ops.aten.index.Tensor}


def _bytes(t: object) -> int:
    return t.numel() * t.element_size() if isinstance(t, torch.Tensor) else 0


class MemoryAccessCounter(TorchDispatchMode):
    """Sums the bytes each aten op reads and writes; views cost nothing."""

    def __init__(self) -> None:
        super().__init__()
        self.total = 0
        self.by_op: Counter[str] = Counter()

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):  # type: ignore[override]
        kwargs = kwargs or {}
        out = func(*args, **kwargs)
        returns = func._schema.returns
        if returns and all(r.alias_info is not None and not r.alias_info.is_write for r in returns):
            return out  # a view: no data moves
        outputs = [t for t in tree_flatten(out)[0] if isinstance(t, torch.Tensor)]
        if not outputs:
            return out  # metadata queries (device, sizes, item) move no tensor data
        written = sum(_bytes(t) for t in outputs)
        tensors = [t for t in tree_flatten((args, kwargs))[0] if isinstance(t, torch.Tensor)]
        if func in _GATHERS:  # reads the index and the gathered rows only
            read = sum(_bytes(t) for t in tensors[1:]) + written
        else:
            read = sum(_bytes(t) for t in tensors)
        self.total += read + written
        self.by_op[func.__name__.split(".")[0]] += read + written
        return out


def count_memory_access(name: str, cfg: dict[str, Any], work: Workload) -> int:
    """Bytes read + written by one eval forward at `work`'s batch, on fake tensors."""
    with FakeTensorMode():
        model = build_contact_model(name, **cfg).eval()
        pos, feat = _fake_inputs(work)
        with torch.no_grad(), MemoryAccessCounter() as counter:
            model(pos, feat)
    return counter.total


# ---------------------------------------------------------------- peak live memory (MemTracker)
def _fake_inputs(work: Workload) -> tuple[torch.Tensor, torch.Tensor]:
    return torch.rand(work.batch, work.points, 3), torch.randn(work.batch, work.points, work.features)


def contact_loss(logits: torch.Tensor) -> torch.Tensor:
    """A stand-in training loss of the right form (NLL over the bins) for cost measurements."""
    target = torch.zeros(logits.shape[:-1], dtype=torch.long, device=logits.device)
    return F.cross_entropy(logits.reshape(-1, CONTACT_BINS), target.reshape(-1))


def peak_memory(name: str, cfg: dict[str, Any], work: Workload, train: bool) -> int:
    """Peak bytes of live tensors in an eval forward (`train=False`) or a train forward + backward."""
    with FakeTensorMode():
        model = build_contact_model(name, **cfg).train(train)
        tracker = MemTracker()
        tracker.track_external(model)
        with tracker:
            pos, feat = _fake_inputs(work)
            if train:
                contact_loss(model(pos, feat)).backward()
            else:
                with torch.no_grad():
                    model(pos, feat)
        snapshot = tracker.get_tracker_snapshot("peak")
    return max(int(dev["Total"]) for dev in snapshot.values())


# ---------------------------------------------------------------- latency
def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def median_seconds(fn: Callable[[], object], device: torch.device, repeats: int, warmup: int) -> float:
    """Median wall time of `fn` over `repeats` runs after `warmup` runs, synchronising CUDA."""
    for _ in range(warmup):
        fn()
    _sync(device)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        _sync(device)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


@dataclass(frozen=True)
class Timings:
    """One model's repeated eval-forward and training-step (forward + backward) times, in seconds,
    and its CUDA peaks (``torch.cuda.max_memory_allocated``, bytes; None off CUDA)."""

    forward_s: tuple[float, ...]
    train_s: tuple[float, ...]
    cuda_peak_forward: int | None
    cuda_peak_train: int | None

    @property
    def median_forward_s(self) -> float:
        return statistics.median(self.forward_s)

    @property
    def median_train_s(self) -> float:
        return statistics.median(self.train_s)


Timed = tuple[ContactModel, torch.Tensor, torch.Tensor]  # a model and its inputs, on one device


def interleaved_latency(models: Mapping[str, Timed], repeats: int = 3, warmup: int = 1) -> dict[str, Timings]:
    """Each model's eval forward and training step, `repeats` rounds after `warmup`, every model once
    per round in turn, in this one process: repeat r of two models ran back to back, so their ratio
    repeat by repeat cancels the drift of a shared machine's load (`bench.report.bootstrap.ratio_interval`)."""
    times: dict[str, list[list[float]]] = {label: [[], []] for label in models}
    peaks: dict[str, list[int | None]] = {label: [None, None] for label in models}
    for rnd in range(warmup + repeats):
        for label, (model, pos, feat) in models.items():
            for mode, step in enumerate((_forward, _train_step)):
                cuda = pos.device.type == "cuda"
                if cuda:
                    torch.cuda.reset_peak_memory_stats(pos.device)
                model.train(bool(mode))
                seconds = median_seconds(functools.partial(step, model, pos, feat), pos.device, repeats=1, warmup=0)
                if rnd >= warmup:
                    times[label][mode].append(seconds)
                if cuda:
                    peaks[label][mode] = max(peaks[label][mode] or 0, torch.cuda.max_memory_allocated(pos.device))
            model.zero_grad(set_to_none=True)
    return {label: Timings(tuple(times[label][0]), tuple(times[label][1]), *peaks[label]) for label in models}


def _forward(model: ContactModel, pos: torch.Tensor, feat: torch.Tensor) -> None:
    with torch.no_grad():
        model(pos, feat)


def _train_step(model: ContactModel, pos: torch.Tensor, feat: torch.Tensor) -> None:
    model.zero_grad(set_to_none=True)
    contact_loss(model(pos, feat)).backward()


def gemm_gflops(device: torch.device, threads: int, n: int = 2048, repeats: int = 10) -> float:
    """fp32 GFLOP/s (2 per multiply-add) of an n x n x n matrix multiply on `threads` torch threads:
    the ceiling for networks that run on as many.

    The fastest of `repeats` runs: a ceiling is the best the machine reached, and on a shared
    virtual machine the median of a few runs swung between 138 and 337 GFLOP/s from run to run.
    """
    a = torch.randn(n, n, device=device)
    b = torch.randn(n, n, device=device)
    with torch_threads(threads):
        median_seconds(lambda: a @ b, device, repeats=1, warmup=1)  # warm up once
        fastest = min(median_seconds(lambda: a @ b, device, repeats=1, warmup=0) for _ in range(repeats))
    return 2 * n**3 / fastest / 1e9


def ceiling_share(achieved: float, ceiling: float, peak: float = math.nan) -> tuple[float, str]:
    """`achieved` GFLOP/s as a share of the GEMM `ceiling` measured beside it, and a note.

    A share above 1 means the ceiling was taken under other conditions than the network (load on a
    shared machine moved between the two): no share is reported (NaN) and the note says why. A
    ceiling above the theoretical `peak` is noted too: the peak's clock or FMA-unit figure is wrong.
    """
    notes = []
    share = achieved / ceiling
    if share > 1:
        notes.append(f"forward {achieved:.1f} GFLOP/s beat the GEMM ceiling {ceiling:.1f}: no share reported")
        share = math.nan
    if ceiling > peak:  # False for a NaN peak
        notes.append(f"GEMM ceiling {ceiling:.1f} GFLOP/s above the theoretical peak {peak:.1f}: the peak's figures are wrong")
    return share, "; ".join(notes)
