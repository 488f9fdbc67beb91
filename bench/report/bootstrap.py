"""Paired bootstrap intervals for "row A beats row B": resample the test samples (the same draw for
both rows, since every model is evaluated on the same samples) and each row's seeds, recompute both
means, and take the 2.5 and 97.5 percentiles of the difference.

The samples are resampled within strata: the samples that have values in the same columns (for
ADD-0.1D, one object's frames) are drawn among themselves, as many as there are. The test sets hold a
fixed number of frames per object, so this is the design's own bootstrap, and no replicate leaves a
column empty (whose mean, and so the replicate, would be undefined). A one-column metric has one
stratum, the plain bootstrap.

A side is an array (S seeds, N samples, C columns) with NaN where a value does not apply; its mean
is the mean over columns of each column's mean over seeds and samples (one column for a plain
metric; one per object for ADD-0.1D "avg", the mean of the per-object means, as the tables print it).

Power. The minimum detectable difference (`Interval.mdd`) of a comparison is the smallest effect, in
either direction, whose interval would exclude zero at the comparison's observed spread: the larger of
the interval's two half-widths, ``max(estimate - low, high - estimate)``. It comes from the claim's own
replicates (the same paired resamples of the test samples and of each side's seeds, the same seeded
generator), so it is as deterministic as the interval. It is exact for a shift: adding δ to every
per-sample value of A moves every replicate, hence both ends, by δ (the same draws), so with δ equal to
the MDD the end nearer zero reaches it; for a symmetric interval it is the half-width, ≈ 1.96 times the
standard error of the difference. `Interval.samples_for` sizes a test set for a target MDD.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats

REPLICATES = 2000
LEVEL = 0.95


def side_mean(x: np.ndarray) -> float:
    """Mean of a side (S, N, C): the mean over columns of each column's mean over seeds and samples."""
    return float(np.mean(np.nanmean(x.reshape(-1, x.shape[-1]), axis=0)))


@dataclass(frozen=True)
class Interval:
    """An effect (in the claim's direction: positive means A is better) and its bootstrap interval."""

    estimate: float
    low: float
    high: float
    samples: int
    seeds: tuple[int, int]
    sd: float = math.nan  # the standard deviation of the replicates' effects (the bootstrap standard error)
    seed_var: tuple[float, float] = (math.nan, math.nan)  # each side's part of sd² from its seeds, which more samples keep

    @property
    def mdd(self) -> float:
        """The minimum detectable difference: the smallest effect, either way, whose interval would
        exclude zero at this spread, i.e. the larger half-width of the interval (module docstring)."""
        return max(self.estimate - self.low, self.high - self.estimate)

    def mdd_at(self, samples: int, seeds: int | None = None) -> float:
        """The MDD this comparison would have with `samples` test samples and `seeds` seeds a side
        (None: as run), by the same split of the variance as `samples_for`: the seeds' part scales as
        1 / seeds, the samples' part as 1 / samples (``mdd_at(self.samples)`` is `mdd` unless the
        seeds' part alone exceeds the whole spread). NaN where the spread is unknown. An estimate, as
        `samples_for`."""
        if not samples >= 1 or not self.sd >= 0 or not all(v >= 0 for v in self.seed_var):
            return math.nan
        if self.sd == 0:
            return 0.0
        seed_part = sum(v * (s / seeds if seeds else 1) for v, s in zip(self.seed_var, self.seeds, strict=True))
        sample_part = max(self.sd**2 - sum(self.seed_var), 0.0) * self.samples / samples
        return self.mdd / self.sd * math.sqrt(seed_part + sample_part)

    def samples_for(self, target: float, seeds: int | None = None) -> float:
        """How many test samples would bring the MDD to `target`, at `seeds` seeds a side (None: as run).

        The effect's variance ``sd²`` splits into the seeds' part (`seed_var`, which scales as 1 / seeds
        and which more samples do not reduce) and the rest, the samples' part, which scales as
        1 / samples; the MDD is the interval's ratio of MDD to ``sd`` times the standard error. ``inf``
        where the seeds' part alone gives an MDD above `target` (more seeds needed: `seeds_for`), NaN
        where `target` is not positive or the spread is unknown. An estimate: the next samples and
        seeds are taken to spread as these do."""
        if not target > 0 or not self.sd >= 0 or not all(v >= 0 for v in self.seed_var):
            return math.nan
        if self.sd == 0:
            return 1.0
        z = self.mdd / self.sd
        seed_part = sum(v * (s / seeds if seeds else 1) for v, s in zip(self.seed_var, self.seeds, strict=True))
        room = (target / z) ** 2 - seed_part
        if room <= 0:
            return math.inf
        return float(max(1, math.ceil(self.samples * max(self.sd**2 - sum(self.seed_var), 0.0) / room)))

    def seeds_for(self, target: float) -> float:
        """The fewest seeds a side at which the seeds' part of the spread alone leaves an MDD below
        `target` (`samples_for` is finite from there on, and falls as seeds are added); NaN as
        `samples_for`."""
        if not target > 0 or not self.sd >= 0 or not all(v >= 0 for v in self.seed_var):
            return math.nan
        if self.sd == 0:
            return 1.0
        limit = (target * self.sd / self.mdd) ** 2
        return float(math.floor(sum(v * s for v, s in zip(self.seed_var, self.seeds, strict=True)) / limit) + 1)


