"""What a sweep does, counted as the sweep shares it, and its hours from unit costs.

`sweep_work` counts the units of work of every run in a grid: training steps and validated samples
per backbone (each model folder once), semi-supervised steps and labelled frames (a pre-trained
network's first labelling pass once for all its stages, `s2contact.train.kept_passes`) and
evaluations per set (each network, seed, set and settings once, `bench.core.evaluations`).
`sweep_parts` prices them with seconds per unit (``<out>/power/<profile>/units.csv``, measured by
``bench.studies.power``). Given a store (`left_in`), only what is still to do is counted: a recorded
run needs nothing, and training resumes from its folder's checkpoint, so the count is what
``bench.sweep --status`` estimates as left.
"""

from __future__ import annotations

import csv
import functools
from collections import Counter, defaultdict
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bench.core.experiments import EXPERIMENTS, Experiment, SweepProfile
from bench.core.run_config import VAL_SPLIT, set_key
from bench.core.runner import model_dir, network_key, semi_dir
from bench.core.store import RunSpec, RunStore, short_commit
from s2contact.train.trainer import CHECKPOINT, load_checkpoint, steps_per_epoch
from s2contact.util.safe_pickle import LoaderError


@dataclass(frozen=True)
class Work:
    """Units of work of a sweep at `seeds` seeds: training steps and validated samples per backbone,
    semi-supervised steps and labelled frames, evaluations per set (with each set's size and a run
    whose config builds it)."""

    seeds: int
    train_steps: Mapping[str, float]
    validated: Mapping[str, float]  # backbone -> samples of the validation split, every epoch of both stages
    semi_steps: float
    labelled_frames: float  # unlabelled frames refined and judged, pass by pass
    evaluations: Mapping[str, int]
    set_sizes: Mapping[str, int]
    spec: Mapping[str, RunSpec]  # set -> a run that evaluates on it
    semi_spec: RunSpec | None


@functools.lru_cache(maxsize=256)
def _checkpoint_epochs(path: Path, mtime_ns: int) -> int | str:
    """Epochs the checkpoint at `path` (as of `mtime_ns`) holds, or why it cannot be read: runs that
    share a model folder read it once."""
    try:
        return int(load_checkpoint(path)["epoch"]) + 1
    except LoaderError as err:
        return str(err)


def epochs_done(folder: Path) -> int | str | None:
    """Epochs the checkpoint in `folder` holds; None for no checkpoint, a string saying why one is unreadable."""
    path = folder / CHECKPOINT
    return _checkpoint_epochs(path, path.stat().st_mtime_ns) if path.is_file() else None


def _done(folder: Path, epochs: int, left_in: Path | None) -> int:
    """Epochs of `folder`'s training already done (0 without a store, or an unreadable checkpoint, which trains again)."""
    done = epochs_done(folder) if left_in is not None else None
    return min(done, epochs) if isinstance(done, int) else 0


def _eval_keys(out: Path, spec: RunSpec) -> list[tuple[str, str, str]]:
    """(network and seed, set, settings) of each of the run's evaluations: one per shared evaluation."""
    network = repr(sorted(network_key(out, spec)[0].items())) + str(spec.seed)
    return [(network, name, repr(spec.config.eval_config(name))) for name in spec.config.eval_sets]


