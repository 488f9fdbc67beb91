"""The power beside a measured verdict: its minimum detectable difference (MDD), the paper's effect,
the target ``MDD <= margin / 3`` and the samples or seeds that would meet it (the package docstring)."""

from __future__ import annotations

import numpy as np

from bench.report.bootstrap import Interval
from bench.report.claims.paper import Claim, paper_effect, paper_margin
from bench.report.claims.verdicts import INCONCLUSIVE, NOT_TESTABLE

MDD_TARGET_SHARE = 1 / 3  # issue 26: the MDD at most one third of the paper's effect


def power_note(status: str, iv: Interval, claim: Claim, effect: float, margin: float) -> str:
    """What an inconclusive verdict means at this power (the package docstring); "" for other verdicts and
    where the paper gives no margin."""
    if status != INCONCLUSIVE or np.isnan(margin):
        return ""
    excluded = iv.low > effect if claim.bound.op == "<" else iv.high < effect
    if iv.mdd < margin:
        return "MDD < paper effect: the effect is absent here" if excluded else "MDD < paper effect, but the interval still reaches it"
    return "underpowered (MDD >= paper effect)" + ("; the interval excludes the paper's effect nonetheless" if excluded else "")


def _power(status: str, iv: Interval, claim: Claim) -> dict:
    effect = paper_effect(claim)
    margin = paper_margin(claim, effect)
    target = margin * MDD_TARGET_SHARE
    return {
        "mdd": iv.mdd,
        "paper_effect": effect,
        "mdd_target": target,
        "powered": "" if np.isnan(target) else "yes" if iv.mdd <= target else "no",
        "samples_for_target": iv.samples_for(target),
        "seeds_for_target": iv.seeds_for(target),
        # where the seeds as run cannot reach the target: the samples needed at twice the fewest seeds that can
        "samples_at_more_seeds": iv.samples_for(target, 2 * int(iv.seeds_for(target))) if np.isinf(iv.samples_for(target)) else np.nan,
        "power": power_note(status, iv, claim, effect, margin),
    }


NO_POWER = {
    "mdd": np.nan,
    "paper_effect": np.nan,
    "mdd_target": np.nan,
    "powered": "",
    "samples_for_target": np.nan,
    "seeds_for_target": np.nan,
    "samples_at_more_seeds": np.nan,
    "power": "",
}


def _not_testable(row: dict, why: str) -> dict:
    return row | {"status": NOT_TESTABLE, "effect": np.nan, "low": np.nan, "high": np.nan, "seeds": "", "samples": 0, "why": why} | NO_POWER
