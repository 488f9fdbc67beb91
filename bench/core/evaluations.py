"""Evaluations shared between runs: a network evaluated on a set with given settings is one record,
whichever experiments show it (Table 1's GCN-Contact and Table 4b's d = 4 are the same model on the
same sets, so they show the same numbers).

Layout: ``<out>/evals/<dataset>-<split>/<network>-<hash>.json``. The hash is of what decides the
evaluation: the network (its model folder, which hashes everything that trained it, and its
semi-supervised stage; or an untrained network's backbone, config and seed; or the oracle), the
seed (refinement restarts are drawn from it), the network's weights (`weights_digest`: a model
folder retrained after its checkpoint was lost, on another CPU say, may hold other weights, and its
evaluations are then made again rather than mixed), the set's content fingerprint, the evaluation
settings and the device type. A record holds the metrics, the per-sample values, the seconds the
evaluation took, and the code and machine it ran on (`versions`, `commit`). Writes are atomic and
happen under the record's lock, so two workers that need one evaluation compute it once; a corrupt
record raises naming its file. `reevaluate` (the sweep's ``--force``: a token of that sweep) computes
and replaces every record that sweep did not make (a corrupt one too), and shares those it makes
itself: each of them holds the token (``forced``).
An evaluation interrupted part-way (a killed sweep) keeps its batches in ``<record>.partial`` and
the next sweep goes on from its next batch with the same result (`s2contact.refine.evaluate`).
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Callable, Mapping
from dataclasses import asdict
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import torch

from bench.core.store import RecordError, running_commit, slug, versions
from s2contact.train.stages import EvaluationOf, SetEvaluation
from s2contact.util.io import generation_lock, write_text_atomic

FORMAT = "s2contact-eval/1"
PARTIAL = ".partial"  # an evaluation part-way, beside its record-to-be (git-ignored)


class EvaluationStore:
    """The shared evaluations of one network (`network`: what identifies it, JSON data; `label` a
    readable name for its files) at `seed` on `device`, under ``<out>/evals``. `reevaluate`, a forced
    sweep's token: a record not made by that sweep is made again."""

    def __init__(self, out: Path, network: Mapping[str, Any], label: str, seed: int, device: torch.device, reevaluate: str | None = None):
        self.root = Path(out) / "evals"
        self.network, self.label, self.seed, self.device, self.reevaluate = dict(network), label, seed, device, reevaluate

    def key(self, of: EvaluationOf) -> dict[str, Any]:
        """Everything the evaluation depends on (its file name hashes this); an oracle's has no weights."""
        return {
            "network": self.network,
            "seed": self.seed,
            "set": [of.dataset.name, of.dataset.split],
            "fingerprint": of.fingerprint,
            "eval": asdict(of.cfg),
            "device": self.device.type,
        } | ({} if of.weights is None else {"weights": of.weights})

    def path(self, of: EvaluationOf) -> Path:
        digest = hashlib.sha1(json.dumps(self.key(of), sort_keys=True).encode()).hexdigest()[:12]
        return self.root / f"{slug(of.dataset.name)}-{slug(of.dataset.split)}" / f"{slug(self.label)}-{digest}.json"

    def evaluate_once(self, of: EvaluationOf, compute: Callable[[Path | None], SetEvaluation]) -> tuple[SetEvaluation, str]:
        """The kept evaluation, or `compute(progress)` written first; and its id (the path under
        ``evals/``). `progress` (``<record>.partial``, beside the record) keeps an interrupted
        evaluation's batches, so that the next sweep goes on from there; it goes once the record is written."""
        path = self.path(of)
        eval_id = str(path.relative_to(self.root).with_suffix(""))
        partial = path.with_suffix(PARTIAL)
        with generation_lock(path):  # another worker needing the same evaluation waits, then reads it
            if path.is_file() and not self.stale(path):
                partial.unlink(missing_ok=True)  # one a kill left between the record and its removal
                return _read(path), eval_id
            if self.reevaluate is not None:
                partial.unlink(missing_ok=True)  # --force: from the start
            evaluation = compute(partial)
            record = {
                "format": FORMAT,
                "key": self.key(of),
                "metrics": {k: None if math.isnan(v) else float(v) for k, v in evaluation.metrics.items()},
                "per_sample": dict(evaluation.per_sample),
                "seconds": evaluation.seconds,
                "versions": versions(),
                "commit": running_commit(),
                "finished": datetime.now(UTC).isoformat(timespec="seconds"),
            } | ({} if self.reevaluate is None else {"forced": self.reevaluate})
            write_text_atomic(path, json.dumps(record, indent=1, allow_nan=False, ensure_ascii=False) + "\n")
            partial.unlink(missing_ok=True)
            return _read(path), eval_id

    def stale(self, path: Path) -> bool:
        """Whether the record at `path` is made again: under ``--force``, unless the forced sweep made
        it (its ``forced`` token; no clocks compared, so workers on other hosts agree). A record that
        cannot be read is stale there, so ``--force`` repairs it."""
        if self.reevaluate is None:
            return False
        try:
            record = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, ValueError):
            return True
        return not isinstance(record, dict) or record.get("forced") != self.reevaluate


def _read(path: Path) -> SetEvaluation:
    """A kept evaluation as it reads back (NaN where the file has null), or RecordError naming it."""
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
        if record.get("format") != FORMAT:
            raise ValueError(f"format {record.get('format')!r}, expected {FORMAT!r}")
        metrics = {k: math.nan if v is None else float(v) for k, v in record["metrics"].items()}
        return SetEvaluation(metrics, record["per_sample"], float(record["seconds"]))
    except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError, AttributeError) as err:
        raise RecordError(f"corrupt evaluation record {path}: {err}; delete it to evaluate again") from None
