"""The run store: one JSON record per finished run, written atomically.

A sweep asks ``store.has(spec)`` before running and ``store.write(spec, ...)`` after; each record goes
through `s2contact.util.io.write_text_atomic` (a temporary file in the same folder, then ``os.replace``), so
a sweep killed at any moment loses at most the run in flight and no record is ever half written. A
temporary file left behind by a hard kill (``.<name>.json.<random>.tmp``) is never read as a record.

Layout: ``<root>/<experiment>/<slug(name)>-s<seed>-<hash>.json``; the run id is that path relative to
`root` without ``.json``. The hash is the first 10 hex digits of the SHA-1 of the canonical JSON (sorted
keys, no whitespace) of ``{"config": config, "seed": seed}``: the same spec gives the same id in every
process, any change to the config (including ``1`` versus ``1.0``) or the seed gives a new one.

Values: a spec's config is a typed `RunConfig` and a record's ``extra`` a `RunExtra`; both are written
as JSON (their values must be JSON data: dicts with string keys, lists/tuples, str, int, float, bool,
None; numpy scalars are converted), and read back typed as a `RunRecord`. Metrics and timings are
``{str: number or None}``. Non-finite
numbers: NaN (and None) is stored as JSON ``null`` and a ``null`` metric or timing reads back as
``float("nan")``; ±inf is rejected. Anything else (a tensor, a string, a bool) is rejected with an error
naming the key before anything touches the disk.

Record format ``s2contact-run/1``::

    {"format", "experiment", "name", "run_id", "seed", "config", "metrics", "timings", "extra",
     "versions": {"python", "torch", "numpy", "s2contact-bench", "platform", "cpu_count", "device",
                  "cpu_model", "cpu_isa", "torch_kernels", "kernel_limits": {var: level | None},
                  "threads", "packages": {name: version}},
     "commit": "<40 hex>[+dirty]" | "unknown", "finished": "<ISO 8601 UTC>"}

``versions["device"]`` is the CUDA device name when CUDA is available, else None; ``commit`` is
``git rev-parse HEAD`` of the checkout holding this package, with ``+dirty`` when ``git status
--porcelain`` lists a change to the code that makes results (`CODE_PATHS`: modified, staged or
untracked-and-not-ignored files there; results, tests and docs do not count, so a sweep's own new
records do not mark its later runs dirty), and ``unknown`` outside a git checkout or without git.
"""

from __future__ import annotations

import copy
import functools
import hashlib
import importlib.metadata
import json
import logging
import math
import os
import re
import subprocess
import sys
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from bench.core.run_config import RunConfig
from s2contact.train.stages import RunExtra
from s2contact.util.io import generation_lock, write_text_atomic
from s2contact.util.safe_pickle import LoaderError

log = logging.getLogger(__name__)

FORMAT = "s2contact-run/1"
RECORD_KEYS = (
    "format",
    "experiment",
    "name",
    "run_id",
    "seed",
    "config",
    "metrics",
    "timings",
    "extra",
    "versions",
    "commit",
    "finished",
)
HASH_DIGITS = 10
_EXPERIMENT_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")
_RUN_ID_RE = re.compile(rf"^[A-Za-z0-9][A-Za-z0-9._-]*/[A-Za-z0-9._-]*-s-?\d+-[0-9a-f]{{{HASH_DIGITS}}}$")


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """A JSON object whose keys are each given once (a duplicated key is ambiguous: refused)."""
    out = dict(pairs)
    if len(out) != len(pairs):
        seen: set[str] = set()
        dup = next(k for k, _ in pairs if k in seen or seen.add(k))
        raise ValueError(f"key {dup!r} is given twice")
    return out


class RecordError(LoaderError):
    """A run record that cannot be used: invalid JSON, missing keys or not matching its file name."""


def slug(name: str) -> str:
    """A file-name-safe form of a row name: ``K=5`` -> ``K5``, ``K*=10`` -> ``Kstar10``,
    ``w/o L_SSIM`` -> ``w-o-L_SSIM``. Only a label: the id's hash is what tells configs apart."""
    text = name.replace("*", "star").replace("=", "").replace("+", "plus")
    text = re.sub(r"[^A-Za-z0-9._-]+", "-", text)
    text = re.sub(r"-{2,}", "-", text).strip("-.")
    return text or "run"