def sweep_work(
    experiments: Iterable[Experiment],
    profile: SweepProfile,
    seeds: int,
    overrides: Mapping[str, Any] | None = None,
    left_in: Path | None = None,
) -> Work:
    """Count the work of `experiments`' grids, each model folder, semi-supervised stage and
    evaluation once; with `left_in` (a sweep's ``--out``), only what its store still needs (an
    evaluation kept by the record of any experiment's run is done; one kept by a run that is not
    yet recorded counts as still to do)."""
    out = left_in or Path("work")  # without a store, the folders' names only: nothing is read
    specs = [s for exp in experiments for s in exp.specs(profile, seeds, overrides)]
    recorded: set[str] = set()
    done_evals: set[tuple[str, str, str]] = set()
    if left_in is not None:
        store = RunStore(out / "runs")
        every = [s for exp in EXPERIMENTS.values() for s in exp.specs(profile, seeds, overrides)]
        recorded = {s.run_id for s in every if store.has(s)}
        done_evals = {k for s in every if s.run_id in recorded for k in _eval_keys(out, s)}
    lengths: dict[tuple, int] = {}

    def size(s: RunSpec, pair: tuple[str, str]) -> int:
        """The length of one of the run's sets, each distinct set built once."""
        c = s.config
        key = (pair, c.set_sizes.get(set_key(*pair)), c.data_profile, c.data_roots.get(pair[0]), c.world)
        if key not in lengths:
            lengths[key] = len(c.dataset(*pair))
        return lengths[key]

    train_steps: dict[str, float] = defaultdict(float)
    validated: dict[str, float] = defaultdict(float)
    models: set[str] = set()
    stages: set[Path] = set()
    first_passes: set[Path] = set()  # pre-trained networks whose first labelling pass is still to make
    semi_steps = labelled = 0.0
    evals: set[tuple[str, str, str]] = set()
    spec: dict[str, RunSpec] = {}
    semi_spec = None
    for s in specs:
        cfg = s.config
        for name in cfg.eval_sets:
            spec.setdefault(name, s)
        if cfg.semi_train is not None and cfg.semi is not None:
            semi_spec = semi_spec or s
        if s.run_id in recorded:
            continue
        evals |= {k for k in _eval_keys(out, s) if k not in done_evals}
        if cfg.train is None or cfg.backbone is None:
            continue
        folder = model_dir(out, s)
        train, val = size(s, cfg.train_set), size(s, (cfg.train_set[0], VAL_SPLIT))
        if folder.name not in models:
            models.add(folder.name)
            left = cfg.train.epochs - _done(folder, cfg.train.epochs, left_in)
            train_steps[cfg.backbone] += left * steps_per_epoch(train, cfg.train)
            validated[cfg.backbone] += left * val
        if cfg.semi is None or cfg.semi_train is None or cfg.unlabelled_set is None or (stage := semi_dir(out, s)) in stages:
            continue
        stages.add(stage)
        epochs = cfg.semi_train.epochs
        done = _done(stage, epochs, left_in)
        semi_steps += (epochs - done) * steps_per_epoch(train, cfg.semi_train)
        validated[cfg.backbone] += (epochs - done) * val
        frames = size(s, cfg.unlabelled_set)
        labelled += (epochs - max(done, 1)) * frames  # every epoch relabels; the first pass is the pre-trained network's
        kept = left_in is not None and (done > 0 or any((folder / "passes").glob("*.npz")))
        if not kept and folder not in first_passes:
            first_passes.add(folder)
            labelled += frames
    sizes = {name: size(s, s.config.eval_sets[name]) for name, s in spec.items()}
    counts = dict(Counter(name for _, name, _ in evals))
    return Work(seeds, dict(train_steps), dict(validated), semi_steps, labelled, counts, sizes, spec, semi_spec)


def sweep_parts(work: Work, units: Mapping[str, float], sizes: Mapping[str, float] | None = None) -> dict[str, float]:
    """Hours of each part of `work` at `units` (seconds per unit: ``train step <backbone>``, ``val
    sample <backbone>``, ``label frame``, ``semi step``, ``eval sample <set>``) with each set
    evaluated on `sizes` samples (default its own size): ``training``, ``validation``, ``semi``
    (labelling passes and steps) and ``eval <set>``."""
    sizes = {**work.set_sizes, **(sizes or {})}
    parts = {
        "training": sum(n * units[f"train step {b}"] for b, n in work.train_steps.items()),
        "validation": sum(n * units[f"val sample {b}"] for b, n in work.validated.items()),
        "semi": work.labelled_frames * units.get("label frame", 0.0) + work.semi_steps * units.get("semi step", 0.0),
    }
    parts |= {f"eval {name}": count * sizes[name] * units[f"eval sample {name}"] for name, count in work.evaluations.items()}
    return {k: v / 3600 for k, v in parts.items()}


def sweep_hours(work: Work, units: Mapping[str, float], sizes: Mapping[str, float] | None = None) -> float:
    """Hours of `work` at `units` with each set evaluated on `sizes` samples (default its own size)."""
    return sum(sweep_parts(work, units, sizes).values())


def units_file(out: Path, profile: SweepProfile) -> Path:
    """Where ``bench.studies.power`` keeps the unit costs it measured at `profile`."""
    return Path(out) / "power" / profile.name / "units.csv"


def read_units(path: Path) -> tuple[dict[str, float], str]:
    """Seconds per unit from a ``units.csv``, and where they were measured (``c226b63 on AMD EPYC``);
    ValueError naming the file and row that cannot be read."""
    try:
        with path.open(newline="", encoding="utf-8") as f:
            rows = list(csv.DictReader(f))
        units = {r["unit"]: float(r["seconds"]) for r in rows}
    except (OSError, UnicodeDecodeError, csv.Error, KeyError, TypeError, ValueError) as err:
        raise ValueError(f"{path}: unreadable unit costs ({err})") from None
    where = sorted({f"{short_commit(r.get('commit') or '?')} on {r.get('cpu') or 'an unnamed CPU'}" for r in rows})
    return units, ", ".join(where)
