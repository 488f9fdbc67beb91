"""The records a claim reads: each run's own record or, failing that, the record of its row and seed
that agrees on the config keys it holds (`matching_records`, `legacy_note`), and a claim side's
per-sample values from them."""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

import numpy as np

from bench.core.experiments import SweepProfile, get_experiment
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


@dataclass(frozen=True)
class Recorded:
    """An experiment's records at a profile, by row; `legacy` of them matched by the config keys they
    hold, not by run id: written before the config gained `missing`, or evaluated with settings the
    profile has changed since (`changed`: key -> (recorded, now) values)."""

    rows: dict[str, list[RunRecord]]
    legacy: int = 0
    missing: frozenset[str] = frozenset()
    changed: Mapping[str, frozenset[tuple[str, str]]] = field(default_factory=dict)


EVALUATION_KEYS = ("eval.", "image_eval.")  # settings a profile may change after its runs were trained and evaluated


def _flat(config: Mapping, prefix: str = "") -> dict[str, object]:
    out: dict[str, object] = {}
    for k, v in config.items():
        out |= _flat(v, f"{prefix}{k}.") if isinstance(v, Mapping) else {f"{prefix}{k}": v}
    return out


def _differences(held: Mapping[str, object], want: Mapping[str, object]) -> dict[str, tuple[str, str]] | None:
    """The evaluation settings where a record's config (`held`) differs from a run's (`want`); None
    where they differ in anything else the record holds (another model, training or data)."""
    diff = {k: (str(v), str(want.get(k))) for k, v in held.items() if k not in want or want[k] != v}
    return diff if all(k.startswith(EVALUATION_KEYS) and k in want for k in diff) else None


def matching_records(store: RunStore, experiment: str, profile: SweepProfile, seeds: int) -> Recorded:
    """Each run of `experiment` at `profile` (seeds < `seeds`): its own record, or else the record of
    its row and seed that agrees with the run's config on every key the record holds, evaluation
    settings (`EVALUATION_KEYS`) excepted; the fewest such differences first, then the latest. A
    record written before the config gained a field (the world variant, a per-set refinement) lacks
    it and ran with the field's legacy value, so the committed records stay readable by later code;
    `Recorded` says what differs."""
    specs = get_experiment(experiment).specs(profile, seeds)
    ids = {spec.run_id for spec in specs}
    pool = [r for r in store.records(experiment) if r.run_id not in ids]
    rows: dict[str, list[RunRecord]] = {}
    legacy, missing, changed = 0, set(), {}
    for spec in specs:
        if store.has(spec):
            rows.setdefault(spec.name, []).append(store.read(spec))
            continue
        want = _flat(spec.config_json)
        near = [
            (d, r)
            for r in pool
            if (r.name, r.seed) == (spec.name, spec.seed) and (d := _differences(_flat(r.config_json), want)) is not None
        ]
        if not near:
            continue
        diff, found = min(near, key=lambda dr: (len(dr[0]), -datetime.fromisoformat(dr[1].finished).timestamp()))
        rows.setdefault(spec.name, []).append(found)
        legacy += 1
        missing |= set(want) - set(_flat(found.config_json))
        for k, pair in diff.items():
            changed.setdefault(k, set()).add(pair)
    return Recorded(rows, legacy, frozenset(missing), {k: frozenset(v) for k, v in changed.items()})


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
    return np.stack(arrays), ids


def _accepted_labels(records: dict[str, list[RunRecord]], claim: Claim) -> None:
    for side in (claim.a, claim.b):
        for r in records.get(side.row, []):
            history = r.extra.semi_history
            if history and not any(h.stage.get("pseudo_accepted", 0) > 0 for h in history):
                raise NotTestable(
                    f"{side.row!r} seed {r.seed}: the filters accepted no pseudo label, so the semi-supervised stage did not run"
                )


def records_of(store: RunStore, profile: SweepProfile, seeds: int) -> Callable[[str], Recorded]:
    """`matching_records` of each experiment, read once."""
    return functools.cache(lambda experiment: matching_records(store, experiment, profile, seeds))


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