def _plain(value: Any, where: str, *, numbers_only: bool = False) -> Any:
    """`value` as plain JSON data (NaN -> None), or TypeError / ValueError naming `where`."""
    if value is None:
        return None
    if not numbers_only and isinstance(value, (str, bool)):
        return value
    if isinstance(value, bool) or isinstance(value, str):
        raise TypeError(f"{where} must be a number or None, got {type(value).__name__} {value!r}")
    if isinstance(value, int) or _is_numpy_integer(value):
        return float(value) if numbers_only else int(value)
    if isinstance(value, float) or _is_numpy_floating(value):
        x = float(value)
        if math.isnan(x):
            return None
        if math.isinf(x):
            raise ValueError(f"{where} is {x}: infinite values cannot be stored (NaN is stored as null)")
        return x
    if numbers_only:
        hint = " (call .item() on a one-element tensor or array)" if hasattr(value, "item") else ""
        raise TypeError(f"{where} must be a number or None, got {type(value).__module__}.{type(value).__name__}{hint}")
    if isinstance(value, Mapping):
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise TypeError(f"{where} has a non-string key {k!r} ({type(k).__name__}); JSON keys are strings")
            out[k] = _plain(v, f"{where}[{k!r}]")
        return out
    if isinstance(value, (list, tuple)):
        return [_plain(v, f"{where}[{i}]") for i, v in enumerate(value)]
    hint = " (call .item() or .tolist() first)" if hasattr(value, "tolist") else ""
    raise TypeError(f"{where} is not JSON data: {type(value).__module__}.{type(value).__name__}{hint}")


def _is_numpy_integer(value: Any) -> bool:
    np = sys.modules.get("numpy")
    return np is not None and isinstance(value, np.integer)


def _is_numpy_floating(value: Any) -> bool:
    np = sys.modules.get("numpy")
    return np is not None and isinstance(value, np.floating)


def _canonical(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False)


def _numbers(values: Mapping[str, Any] | None, what: str) -> dict[str, float | None]:
    if values is None:
        return {}
    if not isinstance(values, Mapping):
        raise TypeError(f"{what} must be a dict of name -> number, got {type(values).__name__}")
    out: dict[str, float | None] = {}
    for k, v in values.items():
        if not isinstance(k, str):
            raise TypeError(f"{what} has a non-string key {k!r}")
        out[k] = _plain(v, f"{what}[{k!r}]", numbers_only=True)
    return out


@dataclass(frozen=True, eq=False)
class RunSpec:
    """What a run is, before it runs: its experiment, row name, typed config and seed. The run id
    hashes the config's JSON (`RunConfig.to_json`), so the same spec has the same id everywhere.
    `recorded` is the config JSON a record holds, where it was read from one: a record written
    before a config gained a field lacks it, and keeps its id (its typed config has the default,
    which is what that code did)."""

    experiment: str
    name: str
    config: RunConfig
    seed: int
    recorded: dict | None = field(default=None, repr=False, compare=False)
    _json: dict = field(init=False, repr=False, compare=False)  # the config as hashed and recorded

    def __post_init__(self) -> None:
        if not isinstance(self.experiment, str) or not _EXPERIMENT_RE.match(self.experiment):
            raise ValueError(f"experiment must be a folder name ([A-Za-z0-9._-], no '/'), got {self.experiment!r}")
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"name must be a non-empty string, got {self.name!r}")
        if isinstance(self.seed, bool) or not (isinstance(self.seed, int) or _is_numpy_integer(self.seed)):
            raise TypeError(f"seed must be an int, got {type(self.seed).__name__} {self.seed!r}")
        if not isinstance(self.config, RunConfig):
            raise TypeError(f"config must be a RunConfig, got {type(self.config).__name__}")
        object.__setattr__(self, "seed", int(self.seed))
        config = self.config.to_json() if self.recorded is None else self.recorded
        object.__setattr__(self, "_json", _plain(config, f"config of {self.experiment}/{self.name}"))

    def __eq__(self, other: object) -> bool:  # one run id, one run (a config read back from JSON may hold lists for tuples)
        return isinstance(other, RunSpec) and self.run_id == other.run_id

    def __hash__(self) -> int:
        return hash(self.run_id)

    @property
    def config_json(self) -> dict:
        """The config as plain JSON data: what the record holds and the id hashes (a copy)."""
        return copy.deepcopy(self._json)

    @property
    def config_hash(self) -> str:
        blob = _canonical({"config": self._json, "seed": self.seed})
        return hashlib.sha1(blob.encode("ascii")).hexdigest()[:HASH_DIGITS]

    @property
    def run_id(self) -> str:
        return f"{self.experiment}/{slug(self.name)}-s{self.seed}-{self.config_hash}"


