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
"""

from __future__ import annotations

import argparse
import functools
import logging
import operator
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

import numpy as np
import pandas as pd

from bench.core.cli import report_store, shared_parser
from bench.core.experiments import SWEEP_PROFILES, SweepProfile, get_experiment
from bench.core.store import RunRecord, RunStore
from bench.report.bootstrap import Interval, improvement, paired_bootstrap, ratio_interval, side_mean
from bench.report.latex_table import MIDRULE, table_float, tabular
from bench.report.precision import decimals
from bench.report.published import PERTURBED_CONTACTPOSE_INITIAL_JOINT_MM, TABLES, published
from bench.report.tables import latex_escape
from s2contact.util.cli import HelpFormatter, parse_with_plugins, refuse, refuses, writable_dir
from s2contact.util.io import write_text_atomic

log = logging.getLogger(__name__)

HOLDS, CONTRADICTED, INCONCLUSIVE, NOT_TESTABLE = "holds", "contradicted", "inconclusive", "not testable"
VERDICTS = (HOLDS, CONTRADICTED, INCONCLUSIVE, NOT_TESTABLE)
PAPER_SOURCE = "shared/seeds/000_68b7bdb5ff503392.txt"  # the paper's LaTeX source the line numbers refer to


@dataclass(frozen=True)
class Side:
    """One side of a comparison: a row's run metric (``<set>_<metric>``, ``<set>_before_<metric>``
    for the same runs before refinement, or a training-curve statistic of `CURVES`) and where the
    paper prints it: (paper row, paper column) of the experiment's published table, a number from
    the text, or None (not in the paper)."""

    row: str
    metric: str
    paper: tuple[str, str] | float | None = None


EQUIVALENCE_MARGIN = 0.05  # the declared margin of "gains nothing", "does not improve", "similar", "constant": 5 % of the reference


# op -> verdict of an interval [low, high] (a point: low = high) against the bound m in the metric's units
VERDICT_RULES: dict[str, Callable[[float, float, float], str]] = {
    ">": lambda lo, hi, m: HOLDS if lo > m else CONTRADICTED if hi < m else INCONCLUSIVE,
    "<": lambda lo, hi, m: HOLDS if hi < m else CONTRADICTED if lo > m else INCONCLUSIVE,
    "~": lambda lo, hi, m: HOLDS if -m < lo and hi < m else CONTRADICTED if lo > m or hi < -m else INCONCLUSIVE,
    "by": lambda lo, hi, m: CONTRADICTED if hi < m else HOLDS if lo > 0 else INCONCLUSIVE,
}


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


@dataclass(frozen=True)
class Claim:
    """`a` against `b` on a metric (lower is better for errors, intersection and curve statistics,
    higher for ADD and coverage), tested against `bound`. `untestable`: why the harness cannot
    produce the data (the claim is still tested on the paper's numbers)."""

    key: str
    text: str
    line: int
    experiment: str
    a: Side
    b: Side
    lower_is_better: bool
    bound: Bound = Bound()
    b_experiment: str | None = None  # b from another experiment, on the same test samples
    needs_pseudo_labels: bool = False  # a semi-supervised row must have accepted pseudo labels
    untestable: str = ""


def _both(
    key: str,
    text: str,
    line: int,
    exp: str,
    a: str,
    b: str,
    metrics: Mapping[str, str | tuple[str, Bound]],
    semi: bool = False,
    bound: Bound = Bound(),
) -> list[Claim]:
    """One claim per metric (run metric -> paper column, or (paper column, its own bound)): row `a`
    against row `b`, both printed in the paper."""
    out = []
    for m, spec in metrics.items():
        col, own = spec if isinstance(spec, tuple) else (spec, bound)
        out.append(
            Claim(f"{key}:{m}", text, line, exp, Side(a, m, (a, col)), Side(b, m, (b, col)), _lower(m), own, needs_pseudo_labels=semi)
        )
    return out


def _lower(metric: str) -> bool:
    return not any(t in metric for t in ("add", "coverage"))


def _pick(columns: Mapping[str, str], *metrics: str) -> dict[str, str]:
    return {m: columns[m] for m in metrics}


# Table 1 and Table 4's ContactPose columns are hand errors without alignment (the paper's 82.947 mm
# start is the unaligned error); the image-based tables' are Procrustes-aligned (its datasets paragraph).
_T1 = {
    "perturbed_joint_unaligned_mm": "perturbed_joint",
    "perturbed_mesh_unaligned_mm": "perturbed_mesh",
    "contactpose_joint_unaligned_mm": "contactpose_joint",
    "contactpose_mesh_unaligned_mm": "contactpose_mesh",
}
_OBJECTS = {"add_mustard_bottle": "add_bottle", "add_potted_meat_can": "add_can", "add_bleach_cleanser": "add_bleach"}  # record -> paper
_T2 = {
    "ho3d_joint_mm": "joint",
    "ho3d_mesh_mm": "mesh",
    "ho3d_add_avg": "add_avg",
    "ho3d_coverage": "coverage",
    "ho3d_intersection_cm3": "intersection_mean",
}
_T3 = {k.replace("ho3d", "dexycb"): v for k, v in _T2.items()} | {f"dexycb_{k}": v for k, v in _OBJECTS.items()}
_T4 = {"contactpose_joint_unaligned_mm": "contactpose_joint", "ho3d_joint_mm": "ho3d_joint"}
_T4_ALL = _T4 | {"ho3d_add_avg": "ho3d_add_avg"}  # every Table 4 column with a measured counterpart
CONVERGENCE, INSTABILITY = "curve_epochs_to_converge", "curve_semi_max_rise"  # `CURVES`' statistics

CLAIMS: tuple[Claim, ...] = (
    # Table 1 (Sec. 5.2): "our method consistently outperforms baseline and DGCNN"
    *_both("t1-baseline", "GCN-Contact outperforms the Baseline (Table 1)", 244, "contactpose", "GCN-Contact", "Baseline", _T1),
    *_both("t1-dgcnn", "GCN-Contact outperforms DGCNN (Table 1)", 244, "contactpose", "GCN-Contact", "DGCNN", _T1),
    Claim(
        "t1-refines",
        "refining with GCN-Contact's contact improves Perturbed ContactPose on its 82.947 mm before refinement (joints, unaligned)",
        244,
        "contactpose",
        Side("GCN-Contact", "perturbed_joint_unaligned_mm", ("GCN-Contact", "perturbed_joint")),
        Side("GCN-Contact", "perturbed_before_joint_unaligned_mm", PERTURBED_CONTACTPOSE_INITIAL_JOINT_MM),
        True,
    ),
    # line 76: "less than half the learning parameters and faster convergence" (against the PointNet-based baseline)
    Claim(
        "t1-convergence",
        "GCN-Contact converges faster than the PointNet-based Baseline (epochs until the test-split loss has made 95 % of its fall)",
        76,
        "contactpose",
        Side("GCN-Contact", CONVERGENCE),
        Side("Baseline", CONVERGENCE),
        True,
    ),
    # Table 2 (Sec. 5.2): S2Contact against ContactOpt, Liu et al. and the initial pose it refines
    Claim(
        "t2-liu:ho3d_add_avg",
        "S2Contact outperforms Liu et al. by 11.5 % in average object ADD-0.1D (Table 2)",
        276,
        "ho3d",
        Side("S2Contact", "ho3d_add_avg", ("S2Contact", "add_avg")),
        Side("Liu et al.", "ho3d_add_avg", ("Liu et al.", "add_avg")),
        False,
        stated("11.5"),
        untestable="Liu et al. is the paper's published numbers only: the harness has no implementation of their method to run",
    ),
    *_both(
        "t2-contactopt",
        "S2Contact improves hand error over ContactOpt by 1 mm (joints) and 0.8 mm (mesh) (Table 2)",
        278,
        "ho3d",
        "S2Contact",
        "ContactOpt",
        {"ho3d_joint_mm": ("joint", stated("1")), "ho3d_mesh_mm": ("mesh", stated("0.8"))},
        True,
    ),
    *_both(
        "t2-contact",
        "S2Contact has less intersection volume and higher contact coverage than ContactOpt (Table 2)",
        279,
        "ho3d",
        "S2Contact",
        "ContactOpt",
        _pick(_T2, "ho3d_intersection_cm3", "ho3d_coverage"),
        True,
    ),
    *(
        Claim(
            f"t2-initial:{m}",
            "S2Contact improves on the initial image-based estimate it refines (Table 2)",
            272,
            "ho3d",
            Side("S2Contact", m, ("S2Contact", _T2[m])),
            Side("S2Contact", m.replace("ho3d_", "ho3d_before_"), ("Initial Pose", _T2[m])),
            _lower(m),
            needs_pseudo_labels=True,
        )
        for m in ("ho3d_joint_mm", "ho3d_mesh_mm", "ho3d_add_avg")
    ),
    # Table 3: "our method consistently shown improvements across all metrics" (the per-object ADDs too)
    *_both(
        "t3",
        "semi-supervision improves every metric on DexYCB (Table 3)",
        282,
        "dexycb",
        "semi-supervised",
        "w/o semi-supervised",
        _T3,
        True,
    ),
    # Table 4a: "increasing K improves immediately at K=10 but does not gain performance further"
    *_both("t4a-k10", "K = 10 improves on K = 5 (Table 4a)", 338, "ablation_k", "K=10", "K=5", _T4),
    *_both("t4a-k15", "K = 15 gains nothing over K = 10 (Table 4a)", 338, "ablation_k", "K=15", "K=10", _T4, bound=NO_GAIN),
    # Table 4b: "K=10, d=4 produce the best performance and do not improve by further increasing d"
    *_both("t4b-d2", "d = 4 improves on d = 2 (Table 4b)", 341, "ablation_d", "d=4", "d=2", _T4),
    *_both("t4b-d6", "d = 6 does not improve on d = 4 (Table 4b)", 341, "ablation_d", "d=6", "d=4", _T4, bound=NO_GAIN),
    # Table 4c: "the performance exceed the lower bound of (a) and similar to DGCNN's performance in Table 1 ...
    # separate K-NN is crucial"
    *(
        Claim(
            f"t4c-lower-bound:{m}",
            "one combined K-NN (4c, K* = 10) exceeds the lower bound of (a), K = 5 (Table 4)",
            344,
            "ablation_combined",
            Side("K*=10", m, ("K*=10", c)),
            Side("K=5", m, ("K=5", c)),
            _lower(m),
            b_experiment="ablation_k",
        )
        for m, c in _T4_ALL.items()
    ),
    *(
        Claim(
            f"t4c-separate:{m}",
            "separate K-NN (4b, d = 4) beats one combined K-NN (4c, K* = 10)",
            344,
            "ablation_d",
            Side("d=4", m, ("d=4", c)),
            Side("K*=10", m, ("K*=10", c)),
            True,
            b_experiment="ablation_combined",
        )
        for m, c in _T4.items()
    ),
    Claim(
        "t4c-dgcnn",
        "the combined K-NN (4c, K* = 10) performs similarly to DGCNN (Table 1), ContactPose joints",
        344,
        "ablation_combined",
        Side("K*=10", "contactpose_joint_unaligned_mm", ("K*=10", "contactpose_joint")),
        Side("DGCNN", "contactpose_joint_unaligned_mm", ("DGCNN", "contactpose_joint")),
        True,
        SIMILAR,
        b_experiment="contactpose",
    ),
    # line 206: "geometric consistency is insufficient to correct hand grasp": the geometric filters alone
    # (w/o L_SSIM) gain nothing on the hand over no semi-supervision
    *_both(
        "t5-geom-grasp",
        "the geometric filters alone (w/o L_SSIM) cannot correct the hand grasp: no gain over w/o semi (Table 5)",
        206,
        "ablation_ssl",
        "w/o L_SSIM",
        "w/o semi",
        {"ho3d_joint_mm": "joint", "ho3d_mesh_mm": "mesh"},
        True,
        NO_GAIN,
    ),
    # Table 5 (Sec. 5.3): "8.74mm while it is 9.92mm ... a significant 8.56% improvement"
    *_both(
        "t5-semi",
        "semi-supervision improves hand error (8.74 against 9.92 mm) and object ADD-0.1D by 8.56 % (Table 5)",
        380,
        "ablation_ssl",
        "w/ semi",
        "w/o semi",
        {"ho3d_joint_mm": ("joint", stated("1.18")), "ho3d_add_avg": ("add_avg", stated("8.56"))},
        True,
    ),
    *_both(
        "t5-cont",
        "disabling L_cont degrades object ADD-0.1D by 5.45 % (Table 5)",
        384,
        "ablation_ssl",
        "w/ semi",
        "w/o L_cont",
        {"ho3d_add_avg": ("add_avg", stated("5.45"))},
        True,
    ),
    Claim(
        "t5-cont-unstable",
        "disabling L_cont leads to unstable training (largest rise of the test-split loss between semi-supervised epochs)",
        384,
        "ablation_ssl",
        Side("w/ semi", INSTABILITY),
        Side("w/o L_cont", INSTABILITY),
        True,
        needs_pseudo_labels=True,
    ),
    *(
        claim
        for row in ("w/o L_Cham", "w/o L_SDF")
        for claim in (
            *_both(
                f"t5-geom-add-{row[6:]}",
                f"{row}: less than 2 % drop in object ADD-0.1D (Table 5)",
                386,
                "ablation_ssl",
                "w/ semi",
                row,
                {"ho3d_add_avg": "add_avg"},
                True,
                Bound("<", 2.0),
            ),
            *_both(
                f"t5-geom-cover-{row[6:]}",
                f"{row}: more than 5 % lower contact coverage (Table 5)",
                386,
                "ablation_ssl",
                "w/ semi",
                row,
                {"ho3d_coverage": "coverage"},
                True,
                Bound(">", 5.0),
            ),
        )
    ),
    *_both(
        "t5-ssim",
        "disabling L_SSIM increases hand joint error by 1 mm and object error by 8.04 % (Table 5)",
        388,
        "ablation_ssl",
        "w/ semi",
        "w/o L_SSIM",
        {"ho3d_joint_mm": ("joint", stated("1")), "ho3d_add_avg": ("add_avg", stated("8.04"))},
        True,
    ),
)


FORMS: dict[str, tuple[str, str]] = {  # a cost table's forms: impl -> (its rows' `model` suffix, what its claims describe)
    "default": ("", "as this harness runs"),
    "reference": (" (reference)", "as the authors' code ran"),
}
COST_OPS: dict[str, Callable[[float, float], bool]] = {"<": operator.lt, "<=": operator.le, ">=": operator.ge, ">": operator.gt}
MAC_BY_D = "cost_mac_by_d.csv"  # what a "flat" cost claim reads: backbone, form, d, <column> (bench.cost writes it)
MAC_FLAT_TOLERANCE = EQUIVALENCE_MARGIN  # "constant in d": largest / smallest memory access over the d sweep within 5 %
TIMINGS = "cost_timings.csv"  # what a timing claim's interval reads: model, repeat, forward_ms, train_ms (bench.cost writes it)
MEASURED_MEMORY = {"peak_forward_mib": "cuda_peak_forward_mib", "peak_train_mib": "cuda_peak_train_mib"}  # counted -> on the GPU


@dataclass(frozen=True)
class CostClaim:
    """A cost claim, tested against `bound` by `op` (`COST_OPS`): counts are exact (their interval is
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
        if self.op not in COST_OPS or self.form not in FORMS or self.kind not in ("ratio", "flat"):
            raise ValueError(f"cost claim {self.key!r}: op {self.op!r}, form {self.form!r} or kind {self.kind!r} unknown")

    def label(self, backbone: str) -> str:
        """The ``model`` of `backbone`'s row in this claim's form."""
        return backbone + FORMS[self.form][0]

    def test(self) -> str:
        if self.kind == "flat":
            return f"max/min {self.column} of {self.label(self.numerator)} over d {self.op} {self.bound:g}"
        return f"{self.label(self.numerator)} / {self.label(self.denominator)} {self.op} {self.bound:g}"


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


# ------------------------------------------------------------------ measured
class NotTestable(Exception):
    """A precondition of a claim failed; the message says which."""


def _columns(per_sample: Mapping[str, list], key: str) -> list[str]:
    """The per-sample columns a metric averages: ``add_avg`` is the mean of the per-object ADDs."""
    if key.endswith("add_avg"):
        prefix = key[: -len("avg")]
        return sorted(k for k in per_sample if k.startswith(prefix) and k != key)
    return [key]


CONVERGED_SHARE = 0.95  # "converged": the test-split loss has made this share of its fall from the first epoch to its lowest


def _losses(history: tuple | None) -> list[float]:
    return [float(h.val.get("loss", np.nan)) for h in history or ()]


def epochs_to_converge(record: RunRecord) -> float:
    """Epochs of supervised training until the labelled test-split loss first made `CONVERGED_SHARE`
    of its fall from the first epoch to its lowest: a model's own plateau, whatever its level."""
    loss = _losses(record.extra.history)
    if len(loss) < 2:
        raise NotTestable(f"{record.name!r} seed {record.seed}: its record holds no training curve (2 epochs or more)")
    target = loss[0] - CONVERGED_SHARE * (loss[0] - min(loss))
    return float(next(i for i, v in enumerate(loss, 1) if v <= target))


def semi_max_rise(record: RunRecord) -> float:
    """The largest rise of the labelled test-split loss from one epoch to the next over the
    semi-supervised stage, from the last supervised epoch on (0 where it only falls)."""
    if not record.extra.semi_history:
        raise NotTestable(f"{record.name!r} seed {record.seed}: its record holds no semi-supervised training curve")
    loss = _losses(record.extra.history)[-1:] + _losses(record.extra.semi_history)
    return float(np.max(np.diff(loss), initial=0.0))


CURVES: dict[str, Callable[[RunRecord], float]] = {CONVERGENCE: epochs_to_converge, INSTABILITY: semi_max_rise}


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


def verdict(effect_low: float, effect_high: float, bound: Bound, reference: float = np.nan) -> str:
    """The verdict of an interval (or a point: low = high) against a claim's bound (`VERDICT_RULES`);
    `reference`: side B's mean, which a relative bound is a fraction of."""
    return VERDICT_RULES[bound.op](effect_low, effect_high, bound.threshold(reference))


# Published numbers that are misprints (`bench.report.published` says why): no evidence, no effect to size a test by.
PAPER_MISPRINTS: dict[tuple[str, str, str], str] = {
    ("table1_contactpose", "DGCNN", "contactpose_mesh"): "DGCNN's ContactPose mesh error, printed as 32.988, is the Baseline's "
    "Perturbed ContactPose joint error again (4x DGCNN's own 8.767 joint error): a misprint in the paper",
}


def misprint(claim: Claim) -> str:
    """Why the paper's side of `claim` rests on a misprint (`PAPER_MISPRINTS`), or ""."""
    for side, exp in ((claim.a, claim.experiment), (claim.b, claim.b_experiment or claim.experiment)):
        if isinstance(side.paper, tuple):
            note = PAPER_MISPRINTS.get((get_experiment(exp).published_table, *side.paper))
            if note:
                return note
    return ""


def paper_effect(claim: Claim) -> float:
    """The claim's effect on the paper's own numbers (in the claim's direction), NaN where the paper
    prints one side nowhere or misprints it (`PAPER_MISPRINTS`)."""
    a, b = _paper_values(claim)
    return np.nan if a is None or b is None or misprint(claim) else improvement(a, b, claim.lower_is_better, relative=False)


def paper_margin(claim: Claim, effect: float) -> float:
    """How far the paper's `effect` lies beyond the claim's bound, in the claim's direction: the effect
    a test must resolve (for a stated magnitude, the magnitude itself). NaN for a "similar" claim, and
    where the paper's own numbers do not support the claim (no margin to resolve)."""
    m = claim.bound.threshold(_paper_values(claim)[1] or np.nan)
    margin = {">": effect - m, "<": m - effect, "by": m if effect >= m else np.nan}.get(claim.bound.op, np.nan)
    return margin if margin > 0 else np.nan


MDD_TARGET_SHARE = 1 / 3  # issue 26: the MDD at most one third of the paper's effect


def power_note(status: str, iv: Interval, claim: Claim, effect: float, margin: float) -> str:
    """What an inconclusive verdict means at this power (module docstring); "" for other verdicts and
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


def evaluate_claim(claim: Claim, recorded: Callable[[str], Recorded]) -> dict:
    """One claim against the records (`recorded`: an experiment's, by row): its interval, verdict and
    power (or why it is not testable)."""
    row = {"claim": claim.text, "key": claim.key, "line": claim.line, "table": claim.experiment, "metric": claim.a.metric}
    row["bound"] = claim.bound.describe()
    if claim.untestable:
        return _not_testable(row, claim.untestable)
    try:
        b_exp = claim.b_experiment or claim.experiment
        rec_a, rec_b = recorded(claim.experiment).rows, recorded(b_exp).rows
        a, ids_a = _side_values(rec_a, claim.experiment, claim.a)
        b, ids_b = _side_values(rec_b, b_exp, claim.b)
        if ids_a != ids_b:
            raise NotTestable(f"{claim.a.row!r} and {claim.b.row!r} were evaluated on different samples")
        if claim.needs_pseudo_labels:
            _accepted_labels(rec_a, claim)
        iv: Interval = paired_bootstrap(a, b, claim.lower_is_better)
    except NotTestable as why:
        return _not_testable(row, str(why))
    reference = side_mean(b)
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


def _cost_verdict(op: str, low: float, high: float, bound: float) -> str:
    """An interval's verdict against a cost bound: holds where all of it passes, contradicted where none does."""
    near, far = (high, low) if op in ("<", "<=") else (low, high)
    return HOLDS if COST_OPS[op](near, bound) else CONTRADICTED if not COST_OPS[op](far, bound) else INCONCLUSIVE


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
    status = _cost_verdict(claim.op, iv.low, iv.high, claim.bound)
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
    return tuple(pd.read_csv(out / name) if (out / name).is_file() else None for name in ("cost.csv", MAC_BY_D, TIMINGS))  # type: ignore[return-value]


def records_of(store: RunStore, profile: SweepProfile, seeds: int) -> Callable[[str], Recorded]:
    """`matching_records` of each experiment, read once."""
    return functools.cache(lambda experiment: matching_records(store, experiment, profile, seeds))


def check_claims(out: Path, profile: SweepProfile, seeds: int) -> pd.DataFrame:
    """Every claim against the records under `out` (and its cost tables): one row per claim."""
    recorded = records_of(RunStore(out / "runs"), profile, seeds)
    cost = evaluate_cost_claims(*read_cost_tables(out))
    return pd.DataFrame([evaluate_claim(c, recorded) for c in CLAIMS] + cost.to_dict("records"))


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


# ------------------------------------------------------------------ published
def _paper_value(side: Side, exp: str) -> float | None:
    if side.paper is None or isinstance(side.paper, float):
        return side.paper
    table = published(get_experiment(exp).published_table)
    row, col = side.paper
    value = table.at[row, col] if row in table.index and col in table.columns else np.nan
    return None if pd.isna(value) else float(value)


def _paper_values(claim: Claim) -> tuple[float | None, float | None]:
    return _paper_value(claim.a, claim.experiment), _paper_value(claim.b, claim.b_experiment or claim.experiment)


def check_on_paper() -> pd.DataFrame:
    """Every claim on the paper's own numbers (point values: holds or contradicted); not testable
    where the paper prints one side nowhere or the claim rests on a misprint (`PAPER_MISPRINTS`)."""
    rows = []
    for c in CLAIMS:
        a, b = _paper_values(c)
        row = {"claim": c.text, "key": c.key, "line": c.line, "table": c.experiment, "metric": c.a.metric, "bound": c.bound.describe()}
        if a is None or b is None or misprint(c):
            why = f"rests on a misprint: {misprint(c)}" if misprint(c) else "the paper prints no value for one side"
            rows.append(row | {"status": NOT_TESTABLE, "effect": np.nan, "paper": "", "why": why})
            continue
        e = improvement(a, b, c.lower_is_better, relative=False)
        rows.append(
            row | {"bound": c.bound.describe(b), "status": verdict(e, e, c.bound, b), "effect": e, "paper": f"{a:g} vs {b:g}", "why": ""}
        )
    return pd.DataFrame(rows)


# ------------------------------------------------------------------ report
INTRO = (
    "Tests: `effect > m` and `effect < m` (the interval beyond or below m: holds; on the other side: contradicted; "
    "containing m: inconclusive); a stated magnitude, `reaching X`, holds where the interval excludes 0 and reaches the "
    "smallest value that rounds to X, is contradicted where it lies below that, and inconclusive where it holds both 0 "
    f"and X; `gains nothing` is `effect < {EQUIVALENCE_MARGIN:.0%} of B` (non-inferiority at a margin declared before the "
    f"data: {EQUIVALENCE_MARGIN:.0%} of the reference row B's mean), `similar` is `|effect| < {EQUIVALENCE_MARGIN:.0%} of B` "
    "(equivalence: holds where the whole interval lies inside). "
    "Cost: counts are exact; times carry a t interval over repeats timed interleaved in one process; memory names where "
    "it was measured."
)


def markdown(df: pd.DataFrame, title: str, command: str, note: str = "") -> str:
    lines = [f"# {title}", "", f"`{command}`; line numbers refer to the paper's LaTeX source (`{PAPER_SOURCE}`).", "", INTRO, ""]
    lines += [note, ""] if note else []
    if "low" in df:
        lines += [
            "MDD: the minimum detectable difference, the smallest effect either way whose interval would exclude zero at the "
            "spread measured (the interval's larger half-width, in the metric's units). Paper effect: the claim's effect on the "
            "paper's numbers; target: a third of its margin beyond the claim's bound; samples for target: test samples that would "
            "reach it at the same seeds (more seeds: the seeds' spread alone exceeds it).",
            "",
            "| claim | line | metric | test | verdict | effect [95 % CI] | MDD | paper effect | MDD <= target | samples for target "
            "| seeds (a/b) | samples | note |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for r in df.itertuples():
            ci = "" if pd.isna(r.effect) else f"{r.effect:.3f} [{r.low:.3f}, {r.high:.3f}]"
            mdd = "" if pd.isna(r.mdd) else f"{r.mdd:.3f}"
            paper = "" if pd.isna(r.paper_effect) else f"{r.paper_effect:.3f}"
            target = "" if pd.isna(r.mdd_target) else f"{r.powered} ({r.mdd_target:.3f})"
            note = "; ".join(x for x in (r.why, f"inconclusive, {r.power}" if r.power else "") if x)
            lines.append(
                f"| {r.claim} | {r.line} | `{r.metric}` | {r.bound} | **{r.status}** | {ci} | {mdd} | {paper} | {target} "
                f"| {_samples(r.samples_for_target, r.seeds_for_target, r.samples_at_more_seeds)} | {r.seeds} | {r.samples} | {note} |"
            )
        lines += ["", *power_by_table(df)]
    else:
        lines += ["| claim | line | metric | test | verdict | effect | paper (a vs b) |", "|---|---|---|---|---|---|---|"]
        for r in df.itertuples():
            e = "" if pd.isna(r.effect) else f"{r.effect:.3f}"
            lines.append(f"| {r.claim} | {r.line} | `{r.metric}` | {r.bound} | **{r.status}** | {e} | {r.paper or r.why} |")
    counts = df["status"].value_counts()
    lines += ["", ", ".join(f"{counts.get(s, 0)} {s}" for s in VERDICTS) + ".", ""]
    return "\n".join(lines)


def _samples(n: float, seeds: float = np.nan, at_more: float = np.nan) -> str:
    """Samples for a target; where the seeds as run cannot reach it, the seeds that can and the samples
    needed at twice as many."""
    if pd.isna(n):
        return ""
    if not np.isinf(n):
        return f"{int(n):,}"
    return f"more seeds: >= {int(seeds)} (at {2 * int(seeds)}: {int(at_more):,} samples)" if not pd.isna(at_more) else "more seeds"


def power_by_table(df: pd.DataFrame) -> list[str]:
    """Markdown lines: per table (experiment) and metric, its test samples, seeds, and the range of
    its claims' MDDs, targets and samples for the targets."""
    measured = df[df["mdd"].notna()] if "mdd" in df else df.iloc[:0]
    if measured.empty:
        return []
    lines = [
        "## Power by table",
        "",
        "| table | metric | samples | seeds | MDD (min-max) | target (min) | samples for target (the claim needing most) |",
        "|---|---|---|---|---|---|---|",
    ]
    for (table, metric), g in measured.groupby(["table", "metric"], sort=False):
        seeds = ", ".join(sorted(set(g["seeds"])))
        target = "" if g["mdd_target"].isna().all() else f"{g['mdd_target'].min():.3f}"
        need = ""
        if g["samples_for_target"].notna().any():
            worst = g.loc[g["samples_for_target"].fillna(-1).idxmax()]  # the claim that needs most
            need = _samples(worst["samples_for_target"], worst["seeds_for_target"], worst["samples_at_more_seeds"])
        samples = ", ".join(str(n) for n in sorted(set(g["samples"])))
        lines.append(f"| {table} | `{metric}` | {samples} | {seeds} | {g['mdd'].min():.3f}-{g['mdd'].max():.3f} | {target} | {need} |")
    return [*lines, ""]


# ------------------------------------------------------------------ LaTeX
CLAIMS_PER_FLOAT = 5  # claim headings per float, so that each fits a page
# (header, width of a wrapped text column or "" for a number) of the columns after the claim heading:
# the measured report's and the on-paper report's
TEX_COLUMNS: dict[bool, tuple[tuple[str, str], ...]] = {
    True: (("metric", "66pt"), ("test", "66pt"), ("verdict", ""), ("effect [95 % CI]", "70pt"), ("MDD", "")),
    False: (("metric", "66pt"), ("test", "66pt"), ("verdict", ""), ("effect", ""), ("paper (A vs B)", "76pt")),
}
HEADING_WIDTH, WHY_WIDTH = "300pt", "128pt"  # a claim's wording across the columns; why a claim is not testable


def _wrap(text: str, width: str) -> str:
    """`text` (LaTeX) wrapped ragged-right at `width`; a ``\\parbox`` keeps ``\\raggedright`` off the row's end."""
    return rf"\parbox[t]{{{width}}}{{\raggedright {text}}}" if width else text


def _heading(text: str, line: int, span: int) -> str:
    """A claim's wording and its paper line, across `span` columns."""
    wording = _wrap(rf"\textit{{{latex_escape(text)}}} (line {line})", HEADING_WIDTH)
    return rf"\multicolumn{{{span}}}{{l}}{{{wording}}}"


def _group(table: str) -> str:
    """The paper table an experiment's claims belong to (``Table 4``), or the cost section."""
    return "cost (Sec. 1 and supplementary Table 4)" if table == "cost" else f"Table {TABLES[get_experiment(table).published_table]}"


def _digits(r: pd.Series) -> int:
    """Decimals for an effect and its interval: the first significant digit of its standard error
    (the interval's half-width over 1.96); three for an exact count."""
    return decimals((r["high"] - r["low"]) / 2 / 1.96, 3)


def _cells(r: pd.Series, measured: bool) -> list[str]:
    (_, w_metric), (_, w_test), _, (_, w_effect), (_, w_last) = TEX_COLUMNS[measured]
    cells = [
        _wrap(latex_escape(r["metric"].replace("_", " ")), w_metric),
        _wrap(latex_escape(r["bound"]), w_test),
        latex_escape(r["status"]),
    ]
    if pd.isna(r["effect"]):
        return [*cells, rf"\multicolumn{{2}}{{l}}{{{_wrap(latex_escape(r['why']), WHY_WIDTH)}}}"]
    if measured:
        k = _digits(r)
        effect = f"{r['effect']:.{k}f} [{r['low']:.{k}f}, {r['high']:.{k}f}]"
        last = "" if pd.isna(r["mdd"]) else f"{r['mdd']:.{k}f}"
    else:
        effect, last = f"{r['effect']:.3f}", r["paper"]
    return [*cells, _wrap(latex_escape(effect), w_effect), _wrap(latex_escape(last), w_last)]


def latex(df: pd.DataFrame, title: str, stem: str, measured: bool) -> str:
    """The report as LaTeX floats, one per paper table (and the cost claims), at most `CLAIMS_PER_FLOAT`
    claims each: each claim's wording as a heading row with its paper line, then one row per metric with its
    test, verdict and effect [interval] (measured) or effect and the paper's numbers; text wraps in
    ``p`` columns so that each float fits a 10 pt article's line (`latex_table.table_float`)."""
    columns = TEX_COLUMNS[measured]
    head = [" & ".join(latex_escape(h) for h, _ in columns) + r" \\"]
    align = "".join("l" if w else "r" for _, w in columns)
    floats, n = [], 0
    for group, rows in df.groupby(df["table"].map(_group), sort=False):
        claims = list(rows.groupby(["claim", "line"], sort=False))
        for part in range(0, len(claims), CLAIMS_PER_FLOAT):
            body: list[list[str] | None] = []
            for (text, line), g in claims[part : part + CLAIMS_PER_FLOAT]:
                if body:
                    body.append(MIDRULE)
                body.append([_heading(text, line, len(columns))])
                body += [_cells(r, measured) for _, r in g.iterrows()]
            n += 1
            chunks = -(-len(claims) // CLAIMS_PER_FLOAT)
            part_of = f" ({part // CLAIMS_PER_FLOAT + 1} of {chunks})" if chunks > 1 else ""
            caption = latex_escape(f"{title}: {group}{part_of}.")
            floats.append(table_float(f"C{n}", caption, f"tab:{stem}-{n}", tabular(align, head, body)))
    return "\n".join(floats)


@refuses
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m bench.report.claims",
        description="Test the paper's claims on the run records (or on its own numbers).",
        formatter_class=HelpFormatter,
        parents=[
            shared_parser(
                "seeds",
                profile={"help": "the sweep profile whose records to read"},
                out={"help": "where the records are and the report goes (results: the reference)"},
            )
        ],
    )
    ap.add_argument("--on-paper", action="store_true", help="test the claims on the published numbers instead")
    args = parse_with_plugins(ap, argv)
    if args.on_paper:
        try:
            writable_dir(args.out)
        except ValueError as err:
            refuse(ap, err, args.verbosity > 0)
    else:
        report_store(ap, args)
    write_claims(args.out, None if args.on_paper else SWEEP_PROFILES[args.profile], args.seeds)
    return 0


def write_claims(out: Path, profile: SweepProfile | None, seeds: int = 1) -> tuple[Path, Path]:
    """Test the claims on the records under `out` at `profile` (None: on the paper's own numbers),
    print the report and write it as ``claims.md`` / ``.tex`` (``claims_paper.*``); the paths."""
    if profile is None:
        df, stem, note = check_on_paper(), "claims_paper", ""
        title, command = "Claims of the S2Contact paper, tested on its own published numbers", "python -m bench.report.claims --on-paper"
    else:
        df, stem, note = check_claims(out, profile, seeds), "claims", legacy_note(out, profile, seeds)
        title = f"Claims of the S2Contact paper, tested (profile {profile.name}, {seeds} seed(s), paired bootstrap, 95 % intervals)"
        command = f"python -m bench.report.claims --profile {profile.name} --seeds {seeds}"
    text = markdown(df, title, command, note)
    md = write_text_atomic(out / f"{stem}.md", text)
    tex = write_text_atomic(out / f"{stem}.tex", f"% {command}\n" + latex(df, title, stem, measured=profile is not None))
    print(text)
    log.info("wrote %s and %s", md, tex)
    return md, tex


if __name__ == "__main__":
    raise SystemExit(main())
