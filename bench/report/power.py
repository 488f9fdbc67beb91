"""The minimum detectable difference of a table's headline comparison (`bench.report.bootstrap`): the
smallest effect between two rows that their runs' per-sample values could tell from zero."""

from __future__ import annotations

import math

import numpy as np

from bench.core.store import RunRecord
from bench.report.bootstrap import paired_bootstrap


def per_sample(records: list[RunRecord], metric: str) -> np.ndarray | None:
    """(seeds, samples, columns) of `metric` (``<set>_<key>``; ``add_avg``: one column per object),
    or None where a record has no per-sample values or the seeds saw different samples."""
    set_name, _, key = metric.partition("_")
    arrays, ids = [], None
    for r in records:
        per = (r.extra.per_sample or {}).get(set_name)
        if per is None:
            return None
        columns = sorted(k for k in per if k.startswith(key[: -len("avg")]) and k != key) if key.endswith("add_avg") else [key]
        if not columns or any(c not in per for c in columns) or (ids is not None and per["id"] != ids):
            return None
        ids = per["id"]
        arrays.append(np.array([[np.nan if v is None else v for v in per[c]] for c in columns], dtype=float).T)
    return np.stack(arrays) if arrays else None


def set_size(records: list[RunRecord], set_name: str) -> int | None:
    """How many test samples `set_name` has in `records` (None where none holds per-sample values)."""
    sizes = {len(r.extra.per_sample[set_name]["id"]) for r in records if r.extra.per_sample and set_name in r.extra.per_sample}
    return sizes.pop() if len(sizes) == 1 else None


def mdd(a: list[RunRecord], b: list[RunRecord], metric: str, lower_is_better: bool) -> float:
    """The MDD of A against B on `metric` (paired bootstrap, 95 %), NaN where it cannot be computed."""
    x, y = per_sample(a, metric), per_sample(b, metric)
    if x is None or y is None or x.shape[1:] != y.shape[1:] or 0 in x.shape[1:]:
        return math.nan
    return paired_bootstrap(x, y, lower_is_better).mdd