@dataclass(frozen=True)
class RunRecord:
    """One finished run as its JSON file holds it (format ``s2contact-run/1``), typed: the spec it
    ran, what it measured (NaN where the file has null), and the code and machine it ran on."""

    experiment: str
    name: str
    run_id: str
    seed: int
    config: RunConfig
    metrics: Mapping[str, float]
    timings: Mapping[str, float]
    extra: RunExtra
    versions: Mapping[str, Any]
    commit: str
    finished: str
    config_json: dict  # the config as the file holds it (the run id hashes it)

    @property
    def spec(self) -> RunSpec:
        return RunSpec(self.experiment, self.name, self.config, self.seed, recorded=self.config_json)

    def to_json(self) -> dict[str, Any]:
        """The record as written: `from_json(to_json())` is the same record."""
        return {
            "format": FORMAT,
            "experiment": self.experiment,
            "name": self.name,
            "run_id": self.run_id,
            "seed": self.seed,
            "config": self.spec.config_json,
            "metrics": {k: None if math.isnan(v) else v for k, v in self.metrics.items()},
            "timings": {k: None if math.isnan(v) else v for k, v in self.timings.items()},
            "extra": self.extra.to_json(),
            "versions": dict(self.versions),
            "commit": self.commit,
            "finished": self.finished,
        }

    @classmethod
    def from_json(cls, record: Any, path: Path | str) -> RunRecord:
        """Check and type the JSON object `record` read from `path`; `RecordError` naming the file."""
        if not isinstance(record, dict):
            raise RecordError(f"corrupt run record {path}: not a JSON object")
        missing = [k for k in RECORD_KEYS if k not in record]
        if missing:
            raise RecordError(f"corrupt run record {path}: missing {', '.join(missing)}")
        if record["format"] != FORMAT:
            raise RecordError(f"run record {path} has format {record['format']!r}, expected {FORMAT!r}")
        if not isinstance(record["name"], str) or isinstance(record["seed"], bool) or not isinstance(record["seed"], int):
            raise RecordError(f"corrupt run record {path}: name must be a string and seed an int")
        run_id = record["run_id"]
        if not isinstance(run_id, str) or not _RUN_ID_RE.match(run_id):
            raise RecordError(f"corrupt run record {path}: field 'run_id' is {run_id!r}, not <experiment>/<slug>-s<seed>-<hash>")
        if record["seed"] < 0 or not run_id.rsplit("-", 2)[-2] == f"s{record['seed']}":
            raise RecordError(f"corrupt run record {path}: field 'seed' is {record['seed']}, its run id {run_id!r} says otherwise")
        if record["experiment"] != run_id.split("/", 1)[0]:
            got = record["experiment"]
            raise RecordError(f"corrupt run record {path}: field 'experiment' is {got!r}, its run id {run_id!r} says otherwise")
        numbers = {}
        for key in ("metrics", "timings"):
            values = record[key]
            plain = lambda v: v is None or (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v))  # noqa: E731
            if not isinstance(values, dict) or not all(plain(v) for v in values.values()):
                bad = next((f"{k}={v!r}" for k, v in values.items() if not plain(v)), "") if isinstance(values, dict) else ""
                raise RecordError(f"corrupt run record {path}: {key} is not a dict of finite numbers or null{f' ({bad})' if bad else ''}")
            numbers[key] = {k: float("nan") if v is None else float(v) for k, v in values.items()}
        if not isinstance(record["extra"], dict) or not isinstance(record["config"], dict):
            raise RecordError(f"corrupt run record {path}: config and extra must be JSON objects")
        if not isinstance(record["versions"], dict):
            raise RecordError(f"corrupt run record {path}: field 'versions' must be a JSON object (the environment it ran in)")
        for key in ("commit", "finished"):
            if not isinstance(record[key], str):
                raise RecordError(f"corrupt run record {path}: field {key!r} must be a string, got {type(record[key]).__name__}")
        try:
            datetime.fromisoformat(record["finished"])
        except ValueError:
            raise RecordError(f"corrupt run record {path}: field 'finished' is {record['finished']!r}, not an ISO 8601 time") from None
        try:
            config = RunConfig.from_json(record["config"])
            extra = RunExtra.from_json(record["extra"], f"run record {path}")
        except (ValueError, TypeError, AttributeError) as err:  # AttributeError: a list where a section's dict belongs
            raise RecordError(f"corrupt run record {path}: {err}") from None
        return cls(
            experiment=record["experiment"],
            name=record["name"],
            run_id=record["run_id"],
            seed=record["seed"],
            config=config,
            metrics=numbers["metrics"],
            timings=numbers["timings"],
            extra=extra,
            versions=record["versions"],
            commit=record["commit"],
            finished=record["finished"],
            config_json=record["config"],
        )


