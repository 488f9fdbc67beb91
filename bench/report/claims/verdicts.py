"""The verdicts of a claim and the bounds it is tested against: the stated magnitudes (`stated`), the
declared non-inferiority and equivalence margins (`NO_GAIN`, `SIMILAR`), the verdict of an interval."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

HOLDS, CONTRADICTED, INCONCLUSIVE, NOT_TESTABLE = "holds", "contradicted", "inconclusive", "not testable"
VERDICTS = (HOLDS, CONTRADICTED, INCONCLUSIVE, NOT_TESTABLE)


EQUIVALENCE_MARGIN = 0.05  # the declared margin of "gains nothing", "does not improve", "similar", "constant": 5 % of the reference


# op -> verdict of an interval [low, high] (a point: low = high) against the bound m in the metric's units:
# holds where every value of it passes the test, contradicted where none does ("by": where none reaches m)
VERDICT_RULES: dict[str, Callable[[float, float, float], str]] = {
    ">": lambda lo, hi, m: HOLDS if lo > m else CONTRADICTED if hi <= m else INCONCLUSIVE,
    ">=": lambda lo, hi, m: HOLDS if lo >= m else CONTRADICTED if hi < m else INCONCLUSIVE,
    "<": lambda lo, hi, m: HOLDS if hi < m else CONTRADICTED if lo >= m else INCONCLUSIVE,
    "<=": lambda lo, hi, m: HOLDS if hi <= m else CONTRADICTED if lo > m else INCONCLUSIVE,
    "~": lambda lo, hi, m: HOLDS if -m < lo and hi < m else CONTRADICTED if lo >= m or hi <= -m else INCONCLUSIVE,
    "by": lambda lo, hi, m: CONTRADICTED if hi < m else HOLDS if lo > 0 else INCONCLUSIVE,
}
COMPARISONS = (">", ">=", "<", "<=")  # the rules a cost claim's ratio is tested by


@dataclass(frozen=True)
class Bound:
    """What a claim's effect (in its direction: positive means A is better) must do, in the metric's
    units (% points for ADD and coverage; the paper's other percentages are points too):

    - ``">"``: exceed `value` (0: A beats B; 5: "more than 5 %"),
    - ``"<"``: stay below `value` ("less than 2 % drop"; with `relative`, "A gains nothing over B":
      non-inferiority of B at the declared margin),
    - ``"~"``: lie within ± `value` (equivalence at the declared margin, "similar"),
    - ``"by"``: reach the magnitude the paper states, printed `printed` ("by 1 mm"): an effect exists
      and the interval reaches the smallest value that rounds to it (``1`` -> 0.5, ``8.56`` -> 8.555).

    `relative`: `value` is a fraction of side B's mean (`EQUIVALENCE_MARGIN`), fixed before the data."""

    op: str = ">"
    value: float = 0.0
    relative: bool = False
    printed: str = ""

    def __post_init__(self) -> None:
        if self.op not in VERDICT_RULES:
            raise ValueError(f"bound op {self.op!r} unknown; ops: {', '.join(VERDICT_RULES)}")

    def threshold(self, reference: float) -> float:
        """The bound in the metric's units, for side B's mean `reference`."""
        if self.op == "by":
            digits = len(self.printed.partition(".")[2])
            return self.value - 0.5 * 10.0**-digits
        return self.value * abs(reference) if self.relative else self.value

    def describe(self, reference: float = np.nan) -> str:
        """The test as text; a relative bound with its value at `reference` where known."""
        m = self.threshold(reference)
        at = "" if not self.relative else f"{self.value:.0%} of B" + ("" if np.isnan(m) else f" = {m:.3g}")
        return {
            ">": f"effect > {at or f'{m:g}'}",
            "<": f"effect < {at or f'{m:g}'}",
            "~": f"|effect| < {at}",
            "by": f"effect > 0, reaching {self.printed} (>= {m:g})",
        }[self.op]


def stated(printed: str) -> Bound:
    """The paper states the effect's magnitude, as printed (``"1"`` mm, ``"8.56"`` %)."""
    return Bound("by", float(printed), printed=printed)


NO_GAIN = Bound("<", EQUIVALENCE_MARGIN, relative=True)  # A gains nothing over B: less than the margin
SIMILAR = Bound("~", EQUIVALENCE_MARGIN, relative=True)


class NotTestable(Exception):
    """A precondition of a claim failed; the message says which."""


def verdict(effect_low: float, effect_high: float, bound: Bound, reference: float = np.nan) -> str:
    """The verdict of an interval (or a point: low = high) against a claim's bound (`VERDICT_RULES`);
    `reference`: side B's mean, which a relative bound is a fraction of."""
    return VERDICT_RULES[bound.op](effect_low, effect_high, bound.threshold(reference))
