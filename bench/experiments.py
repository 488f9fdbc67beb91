"""The experiment registry: each experiment names its grid of runs and the table it makes.

A run is one (model variant, training, evaluation, seed); its config is plain JSON data (the run
store hashes it). Sizes come from a sweep profile (`PROFILES`): `smoke` for CI (seconds), `quick`
for the README's main job (minutes on 2 cores), `paper` for the paper's settings. Columns of a
table that belong to a stage not built yet are declared with ``stage=...`` and shown as "not run".
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace

from s2contact.evaluate import EvalConfig
from s2contact.refine import REFINE_CONFIGS
from s2contact.train import TRAIN_PRESETS, TrainConfig

from .store import RunSpec


@dataclass(frozen=True)
class SweepProfile:
    """Dataset profile, training and evaluation settings of one sweep size."""

    name: str
    data: str
    train: TrainConfig
    eval: EvalConfig


PROFILES = {
    "smoke": SweepProfile(
        "smoke", "smoke",
        TrainConfig(epochs=1, batch_size=4, obj_points=256, max_steps_per_epoch=2),
        EvalConfig(batch_size=8, obj_points=256, refine=replace(REFINE_CONFIGS["contactpose"], iterations=5, restarts=2)),
    ),
    "quick": SweepProfile(
        "quick", "quick",
        TrainConfig(epochs=4, batch_size=16, obj_points=512, max_steps_per_epoch=28),
        EvalConfig(batch_size=32, obj_points=512, refine=replace(REFINE_CONFIGS["contactpose"], iterations=100, restarts=2)),
    ),
    "paper": SweepProfile("paper", "paper", TRAIN_PRESETS["s2contact"], EvalConfig()),
}

# evaluation sets: name -> (dataset, split)
EVAL_SETS = {
    "perturbed": ("synth_perturbed_contactpose", "test"),
    "contactpose": ("synth_contactpose", "test"),
}
TRAIN_SET = ("synth_perturbed_contactpose", "train")


@dataclass(frozen=True)
class Variant:
    """One row: a backbone and its config overrides; `trained=False` is the untrained reference."""

    name: str
    backbone: str
    model: dict = field(default_factory=dict)
    trained: bool = True
    published_row: str | None = None  # the paper's row this variant reproduces


@dataclass(frozen=True)
class Column:
    """A table column: the run metric it shows, its header, and the paper's column beside it."""

    metric: str
    header: str
    published: str | None = None
    better: str = "min"
    stage: str | None = None  # a stage not built yet: the column says "not run"


@dataclass(frozen=True)
class Experiment:
    name: str
    summary: str
    table: str  # output stem under results/
    published_table: str
    caption: str
    variants: tuple[Variant, ...]
    columns: tuple[Column, ...]
    eval_sets: tuple[str, ...]
    reference_rows: tuple[str, ...] = ()  # rows computed from the runs' before-refinement metrics

    def specs(self, profile: SweepProfile, seeds: int) -> list[RunSpec]:
        """The runs of this experiment at `profile`, for seeds 0 .. seeds − 1."""
        return [RunSpec(self.name, v.name, run_config(v, profile, self.eval_sets), seed) for v in self.variants for seed in range(seeds)]


def run_config(variant: Variant, profile: SweepProfile, eval_sets: tuple[str, ...]) -> dict:
    """The full, JSON-able config of one run."""
    return {
        "backbone": variant.backbone,
        "model": dict(variant.model),
        "data_profile": profile.data,
        "train_set": list(TRAIN_SET),
        "train": asdict(profile.train) if variant.trained else None,
        "eval": asdict(profile.eval),
        "eval_sets": {name: list(EVAL_SETS[name]) for name in eval_sets},
    }


def _hand_columns(prefix: str, paper_prefix: str, label: str, stage: str | None = None) -> tuple[Column, ...]:
    return (
        Column(f"{prefix}_joint_mm", f"{label} joint", f"{paper_prefix}_joint", stage=stage),
        Column(f"{prefix}_mesh_mm", f"{label} mesh", f"{paper_prefix}_mesh", stage=stage),
    )


_HO3D_COLUMNS = (
    *_hand_columns("ho3d", "ho3d", "HO-3D", stage="semi-supervised (HO-3D)"),
    Column("ho3d_add_avg", "HO-3D ADD-0.1D", "ho3d_add_avg", better="max", stage="semi-supervised (HO-3D)"),
)
_CONTACT_F1 = Column("contactpose_contact_f1", "contact F1", None, better="max")  # measured only: the contact map itself
_ABLATION_COLUMNS = (*_hand_columns("contactpose", "contactpose", "ContactPose"), _CONTACT_F1, *_HO3D_COLUMNS)


def _ablation(name: str, letter: str, what: str, variants: tuple[Variant, ...]) -> Experiment:
    return Experiment(
        name, f"Table 4{letter}: GCN-Contact {what}", f"table4{letter}_{name}", "table4_ablation",
        f"GCN-Contact design choices (Table 4{letter}): {what}. Hand errors in mm after Procrustes alignment.",
        variants, _ABLATION_COLUMNS, ("contactpose",),
    )


EXPERIMENTS: dict[str, Experiment] = {}


def register(exp: Experiment) -> Experiment:
    if exp.name in EXPERIMENTS:
        raise ValueError(f"experiment {exp.name!r} is already registered")
    EXPERIMENTS[exp.name] = exp
    return exp


register(Experiment(
    "contactpose", "Table 1: contact models + refinement on (Perturbed) ContactPose", "table1_contactpose", "table1_contactpose",
    "Hand error (mm, Procrustes-aligned) after contact-driven refinement (Table 1).",
    (
        Variant("Baseline", "pointnet2", published_row="Baseline"),
        Variant("DGCNN", "dgcnn", published_row="DGCNN"),
        Variant("GCN-Contact", "gcn_contact", published_row="GCN-Contact"),
        Variant("PointNet", "pointnet"),
        Variant("GCN-Contact combined", "gcn_contact_combined"),
    ),
    (*_hand_columns("perturbed", "perturbed", "Perturbed"), *_hand_columns("contactpose", "contactpose", "ContactPose")),
    ("perturbed", "contactpose"),
    reference_rows=("before refinement",),
))
register(_ablation("ablation_k", "a", "number of neighbours K, no dilation", (
    *(Variant(f"K={k}", "gcn_contact", {"k": k, "d": 1}, published_row=f"K={k}") for k in (5, 10, 15)),
    Variant("untrained K=10", "gcn_contact", {"k": 10, "d": 1}, trained=False),
)))
register(_ablation("ablation_d", "b", "dilation d with K = 10", tuple(
    Variant(f"d={d}", "gcn_contact", {"k": 10, "d": d}, published_row=f"d={d}") for d in (2, 4, 6)
)))
register(_ablation("ablation_combined", "c", "one combined K-NN (K*), d = 4", tuple(
    Variant(f"K*={k}", "gcn_contact_combined", {"k": k, "d": 4}, published_row=f"K*={k}") for k in (5, 10, 25)
)))


def get_experiment(name: str) -> Experiment:
    try:
        return EXPERIMENTS[name]
    except KeyError:
        raise KeyError(f"unknown experiment {name!r}; available: {', '.join(EXPERIMENTS)} (python -m bench.sweep --list)") from None


__all__ = ["EVAL_SETS", "EXPERIMENTS", "PROFILES", "Column", "Experiment", "SweepProfile", "Variant", "get_experiment"]