@functools.lru_cache(maxsize=1)
def versions() -> dict[str, Any]:
    """Library versions and the machine, as recorded in every run record: what `bench.verify`
    compares when two machines disagree (`bench.core.machine`)."""
    import numpy
    import torch

    from bench.core.machine import machine

    try:
        bench = importlib.metadata.version("s2contact-bench")
    except importlib.metadata.PackageNotFoundError:
        bench = "unknown"
    return {"torch": torch.__version__, "numpy": numpy.__version__, "s2contact-bench": bench, **machine()}


REFERENCE_DIR = Path(__file__).resolve().parents[2] / "results"  # the maintainers' committed results (a source checkout)
USER_DIR = Path("outputs")  # where a user's commands write by default (git-ignored); --out results updates the reference

CODE_PATHS = ("backbones", "s2contact", "bench", "pyproject.toml", "constraints.txt")


def git_commit(where: str | os.PathLike[str] | None = None) -> str:
    """``git rev-parse HEAD`` of the checkout holding `where` (default: this package), with ``+dirty``
    when ``git status --porcelain`` lists a change under `CODE_PATHS`; ``unknown`` when that is not
    a git checkout."""
    cwd = Path(where) if where is not None else Path(__file__).resolve().parent

    def git(*args: str) -> str:
        return subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, check=True, timeout=30).stdout.strip()

    try:
        head = git("rev-parse", "HEAD")
        dirty = git("status", "--porcelain", "--", *(f":(top){p}" for p in CODE_PATHS)) != ""
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    if not re.fullmatch(r"[0-9a-f]{40,64}", head):
        return "unknown"
    return head + ("+dirty" if dirty else "")


@functools.cache
def running_commit() -> str:
    """The commit of the code this process runs: `git_commit()` when first asked (every `RunStore`
    asks when it is opened, before any run), so a commit made while a long sweep runs is not
    claimed by the records of code loaded before it."""
    return git_commit()


def short_commit(commit: str) -> str:
    """A record's commit as tables print it: 12 hex characters, ``+dirty`` kept."""
    return commit[:12] + ("+dirty" if commit.endswith("+dirty") else "")


