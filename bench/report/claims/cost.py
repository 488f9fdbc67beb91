"""The paper's cost claims (`COST_CLAIMS`, their one definition: parameters, memory access, memory,
speed) and their evaluation on ``cost.csv``, ``cost_mac_by_d.csv`` and the repeated timings
``cost_timings.csv``."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from bench.report.bootstrap import Interval, ratio_interval
from bench.report.claims.power import NO_POWER, _not_testable
from bench.report.claims.verdicts import COMPARISONS, EQUIVALENCE_MARGIN, VERDICT_RULES, NotTestable
from bench.report.names import metric_label, model_name
from s2contact.util.io import read_csv_checked

FORMS: dict[str, tuple[str, str]] = {  # a cost table's forms: impl -> (its rows' `model` suffix, what its claims describe)
    "default": ("", "as this harness runs"),
    "reference": (" (reference)", "as the authors' code ran"),
}
MAC_BY_D = "cost_mac_by_d.csv"  # what a "flat" cost claim reads: backbone, form, d, <column> (bench.cost writes it)
MAC_FLAT_TOLERANCE = EQUIVALENCE_MARGIN  # "constant in d": largest / smallest memory access over the d sweep within 5 %
TIMINGS = "cost_timings.csv"  # what a timing claim's interval reads: model, repeat, forward_ms, train_ms (bench.cost writes it)
MEASURED_MEMORY = {"peak_forward_mib": "cuda_peak_forward_mib", "peak_train_mib": "cuda_peak_train_mib"}  # counted -> on the GPU


@dataclass(frozen=True)
class CostClaim:
    """A cost claim, tested against `bound` by `op` (one of `COMPARISONS`, by its `VERDICT_RULES`): counts are exact (their interval is
    the point); times carry a t interval over repeats timed interleaved in one process (`TIMINGS`).

    Kind ``"ratio"``: backbone `numerator`'s `column` in ``cost.csv`` over backbone `denominator`'s.
    Kind ``"flat"``: the largest over the smallest `column` of backbone `numerator` across d in
    ``cost_mac_by_d.csv`` (`denominator` unused). Both read the rows of `form` (`FORMS`): a row's
    ``model`` is the backbone's name plus the form's suffix (``dgcnn (reference)``).
    """

    key: str
    text: str
    line: int
    column: str
    numerator: str
    denominator: str
    op: str
    bound: float
    form: str = "default"
    kind: str = "ratio"

    def __post_init__(self) -> None:
        if self.op not in COMPARISONS or self.form not in FORMS or self.kind not in ("ratio", "flat"):
            raise ValueError(f"cost claim {self.key!r}: op {self.op!r}, form {self.form!r} or kind {self.kind!r} unknown")

    def label(self, backbone: str) -> str:
        """The ``model`` of `backbone`'s row in this claim's form."""
        return backbone + FORMS[self.form][0]

    def test(self) -> str:
        """The test as a reader reads it, in the paper's names of the models and the column."""
        numerator, denominator = (model_name(self.label(b)) for b in (self.numerator, self.denominator))
        if self.kind == "flat":
            return f"max/min {metric_label(self.column)} of {numerator} over d {self.op} {self.bound:g}"
        return f"{numerator} / {denominator} {self.op} {self.bound:g}"


def _per_form(key: str, text: str, line: int, *test: str | float, kind: str = "ratio") -> tuple[CostClaim, ...]:
    """One claim per form in `FORMS` (default rows, then reference rows: as the authors' code ran);
    `test` is (column, numerator, denominator, op, bound)."""
    column, numerator, denominator, op, bound = test
    return tuple(
        CostClaim(
            key + ("" if form == "default" else f":{form}"),
            f"{text} ({what})",
            line,
            str(column),
            str(numerator),
            str(denominator),
            str(op),
            float(bound),
            form,
            kind,
        )
        for form, (_, what) in FORMS.items()
    )


