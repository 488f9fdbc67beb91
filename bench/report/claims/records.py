"""A claim side's per-sample values from the records it reads (`bench.core.recorded.matching_records`),
and `legacy_note`, the sentence on the records read by the config keys they hold."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from bench.core.experiments import SweepProfile, get_experiment
from bench.core.recorded import records_of
from bench.core.store import RunRecord, RunStore
from bench.report.claims.curves import CURVES
from bench.report.claims.paper import CLAIMS, Claim, Side
from bench.report.claims.verdicts import NotTestable


def _columns(per_sample: Mapping[str, list], key: str) -> list[str]:
    """The per-sample columns a metric averages: ``add_avg`` is the mean of the per-object ADDs."""
    if key.endswith("add_avg"):
        prefix = key[: -len("avg")]
        return sorted(k for k in per_sample if k.startswith(prefix) and k != key)
    return [key]


def _side_values(records: dict[str, list[RunRecord]], exp: str, side: Side) -> tuple[np.ndarray, list[str]]:
    """(seeds, samples, columns) of one side, and the sample ids (a curve statistic: one "sample")."""
    rows = [v.name for v in get_experiment(exp).variants]
    if side.row not in rows:
        raise ValueError(f"claim refers to row {side.row!r}, which experiment {exp!r} does not have; its rows: {', '.join(rows)}")
    runs = records.get(side.row, [])
    if not runs:
        raise NotTestable(f"{exp}: row {side.row!r} not run")
    if side.metric in CURVES:
        return np.array([[[CURVES[side.metric](r)]] for r in runs]), ["curve"]
    set_name, _, key = side.metric.partition("_")
    arrays, ids = [], None
    for r in runs:
        per = (r.extra.per_sample or {}).get(set_name)
        if per is None:
            raise NotTestable(f"{exp}: the records of {side.row!r} predate per-sample values (rerun them)")
        cols = _columns(per, key)
        if not cols or any(c not in per for c in cols):
            raise ValueError(f"{exp}: metric {side.metric!r} is not in the records of {side.row!r}")
        ids = ids or per["id"]
        if per["id"] != ids:
            raise NotTestable(f"{exp}: the seeds of {side.row!r} were evaluated on different samples")
        arrays.append(np.array([[np.nan if v is None else v for v in per[c]] for c in cols], dtype=float).T)
    if not ids:
        raise NotTestable(f"{exp}: the records of {side.row!r} hold no {set_name} samples")
    return np.stack(arrays), ids


def _accepted_labels(records: dict[str, list[RunRecord]], claim: Claim) -> None:
    for side in (claim.a, claim.b):
        for r in records.get(side.row, []):
            history = r.extra.semi_history
            if history and not any(h.stage.get("pseudo_accepted", 0) > 0 for h in history):
                raise NotTestable(
                    f"{side.row!r} seed {r.seed}: the filters accepted no pseudo label, so the semi-supervised stage did not run"
                )


def legacy_note(out: Path, profile: SweepProfile, seeds: int) -> str:
    """A sentence on the records matched by the keys they hold (`matching_records`), or ""."""
    recorded = records_of(RunStore(out / "runs"), profile, seeds)
    found = [recorded(e) for e in sorted({c.experiment for c in CLAIMS} | {c.b_experiment for c in CLAIMS if c.b_experiment})]
    legacy, missing = sum(r.legacy for r in found), sorted(set().union(*(r.missing for r in found)))
    if not legacy:
        return ""
    changed: dict[str, set[tuple[str, str]]] = {}
    for r in found:
        for k, pairs in r.changed.items():
            changed.setdefault(k, set()).update(pairs)
    # a stage's refinement field once (refine.asym), a per-set map by its name (eval_set_refine)
    roots = sorted({".".join(k.split(".")[-2:]) if k.count(".") == 2 and k.split(".")[1] == "refine" else k.split(".")[0] for k in missing})
    now = "; ".join(f"`{k}` " + ", ".join(f"{old} (now {new})" for old, new in sorted(v)) for k, v in sorted(changed.items()))
    return (
        f"{legacy} records are read by the config keys they hold, not by run id: written before the config gained "
        f"{', '.join(f'`{k}`' for k in roots)}, they ran with those fields' legacy values (world v1)"
        + (f", and they were evaluated with settings the profile has changed since: {now}." if now else ".")
    )