def improvement(a: float, b: float, lower_is_better: bool, relative: bool) -> float:
    """How much A beats B: B − A when lower is better, A − B otherwise; as a fraction of |B| if `relative`."""
    delta = (b - a) if lower_is_better else (a - b)
    return delta / abs(b) if relative else delta


def paired_bootstrap(
    a: np.ndarray,
    b: np.ndarray,
    lower_is_better: bool,
    relative: bool = False,
    replicates: int = REPLICATES,
    seed: int = 0,
) -> Interval:
    """The effect of A (S_a, N, C) over B (S_b, N, C) with a `LEVEL` percentile interval from
    `replicates` paired resamples of the N samples (within strata: module docstring) and independent
    resamples of each side's seeds (a side with one seed contributes sample uncertainty only).
    Deterministic in `seed`."""
    if a.ndim != 3 or b.ndim != 3 or a.shape[1:] != b.shape[1:]:
        raise ValueError(f"paired_bootstrap needs (seeds, samples, columns) arrays over the same samples, got {a.shape} and {b.shape}")
    if 0 in a.shape or 0 in b.shape:
        raise ValueError(f"paired_bootstrap needs a seed, a sample and a column a side, got {a.shape} and {b.shape}")
    n = a.shape[1]
    strata = _strata(a, b)
    rng = np.random.default_rng(seed)
    effects = np.empty(replicates)
    for r in range(replicates):
        idx = np.concatenate([s[rng.integers(0, s.size, s.size)] for s in strata])
        sa, sb = rng.integers(0, a.shape[0], a.shape[0]), rng.integers(0, b.shape[0], b.shape[0])
        effects[r] = improvement(side_mean(a[sa][:, idx]), side_mean(b[sb][:, idx]), lower_is_better, relative)
    tail = (1 - LEVEL) / 2 * 100
    low, high = np.nanpercentile(effects, [tail, 100 - tail])
    return Interval(
        improvement(side_mean(a), side_mean(b), lower_is_better, relative),
        float(low),
        float(high),
        n,
        (a.shape[0], b.shape[0]),
        float(np.nanstd(effects)),
        _seed_variance(a, b, relative),
    )


def _strata(a: np.ndarray, b: np.ndarray) -> list[np.ndarray]:
    """The sample indices grouped by the columns a sample has a value in, under any seed of either side
    (module docstring); one group, ``arange(N)``, where every sample has values in the same columns."""
    applies = ~np.isnan(np.concatenate([a, b])).all(axis=0)  # (N, C)
    _, group = np.unique(applies, axis=0, return_inverse=True)
    return [np.flatnonzero(group.ravel() == g) for g in range(int(group.max()) + 1)]


def _seed_variance(a: np.ndarray, b: np.ndarray, relative: bool) -> tuple[float, float]:
    """Each side's variance of the effect from resampling its seeds alone that more test samples would
    not reduce: the ideal bootstrap's over seeds (the per-seed means' population variance over the
    number of seeds) less the part of it that the seed-by-sample interaction contributes through
    the finite samples (estimated from the residuals of seed and sample means, per column)."""
    scale = abs(side_mean(b)) if relative else 1.0
    return tuple(_pure_seed_variance(x) / scale**2 for x in (a, b))  # type: ignore[return-value]


def _pure_seed_variance(x: np.ndarray) -> float:
    s = x.shape[0]
    if s < 2:
        return 0.0
    means = [side_mean(x[k : k + 1]) for k in range(s)]
    interaction = 0.0  # the interaction's variance of the side mean, through the finite samples
    for c in range(x.shape[2]):
        col = x[:, :, c]
        col = col[:, ~np.isnan(col).all(axis=0)]
        n = col.shape[1]
        if n < 2:
            continue
        resid = col - np.nanmean(col, axis=1, keepdims=True) - np.nanmean(col, axis=0, keepdims=True) + np.nanmean(col)
        interaction += np.nansum(resid**2) / ((s - 1) * (n - 1)) / n / x.shape[2] ** 2
    return float(max(np.var(means) - (s - 1) / s * interaction, 0.0) / s)


def ratio_interval(numerator: np.ndarray, denominator: np.ndarray) -> Interval:
    """The ratio of two timings repeated in one process, interleaved (repeat r of each taken back to
    back, so a repeat's ratio cancels the machine's drift): the geometric mean of the per-repeat
    ratios and its `LEVEL` Student-t interval on their logarithms. Timings are positive and their
    noise multiplicative, so the log-ratio is the natural scale; a t interval, not a bootstrap,
    because a handful of repeats gives a bootstrap no tails to resample. Needs 2 or more repeats."""
    num, den = np.asarray(numerator, dtype=float), np.asarray(denominator, dtype=float)
    if num.shape != den.shape or num.ndim != 1 or num.size < 2 or not (num > 0).all() or not (den > 0).all():
        raise ValueError(f"ratio_interval needs two equal runs of 2 or more positive timings, got {num.tolist()} and {den.tolist()}")
    logs = np.log(num / den)
    mean, se = float(logs.mean()), float(logs.std(ddof=1) / math.sqrt(logs.size))
    half = float(stats.t.ppf(0.5 + LEVEL / 2, logs.size - 1)) * se
    return Interval(math.exp(mean), math.exp(mean - half), math.exp(mean + half), int(logs.size), (1, 1), se)
