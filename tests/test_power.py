"""Power: the minimum detectable difference (`Interval.mdd`) of a paired bootstrap on constructed
per-sample values with a known spread, and the test-set sizes it implies (`Interval.samples_for`,
`Interval.seeds_for`).

Tolerances. With one seed a side and per-sample differences of standard deviation σ_d over n
samples, the bootstrap's 2.5 / 97.5 % points lie at ≈ ±1.96 σ_d / √n around the estimate. The
replicates (2000) estimate each tail point to ≈ 3 % (the quantile's standard error,
√(0.025 · 0.975 / 2000) / φ(1.96) ≈ 0.06 σ units of 1.96), and the MDD, the larger of two such
half-widths, sits ≈ 2 % above their mean. Against the spread of the drawn samples (which takes out
the draw's own ≈ 1 / √(2n) error), 8 % is over three of those standard errors; against the true σ
the draw adds 1 / √(2 · 400) ≈ 3.5 %, hence 12 %. Everything is seeded, so the tests are
deterministic; the tolerances say why they are not luck.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from bench.report.bootstrap import paired_bootstrap

SIGMA = 2.0  # each model's per-sample noise: σ_d = √2 · SIGMA for the difference


def pair(n: int, seeds: int = 1, effect: float = 0.5, seed_sd: float = 0.0, rng_seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """A (seeds, n, 1) and B over the same n samples: a shared per-sample difficulty (which pairing
    cancels), independent noise of SIGMA per model, seed and sample, per-seed offsets of `seed_sd`,
    and A lower (better) by `effect`."""
    rng = np.random.default_rng(rng_seed)
    difficulty = rng.gamma(4.0, 5.0, (1, n, 1))

    def side(shift: float) -> np.ndarray:
        return difficulty + shift + rng.normal(0, SIGMA, (seeds, n, 1)) + rng.normal(0, seed_sd, (seeds, 1, 1))

    return side(-effect), side(0.0)


def test_mdd_matches_the_analytic_half_width() -> None:
    n = 400
    a, b = pair(n)
    iv = paired_bootstrap(a, b, lower_is_better=True)
    drawn = np.std((b - a)[0, :, 0], ddof=1)
    assert iv.mdd == pytest.approx(1.96 * drawn / math.sqrt(n), rel=0.08)
    assert iv.mdd == pytest.approx(1.96 * math.sqrt(2) * SIGMA / math.sqrt(n), rel=0.12)
    assert paired_bootstrap(a, b, lower_is_better=True).mdd == iv.mdd  # deterministic, as the interval
    assert iv.sd == pytest.approx(drawn / math.sqrt(n), rel=0.06) and iv.seed_var == (0.0, 0.0)


def test_mdd_over_seeds_adds_the_seeds_spread() -> None:
    """Three seeds a side: the samples' part shrinks with the seeds averaged (σ_d² / (s n)), and
    per-seed offsets of known spread add their ideal-bootstrap variance, which `seed_var` recovers."""
    n, s = 400, 3
    quiet = paired_bootstrap(*pair(n, s), lower_is_better=True)
    # the resampled mean weighs value (k, i) by c_k w_i / (s n), multinomial counts with E[c²] = 2 - 1/s,
    # E[w²] = 2 - 1/n: each side's variance is ((2 - 1/s)(2 - 1/n) - 1) σ² / (s n), 7/9 σ² / n at s = 3
    # (the seed resampling re-counts the seed-by-sample noise; with one seed it is (1 - 1/n) σ² / n)
    per_side = ((2 - 1 / s) * (2 - 1 / n) - 1) * SIGMA**2 / (s * n)
    assert quiet.mdd == pytest.approx(1.96 * math.sqrt(2 * per_side), rel=0.12)
    assert max(quiet.seed_var) < 0.2 * quiet.sd**2  # no seed effect: almost all of it more samples would remove
    a, b = pair(n, s, seed_sd=1.5)
    loud = paired_bootstrap(a, b, lower_is_better=True)
    ideal = sum(np.var(x.mean(axis=(1, 2))) / s for x in (a, b))  # the seed means' bootstrap variance
    assert sum(loud.seed_var) == pytest.approx(ideal, rel=0.1)  # the interaction's share of it is small at n = 400
    assert loud.mdd > 2 * quiet.mdd


def test_mdd_shrinks_as_the_square_root_of_the_samples() -> None:
    small = paired_bootstrap(*pair(300, rng_seed=4), lower_is_better=True)
    large = paired_bootstrap(*pair(1200, rng_seed=4), lower_is_better=True)
    assert large.mdd / small.mdd == pytest.approx(0.5, rel=0.12)
    assert small.samples_for(small.mdd / 2) == pytest.approx(4 * 300, rel=0.01)  # the same spread, four times the samples
    assert small.samples_for(small.mdd) == 300 and small.seeds_for(small.mdd / 10) == 1  # one seed, no seed part


def test_an_effect_of_the_mdd_is_just_detected() -> None:
    """The definition, exactly: a shift of every value of A moves both ends by the shift (the same
    draws), so at an effect of +MDD the lower end is at or above 0, and at the nearer side exactly 0."""
    a, b = pair(100, 2, effect=0.0)
    iv = paired_bootstrap(a, b, lower_is_better=True)
    for sign in (1, -1):
        shifted = paired_bootstrap(a - (sign * iv.mdd - iv.estimate), b, lower_is_better=True)
        assert shifted.estimate == pytest.approx(sign * iv.mdd)
        near = shifted.low if sign > 0 else -shifted.high
        assert near >= -1e-9  # zero reached or passed
    tight = iv.estimate - iv.low == iv.mdd
    at = paired_bootstrap(a - (iv.mdd - iv.estimate if tight else -iv.mdd - iv.estimate), b, lower_is_better=True)
    assert (at.low if tight else at.high) == pytest.approx(0.0, abs=1e-9)


def test_an_identical_pair_has_mdd_zero() -> None:
    a, _ = pair(50)
    iv = paired_bootstrap(a, a.copy(), lower_is_better=True)
    assert iv.mdd == 0.0 and iv.estimate == 0.0 and iv.samples_for(0.1) == 1
    same_seeds = np.repeat(a, 3, axis=0)  # three seeds that agree: resampling them changes nothing
    assert paired_bootstrap(same_seeds, same_seeds.copy(), lower_is_better=False).mdd == 0.0


def test_more_seeds_where_the_seeds_alone_exceed_the_target() -> None:
    a, b = pair(200, 3, seed_sd=2.0)
    iv = paired_bootstrap(a, b, lower_is_better=True)
    target = iv.mdd / 3
    k = iv.seeds_for(target)
    assert iv.samples_for(target) == math.inf and k > 3
    assert iv.samples_for(target, int(k) - 1) == math.inf and iv.samples_for(target, int(k)) < math.inf
    assert iv.samples_for(target, 4 * int(k)) < iv.samples_for(target, 2 * int(k))  # more seeds, fewer samples
    assert math.isnan(iv.samples_for(0.0)) and math.isnan(iv.seeds_for(-1.0))


def test_mdd_at_another_size_follows_the_variance_split() -> None:
    """`mdd_at`: the MDD as run at the run's own size, half at four times the samples where seeds
    add nothing, and at `samples_for(target)` samples at most the target; with a seed effect, more
    samples approach the seeds' floor and more seeds lower it."""
    iv = paired_bootstrap(*pair(300, rng_seed=4), lower_is_better=True)
    assert iv.mdd_at(300) == pytest.approx(iv.mdd) and iv.mdd_at(1200) == pytest.approx(iv.mdd / 2)
    target = iv.mdd / 3
    assert iv.mdd_at(int(iv.samples_for(target))) <= target < iv.mdd_at(int(iv.samples_for(target)) - 1)
    loud = paired_bootstrap(*pair(200, 3, seed_sd=2.0), lower_is_better=True)
    floor = loud.mdd / loud.sd * math.sqrt(sum(loud.seed_var))
    assert loud.mdd_at(200) == pytest.approx(loud.mdd) and floor < loud.mdd_at(10**7) < floor * 1.001
    more = loud.mdd_at(200, seeds=12)  # four times the seeds: the seeds' part falls 4x, the samples' stays
    assert loud.mdd_at(200) / 2 < more < loud.mdd_at(200)
    assert math.isnan(loud.mdd_at(0))