class RunStore:
    """Run records under `root` (e.g. ``results/runs``), one JSON file per run."""

    def __init__(self, root: str | os.PathLike[str]) -> None:
        self.root = Path(root)
        self.commit = running_commit()  # what this process's records name as their code

    def __repr__(self) -> str:
        return f"RunStore({str(self.root)!r})"

    @staticmethod
    def _run_id(spec_or_id: RunSpec | str) -> str:
        if isinstance(spec_or_id, RunSpec):
            return spec_or_id.run_id
        if isinstance(spec_or_id, str) and _RUN_ID_RE.match(spec_or_id):
            return spec_or_id
        raise ValueError(f"not a RunSpec or run id (<experiment>/<slug>-s<seed>-<hash>): {spec_or_id!r}")

    def path(self, spec_or_id: RunSpec | str) -> Path:
        return self.root / f"{self._run_id(spec_or_id)}.json"

    def has(self, spec_or_id: RunSpec | str) -> bool:
        """True when a complete record exists; a corrupt one raises `RecordError` (remove it to rerun)."""
        path = self.path(spec_or_id)
        if not path.is_file():
            if path.exists() or path.is_symlink():
                raise RecordError(f"run record {path} is not a file; remove it to rerun the run")
            return False
        self._load(path, self._run_id(spec_or_id))
        return True

    def write(self, spec: RunSpec, metrics: Mapping[str, Any], timings: Mapping[str, Any], extra: RunExtra | None = None) -> Path:
        """Write (or replace) the record of `spec` atomically; every value is checked first."""
        if not isinstance(spec, RunSpec):
            raise TypeError(f"spec must be a RunSpec, got {type(spec).__name__}")
        if extra is not None and not isinstance(extra, RunExtra):
            raise TypeError(f"extra of {spec.run_id} must be a RunExtra, got {type(extra).__name__}")
        record = {
            "format": FORMAT,
            "experiment": spec.experiment,
            "name": spec.name,
            "run_id": spec.run_id,
            "seed": spec.seed,
            "config": spec.config_json,
            "metrics": _numbers(metrics, f"metrics of {spec.run_id}"),
            "timings": _numbers(timings, f"timings of {spec.run_id}"),
            "extra": _plain(RunExtra().to_json() if extra is None else extra.to_json(), f"extra of {spec.run_id}"),
            "versions": versions(),
            "commit": self.commit,
            "finished": datetime.now(UTC).isoformat(timespec="seconds"),
        }
        text = json.dumps(record, indent=2, allow_nan=False, ensure_ascii=False) + "\n"
        return write_text_atomic(self.path(spec), text)

    def spec(self, run_id: str) -> RunSpec:
        """The spec of the recorded run `run_id` (to rebuild its network or rerun it)."""
        return self.read(run_id).spec

    def read(self, spec_or_id: RunSpec | str) -> RunRecord:
        """The record of `spec_or_id`; FileNotFoundError or `RecordError`, naming the file, otherwise.
        ``null`` metrics and timings come back as NaN."""
        run_id = self._run_id(spec_or_id)
        path = self.path(run_id)
        if not path.is_file():
            raise FileNotFoundError(f"no run record {path} (run id {run_id})")
        return self._load(path, run_id)

    def records(self, experiment: str | None = None) -> list[RunRecord]:
        """Every record (of one experiment), sorted by (experiment, name, seed, run id); a corrupt file
        raises `RecordError` naming it. Temporary files of interrupted writes are ignored."""
        if experiment is not None and not _EXPERIMENT_RE.match(experiment):
            raise ValueError(f"not an experiment name: {experiment!r}")
        if not self.root.is_dir():
            return []
        folders = [self.root / experiment] if experiment is not None else sorted(p for p in self.root.iterdir() if p.is_dir())
        out = []
        for folder in folders:
            for path in sorted(folder.glob("*.json")):
                if path.name.startswith("."):
                    continue
                out.append(self._load(path, f"{folder.name}/{path.stem}"))
        return sorted(out, key=lambda r: (r.experiment, r.name, r.seed, r.run_id))

    def raw_records(self, experiment: str) -> list[tuple[str, dict[str, Any]]]:
        """(run id, JSON object) of every record file of `experiment` that parses as a JSON object,
        unchecked: for pruning records made with a config layout that `RunRecord` no longer reads.
        A file that does not is logged and left alone."""
        if not _EXPERIMENT_RE.match(experiment):
            raise ValueError(f"not an experiment name: {experiment!r}")
        out = []
        for path in sorted((self.root / experiment).glob("[!.]*.json")):
            try:
                data = json.loads(path.read_text(encoding="utf-8"))
            except (UnicodeDecodeError, json.JSONDecodeError, OSError) as err:
                log.warning("%s: not a readable run record, left alone (%s)", path, err)
                continue
            if isinstance(data, dict):
                out.append((f"{experiment}/{path.stem}", data))
            else:
                log.warning("%s: not a run record (a JSON %s, not an object), left alone", path, type(data).__name__)
        return out

    @contextmanager
    def claim(self, spec: RunSpec, force: bool = False) -> Iterator[bool]:
        """Hold the run's claim (an ``flock`` on ``.<record>.lock`` beside its record) for the block;
        yields True when the run still has to be done, False when another process recorded it while
        this one waited. Two sweeps, or two executors, on one store so evaluate each run once.
        `force` (``--force``): True even when recorded, the old record kept until the new one
        replaces it."""
        with generation_lock(self.path(spec)):
            yield force or not self.has(spec)

    def remove(self, spec_or_id: RunSpec | str) -> None:
        """Delete the record (for ``--prune``); no error when there is none."""
        self.path(spec_or_id).unlink(missing_ok=True)

    def _load(self, path: Path, run_id: str) -> RunRecord:
        try:
            data = json.loads(path.read_text(encoding="utf-8"), object_pairs_hook=_unique_keys)
        except (UnicodeDecodeError, ValueError) as e:
            raise RecordError(f"corrupt run record {path}: not valid JSON ({e}); delete it to rerun the run") from None
        except OSError as e:
            raise RecordError(f"run record {path} cannot be read ({e.strerror or e})") from None
        record = RunRecord.from_json(data, path)
        if record.run_id != run_id:
            raise RecordError(f"run record {path} holds run id {record.run_id!r}, not {run_id!r}")
        return record
