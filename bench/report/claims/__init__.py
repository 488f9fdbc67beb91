"""``python -m bench.report.claims``: every claim of the paper, tested on what was measured.

Each claim is one comparison with a direction, quoted with its line in the paper's LaTeX source
(``shared/seeds``): row A beats row B on a metric (or on the same row before refinement), by more
than a stated magnitude where the paper states one. Its effect is estimated from the run records'
per-sample values (`bench.report.bootstrap`: a paired bootstrap over the test samples, which are the same
for every model, and over seeds) with a 95 % interval. Verdicts:

- **holds**: the interval lies beyond the claimed bound (0 unless the paper states a magnitude),
- **contradicted**: it lies on the other side,
- **inconclusive**: it contains the bound,
- **not testable**: a precondition failed (a row not run, records without per-sample values, a
  semi-supervised comparison where the full filter set accepted no pseudo label, no cost table).

Beside every measured verdict, its power: the minimum detectable difference (MDD, `Interval.mdd`: the
larger half-width of the claim's own interval, the smallest effect either way whose interval would
exclude zero at the observed spread, in the metric's units) and, where the paper prints both sides, the
paper's effect (`improvement` of its two numbers), the target ``MDD <= margin / 3`` with the margin the
paper's effect's distance beyond the claim's bound (the effect itself for a bound of 0; none for a
"similar" claim or where the paper's own numbers do not support the claim), and the test samples that
would meet it at the same seeds (`Interval.samples_for`) or, where the seeds' own spread alone exceeds
it, the fewest seeds that can (`Interval.seeds_for`) and the samples at twice as many. An inconclusive verdict with a margin says which
it is: "MDD < paper effect: the effect is absent here" where the MDD is below the margin and the interval
excludes the paper's effect, "MDD < paper effect, but the interval still reaches it" where it does not
(possible while the MDD is above half the margin), "underpowered (MDD >= paper effect)" otherwise.

No tolerances, except the declared 5 % of "constant in d". Cost claims (`COST_CLAIMS`, their one
definition: parameters, memory access, memory, speed; those against DGCNN on the default rows and on the
reference rows, as the authors' code ran) are read from ``cost.csv`` and, for "constant in d", from
``cost_mac_by_d.csv``: one measurement of a deterministic count or a median time, no interval.
``python -m bench.cost`` prints the same verdicts on what it just measured. ``--on-paper`` tests the
same claims on the published numbers themselves and says which the paper's own tables support.
Writes ``claims.md`` and ``claims.tex`` (or ``claims_paper.*``).

The package, one idea a module: `verdicts` (the verdicts, `Bound`, stated magnitudes and the declared
margins), `paper` (`CLAIMS`, `PAPER_MISPRINTS`, the paper's effect and margin), `curves` (the
training-curve statistics), `records` (a claim side's per-sample values from the records `bench.core.recorded` reads, `legacy_note`),
`power` (the MDD and its target), `measured` (one claim on the records), `cost` (`COST_CLAIMS` and their
evaluation), `report` and `tex` (the markdown and LaTeX reports, `write_claims`), `cli` (`main`).
"""

from bench.report.claims.cli import main
from bench.report.claims.cost import (
    COST_CLAIMS,
    FORMS,
    MAC_BY_D,
    MAC_FLAT_TOLERANCE,
    MEASURED_MEMORY,
    TIMINGS,
    CostClaim,
    evaluate_cost_claim,
    evaluate_cost_claims,
    read_cost_tables,
)
from bench.report.claims.curves import CONVERGED_SHARE, CONVERGENCE, CURVE_NAMES, CURVES, INSTABILITY, epochs_to_converge, semi_max_rise
from bench.report.claims.measured import evaluate_claim
from bench.report.claims.paper import CLAIMS, PAPER_MISPRINTS, PAPER_SOURCE, Claim, Side, misprint, paper_effect, paper_margin
from bench.report.claims.power import MDD_TARGET_SHARE, NO_POWER, power_note
from bench.report.claims.records import legacy_note
from bench.report.claims.report import INTRO, check_claims, check_on_paper, markdown, power_by_table, write_claims
from bench.report.claims.tex import CLAIMS_PER_FLOAT, HEADING_WIDTH, TEX_COLUMNS, WHY_WIDTH, latex
from bench.report.claims.verdicts import (
    CONTRADICTED,
    EQUIVALENCE_MARGIN,
    HOLDS,
    INCONCLUSIVE,
    NO_GAIN,
    NOT_TESTABLE,
    SIMILAR,
    VERDICT_RULES,
    VERDICTS,
    Bound,
    NotTestable,
    stated,
    verdict,
)

__all__ = [
    "HOLDS",
    "CONTRADICTED",
    "INCONCLUSIVE",
    "NOT_TESTABLE",
    "VERDICTS",
    "EQUIVALENCE_MARGIN",
    "VERDICT_RULES",
    "Bound",
    "stated",
    "NO_GAIN",
    "SIMILAR",
    "NotTestable",
    "verdict",
    "CONVERGENCE",
    "INSTABILITY",
    "CONVERGED_SHARE",
    "epochs_to_converge",
    "semi_max_rise",
    "CURVES",
    "CURVE_NAMES",
    "PAPER_SOURCE",
    "Side",
    "Claim",
    "CLAIMS",
    "PAPER_MISPRINTS",
    "misprint",
    "paper_effect",
    "paper_margin",
    "legacy_note",
    "MDD_TARGET_SHARE",
    "power_note",
    "NO_POWER",
    "evaluate_claim",
    "FORMS",
    "MAC_BY_D",
    "MAC_FLAT_TOLERANCE",
    "TIMINGS",
    "MEASURED_MEMORY",
    "CostClaim",
    "COST_CLAIMS",
    "evaluate_cost_claim",
    "evaluate_cost_claims",
    "read_cost_tables",
    "CLAIMS_PER_FLOAT",
    "TEX_COLUMNS",
    "HEADING_WIDTH",
    "WHY_WIDTH",
    "latex",
    "check_claims",
    "check_on_paper",
    "INTRO",
    "markdown",
    "power_by_table",
    "write_claims",
    "main",
]
