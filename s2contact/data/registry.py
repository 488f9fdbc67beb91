"""One way to get a dataset: `build_dataset(name, split, profile, root, **cfg)`.

Each dataset registers a builder ``fn(split, profile, root, **cfg) -> SampleDataset`` with the
splits it has. Synthetic datasets need no `root` and are sized by `profile`; real datasets read
the user's copy at `root` and ignore `profile`. A synthetic set names the real dataset it stands in
for (`stands_in_for`, same split names), so an experiment can swap in the real one (`real_for`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from torch.utils.data import Dataset

from backbones.registry import Registry
from s2contact.data.sample import Sample
from s2contact.data.world import DEFAULT_WORLD, get_world

DATA_PROFILES = ("smoke", "quick", "paper")


class SampleDataset(Dataset):
    """A map-style dataset of `Sample`s; `name` and `split` say what it is."""

    name: str
    split: str

    def __getitem__(self, index: int) -> Sample:  # pragma: no cover - interface
        raise NotImplementedError

    def __len__(self) -> int:  # pragma: no cover - interface
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, split={self.split!r}, samples={len(self)})"


PER_SAMPLE = ("hidden_contact",)  # per-sample lookups of a dataset beside its samples, which a subset maps


class SampleSubset(SampleDataset):
    """The samples of `dataset` at `indices`, in that order (an index may repeat): a fixed selection
    made without loading a sample, e.g. the grasps of some participants or a set repeated to fill
    a number of batches."""

    def __init__(self, dataset: SampleDataset, indices: Sequence[int]):
        self.base, self.indices = dataset, [int(i) for i in indices]
        self.name, self.split = dataset.name, dataset.split
        bad = [i for i in self.indices if not 0 <= i < len(dataset)]
        if bad:
            raise IndexError(f"{dataset!r}: indices {bad[:5]} out of range")

    def __len__(self) -> int:
        return len(self.indices)

    def __getitem__(self, index: int) -> Sample:
        if not 0 <= index < len(self.indices):
            raise IndexError(f"{self!r}: index {index} out of range")
        return self.base[self.indices[index]]

    def __getattr__(self, name: str) -> Callable[[int], object]:
        """The base's per-sample lookups (`PER_SAMPLE`, e.g. a video's `hidden_contact`), by this subset's index."""
        base = self.__dict__.get("base")
        if name not in PER_SAMPLE or base is None or not hasattr(base, name):
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        lookup = getattr(base, name)
        return lambda index: lookup(self.indices[index])


class FirstSamples(SampleSubset):
    """The first `n` samples of a dataset, in order (all of them if it has fewer): a fixed subset
    that every model sees the same (e.g. the probe set of `bench.studies.convergence`)."""

    def __init__(self, dataset: SampleDataset, n: int):
        super().__init__(dataset, range(min(n, len(dataset))))


class SpreadSamples(SampleSubset):
    """`n` samples spread evenly over a dataset (all of them if it has fewer): a fixed subset drawn
    from every part of a split ordered by participant or sequence, not from its first ones only
    (a test set sized by a power study, a probe set)."""

    def __init__(self, dataset: SampleDataset, n: int):
        if n < 1:
            raise ValueError(f"{dataset!r}: a subset needs at least 1 sample, got {n}")
        super().__init__(dataset, np.unique(np.linspace(0, len(dataset) - 1, min(n, len(dataset))).round().astype(int)))


Builder = Callable[..., SampleDataset]


@dataclass(frozen=True)
class DatasetSpec:
    name: str
    build: Builder
    splits: tuple[str, ...]
    kind: Literal["synthetic", "real"]
    summary: str
    stands_in_for: str | None = None  # synthetic sets: the real dataset they imitate


_DATASETS: Registry[DatasetSpec] = Registry("dataset")


def register_dataset(
    name: str, splits: tuple[str, ...], kind: Literal["synthetic", "real"], summary: str, stands_in_for: str | None = None
) -> Callable[[Builder], Builder]:
    """Register a dataset builder under `name` (decorator); a synthetic set may name the real
    dataset it `stands_in_for`."""

    def decorate(fn: Builder) -> Builder:
        _DATASETS.register(name, DatasetSpec(name, fn, splits, kind, summary, stands_in_for))
        return fn

    return decorate


def list_datasets(kind: Literal["synthetic", "real"] | None = None) -> list[str]:
    """Registered dataset names, optionally only the synthetic or the real ones."""
    return [n for n, s in _DATASETS.items() if kind is None or s.kind == kind]


def real_for(name: str) -> str | None:
    """The real dataset that dataset `name` stands in for (None for real sets and stand-alone ones)."""
    return get_dataset_spec(name).stands_in_for


def get_dataset_spec(name: str) -> DatasetSpec:
    return _DATASETS[name]


def build_dataset(
    name: str, split: str, profile: str = "quick", root: str | Path | None = None, world: str = DEFAULT_WORLD, **cfg: object
) -> SampleDataset:
    """Build dataset `name`'s `split`. Synthetic ones are sized by `profile` (smoke | quick | paper),
    made in world variant `world` (`s2contact.data.world`) and cached on disk; real ones read `root`
    (required)."""
    spec = get_dataset_spec(name)
    if split not in spec.splits:
        raise ValueError(f"dataset {name!r} has no split {split!r}; its splits are {', '.join(spec.splits)}")
    if profile not in DATA_PROFILES:
        raise ValueError(f"unknown profile {profile!r}; use one of {', '.join(DATA_PROFILES)}")
    if spec.kind == "real" and root is None:
        raise ValueError(f"dataset {name!r} reads your copy of the data: pass root=<folder>")
    if spec.kind == "synthetic":
        cfg["world"] = get_world(world)
    return spec.build(split=split, profile=profile, root=None if root is None else Path(root), **cfg)
