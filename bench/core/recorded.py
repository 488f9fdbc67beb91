"""The records an experiment's runs read: each run's own record or, failing that, the record of its
row and seed that agrees on every config key it holds (`matching_records`): records written before
the config gained a field, or evaluated with settings a profile has changed since, stay readable by
later code, and `Recorded` says what differs. Store logic: the claims, the studies and the tests
read records through it."""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from datetime import datetime

from bench.core.configs import dotted
from bench.core.experiments import SweepProfile, get_experiment
from bench.core.store import RunRecord, RunStore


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
# the training settings: records that differ in them are other networks, read only to borrow a spread
# (`bench.studies.power --borrow-spread`, before a profile has records of its own)
TRAINING_KEYS = ("train.", "semi_train.")


def _differences(held: Mapping[str, object], want: Mapping[str, object], free: tuple[str, ...]) -> dict[str, tuple[str, str]] | None:
    """The settings under the `free` prefixes where a record's config (`held`) differs from a run's
    (`want`); None where they differ in anything else the record holds (another model, training or data)."""
    diff = {k: (str(v), str(want.get(k))) for k, v in held.items() if k not in want or want[k] != v}
    return diff if all(k.startswith(free) and k in want for k in diff) else None


def matching_records(
    store: RunStore, experiment: str, profile: SweepProfile, seeds: int, free: tuple[str, ...] = EVALUATION_KEYS
) -> Recorded:
    """Each run of `experiment` at `profile` (seeds < `seeds`): its own record, or else the record of
    its row and seed that agrees with the run's config on every key the record holds, the settings
    under the `free` prefixes (the evaluation's, `EVALUATION_KEYS`) excepted; the fewest such
    differences first, then the latest. A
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
        want = dotted(spec.config_json, keep_empty=False)
        near = [
            (d, r)
            for r in pool
            if (r.name, r.seed) == (spec.name, spec.seed)
            and (d := _differences(dotted(r.config_json, keep_empty=False), want, free)) is not None
        ]
        if not near:
            continue
        diff, found = min(near, key=lambda dr: (len(dr[0]), -datetime.fromisoformat(dr[1].finished).timestamp()))
        rows.setdefault(spec.name, []).append(found)
        legacy += 1
        missing |= set(want) - set(dotted(found.config_json, keep_empty=False))
        for k, pair in diff.items():
            changed.setdefault(k, set()).add(pair)
    return Recorded(rows, legacy, frozenset(missing), {k: frozenset(v) for k, v in changed.items()})


def records_of(store: RunStore, profile: SweepProfile, seeds: int, free: tuple[str, ...] = EVALUATION_KEYS) -> Callable[[str], Recorded]:
    """`matching_records` of each experiment, read once."""
    return functools.cache(lambda experiment: matching_records(store, experiment, profile, seeds, free))
