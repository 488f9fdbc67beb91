"""The paper's claims (`CLAIMS`), each one comparison quoted with its line in the LaTeX source
(`PAPER_SOURCE`), and what the paper's own numbers say of them: its effect, its margin beyond the
claim's bound, its misprints (`PAPER_MISPRINTS`)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import pandas as pd

from bench.core.experiments import get_experiment
from bench.report.bootstrap import improvement
from bench.report.claims.curves import CONVERGENCE, INSTABILITY
from bench.report.claims.verdicts import NO_GAIN, SIMILAR, Bound, stated
from bench.report.published import PERTURBED_CONTACTPOSE_INITIAL_JOINT_MM, published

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


def _paper_value(side: Side, exp: str) -> float | None:
    if side.paper is None or isinstance(side.paper, float):
        return side.paper
    table = published(get_experiment(exp).published_table)
    row, col = side.paper
    value = table.at[row, col] if row in table.index and col in table.columns else np.nan
    return None if pd.isna(value) else float(value)


def _paper_values(claim: Claim) -> tuple[float | None, float | None]:
    return _paper_value(claim.a, claim.experiment), _paper_value(claim.b, claim.b_experiment or claim.experiment)