# Every cost claim of the paper (read by `check_claims` and printed by `python -m bench.cost`).
COST_CLAIMS: tuple[CostClaim, ...] = (
    # line 49: "less than half the network parameters and memory access cost when compared with the commonly-used PointNet-based approach"
    CostClaim(
        "cost-params-half",
        "GCN-Contact has less than half the parameters of the PointNet-based baseline (PointNet++)",
        49,
        "params",
        "gcn_contact",
        "pointnet2",
        "<",
        0.5,
    ),
    CostClaim(
        "cost-mac-half",
        "GCN-Contact has less than half the memory access cost of the PointNet-based baseline (PointNet++)",
        49,
        "mac_gb",
        "gcn_contact",
        "pointnet2",
        "<",
        0.5,
    ),
    # line 99: "requires less than half the parameters of PointNet [Qi et al.] and GPU memory of DGCNN" (the memory
    # half: line 418's 2x claims below)
    CostClaim(
        "cost-params-half-pointnet",
        "GCN-Contact requires less than half the parameters of PointNet",
        99,
        "params",
        "gcn_contact",
        "pointnet",
        "<",
        0.5,
    ),
    # line 84: "at least two times more efficient than PointNet-based architecture"
    CostClaim(
        "cost-efficient",
        "GCN-Contact is at least two times more efficient than PointNet++ (forward time, batch 64)",
        84,
        "forward_ms",
        "pointnet2",
        "gcn_contact",
        ">=",
        2.0,
    ),
    # line 99: "a computationally efficient network ... [DGCNN]"
    *(
        claim
        for column, what in (
            ("gmacs", "fewer multiply-adds"),
            ("mac_gb", "less memory access"),
            ("forward_ms", "a faster evaluation forward pass"),
            ("train_ms", "a faster training step"),
        )
        for claim in _per_form(
            f"cost-dgcnn-efficient:{column}",
            f"GCN-Contact is computationally more efficient than DGCNN: {what}",
            99,
            column,
            "gcn_contact",
            "dgcnn",
            "<",
            1.0,
        )
    ),
    # line 157: "constant memory access cost regardless of the size of dilation factor d"
    *_per_form(
        "cost-mac-flat-d",
        f"GCN-Contact's memory access cost is constant in the dilation factor d (largest / smallest within {MAC_FLAT_TOLERANCE * 100:g} %)",
        157,
        "mac_gb",
        "gcn_contact",
        "",
        "<=",
        1 + MAC_FLAT_TOLERANCE,
        kind="flat",
    ),
    # line 418: "batch size of 64 ... 2.4X less the number of learnable model parameters and 2X less the GPU memory cost
    # when compared to baseline and DGCNN, respectively"
    CostClaim(
        "cost-params-2.4x",
        "the PointNet++ baseline has 2.4x the parameters of GCN-Contact",
        418,
        "params",
        "pointnet2",
        "gcn_contact",
        ">=",
        2.4,
    ),
    *(
        claim
        for column, what in (("peak_train_mib", "training"), ("peak_forward_mib", "evaluation forward"))
        for claim in _per_form(
            f"cost-memory-dgcnn:{column}",
            f"DGCNN needs 2x the GPU memory of GCN-Contact at batch 64, {what}",
            418,
            column,
            "dgcnn",
            "gcn_contact",
            ">=",
            2.0,
        )
    ),
)


def _where(at: pd.DataFrame, label: str) -> str:
    """What a cost row ran on: its device, and the CPU's model on a CPU."""
    device = str(at.at[label, "device"]) if "device" in at and pd.notna(at.at[label, "device"]) else "an unrecorded device"
    cpu = f" ({at.at[label, 'cpu_model']})" if device == "cpu" and "cpu_model" in at and pd.notna(at.at[label, "cpu_model"]) else ""
    return device + cpu


def _ratio(claim: CostClaim, at: pd.DataFrame, timings: pd.DataFrame | None) -> tuple[Interval, str]:
    """The claim's ratio numerator / denominator with its interval, and what it rests on."""
    labels = [claim.label(b) for b in (claim.numerator, claim.denominator)]
    batch = f" at batch {int(at.at[labels[0], 'batch'])}" if "batch" in at else ""
    column = claim.column
    if column.endswith("_ms"):
        runs = timings[timings["model"].isin(labels)] if timings is not None else None
        if runs is None or runs.groupby("model")["repeat"].nunique().reindex(labels).fillna(0).min() < 2:
            raise NotTestable(
                f"{column}: no repeated timings of {' and '.join(labels)} to put an interval on (one median each in cost.csv; "
                f"python -m bench.cost --repeats N, N >= 2, writes {TIMINGS})"
            )
        wide = runs.pivot_table(index="repeat", columns="model", values=column).dropna()
        iv = ratio_interval(wide[labels[0]].to_numpy(), wide[labels[1]].to_numpy())
        return (
            iv,
            f"{labels[0]} / {labels[1]}{batch}: {iv.samples} interleaved repeats in one process on {_where(at, labels[0])}, t interval",
        )
    if column in MEASURED_MEMORY and MEASURED_MEMORY[column] in at and at.loc[labels, MEASURED_MEMORY[column]].notna().all():
        column, basis = MEASURED_MEMORY[column], f"GPU memory measured on {_where(at, labels[0])} (torch.cuda.max_memory_allocated)"
    elif column in MEASURED_MEMORY:
        basis = (
            "live tensors counted by MemTracker on fake tensors, the same on every device: not GPU memory, "
            f"since this cost.csv was measured on {_where(at, labels[0])}, no GPU"
        )
    else:
        basis = "an exact count"
    if at.loc[labels, column].isna().any():
        raise NotTestable(f"{column} not measured")
    ratio = float(at.at[labels[0], column]) / float(at.at[labels[1], column])
    return Interval(ratio, ratio, ratio, 1, (1, 1), 0.0), f"{labels[0]} / {labels[1]}{batch}, {basis}"


