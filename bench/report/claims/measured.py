"""One claim tested on the run records: a paired bootstrap interval of its effect, its verdict and power."""

from __future__ import annotations

from collections.abc import Callable

from bench.core.recorded import Recorded
from bench.report.bootstrap import Interval, paired_bootstrap, side_mean
from bench.report.claims.paper import Claim, misprint
from bench.report.claims.power import _not_testable, _power
from bench.report.claims.records import _accepted_labels, _side_values
from bench.report.claims.verdicts import NotTestable, verdict


def claim_interval(claim: Claim, recorded: Callable[[str], Recorded]) -> tuple[Interval, float]:
    """The claim's paired-bootstrap interval on the records and B's mean (the reference of its bound);
    `NotTestable` naming the precondition that failed."""
    b_exp = claim.b_experiment or claim.experiment
    rec_a, rec_b = recorded(claim.experiment).rows, recorded(b_exp).rows
    a, ids_a = _side_values(rec_a, claim.experiment, claim.a)
    b, ids_b = _side_values(rec_b, b_exp, claim.b)
    if ids_a != ids_b:
        raise NotTestable(f"{claim.a.row!r} and {claim.b.row!r} were evaluated on different samples")
    if claim.needs_pseudo_labels:
        _accepted_labels(rec_a, claim)
    return paired_bootstrap(a, b, claim.lower_is_better), side_mean(b)


def evaluate_claim(claim: Claim, recorded: Callable[[str], Recorded]) -> dict:
    """One claim against the records (`recorded`: an experiment's, by row): its interval, verdict and
    power (or why it is not testable)."""
    row = {"claim": claim.text, "key": claim.key, "line": claim.line, "table": claim.experiment, "metric": claim.a.metric}
    row["bound"] = claim.bound.describe()
    if claim.untestable:
        return _not_testable(row, claim.untestable)
    try:
        iv, reference = claim_interval(claim, recorded)
    except NotTestable as why:
        return _not_testable(row, str(why))
    status = verdict(iv.low, iv.high, claim.bound, reference)
    why = f"{claim.a.row} vs {claim.b.row}" + (f"; the paper's value is a misprint ({misprint(claim)})" if misprint(claim) else "")
    return (
        row
        | {
            "bound": claim.bound.describe(reference),
            "status": status,
            "effect": iv.estimate,
            "low": iv.low,
            "high": iv.high,
            "seeds": f"{iv.seeds[0]}/{iv.seeds[1]}",
            "samples": iv.samples,
            "why": why,
        }
        | _power(status, iv, claim)
    )