def evaluate_cost_claim(
    claim: CostClaim, cost: pd.DataFrame | None, by_d: pd.DataFrame | None = None, timings: pd.DataFrame | None = None
) -> dict:
    """One cost claim against a cost table (``cost.csv``'s columns), its repeated timings (`TIMINGS`'
    columns) or, for a "flat" claim, a d-sweep table (`MAC_BY_D`'s); not testable where the table, a
    row of the claim's form, its value or (for a time) two repeats are missing."""
    row = {"claim": claim.text, "key": claim.key, "line": claim.line, "table": "cost", "metric": claim.column, "bound": claim.test()}
    hint = " (python -m bench.cost --impl default,reference)" if claim.form != "default" else " (python -m bench.cost)"
    if claim.kind == "flat":
        if by_d is None:
            return _not_testable(row, f"no {MAC_BY_D}{hint}")
        rows = by_d[(by_d["backbone"] == claim.numerator) & (by_d["form"] == claim.form)] if len(by_d) else by_d
        values = rows[claim.column].dropna() if claim.column in rows else pd.Series(dtype=float)
        if values.size < 2:
            return _not_testable(row, f"{claim.label(claim.numerator)}: {claim.column} at {values.size} d in {MAC_BY_D}, 2 needed{hint}")
        ratio = float(values.max() / values.min())
        iv = Interval(ratio, ratio, ratio, int(values.size), (1, 1), 0.0)
        why = f"over d = {', '.join(str(int(d)) for d in rows.loc[values.index, 'd'])}, an exact count each"
    else:
        if cost is None:
            return _not_testable(row, f"no cost.csv{hint}")
        at = cost.drop_duplicates("model").set_index("model")
        missing = [m for m in (claim.label(claim.numerator), claim.label(claim.denominator)) if m not in at.index]
        if missing:
            return _not_testable(row, f"{', '.join(missing)} not in cost.csv{hint}")
        if claim.column not in at:
            why = " (python -m bench.cost --repeats N, N > 0)" if claim.column.endswith("_ms") else ""
            return _not_testable(row, f"{claim.column} not measured{why}")
        try:
            iv, why = _ratio(claim, at, timings)
        except NotTestable as err:
            return _not_testable(row, str(err))
    status = VERDICT_RULES[claim.op](iv.low, iv.high, claim.bound)
    return (
        row
        | {"status": status, "effect": iv.estimate, "low": iv.low, "high": iv.high, "seeds": "", "samples": iv.samples, "why": why}
        | NO_POWER
    )


def evaluate_cost_claims(cost: pd.DataFrame | None, by_d: pd.DataFrame | None = None, timings: pd.DataFrame | None = None) -> pd.DataFrame:
    """Every claim of `COST_CLAIMS` on a cost table, a d-sweep table and repeated timings (None: not there): one row each."""
    return pd.DataFrame([evaluate_cost_claim(c, cost, by_d, timings) for c in COST_CLAIMS])


def read_cost_tables(out: Path) -> tuple[pd.DataFrame | None, pd.DataFrame | None, pd.DataFrame | None]:
    """``cost.csv``, `MAC_BY_D` and `TIMINGS` under `out`, each None where it is not there."""
    return tuple(read_csv_checked(out / name) if (out / name).is_file() else None for name in ("cost.csv", MAC_BY_D, TIMINGS))  # type: ignore[return-value]
