"""The experiment registry: each experiment names its grid of runs and the table it makes.

A run is one (model variant, training, evaluation, seed); its config is plain JSON data (the run
store hashes it). Sizes come from a sweep profile (`SWEEP_PROFILES`): `smoke` for CI (seconds), `quick`
for the README's main job (minutes on 2 cores), `converged` for the committed tables (trained on
the paper-size world where more data and steps stop paying, the paper's refinement),
`converged-quick` for the tables before issue 26's regeneration at `converged`, `paper` for the
paper's settings. A variant with
`semi` set is pre-trained like the others, then trained semi-supervised (`s2contact.train.semi`) with the
profile's `SemiConfig` plus the variant's overrides (e.g. a filter switched off) on the unlabelled
HO-3D-like training frames. Image-based evaluation sets (HO-3D-, DexYCB-like) use the profile's
`image_eval`: the image-based refinement of hand and object, and the hand–object metrics.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any

from backbones.registry import Registry
from bench.core.configs import with_overrides
from bench.core.run_config import RunConfig, SetSize, check_model_keys, set_key
from bench.core.store import RunSpec
from s2contact.refine.diffcontact import REFINE_CONFIGS, RefineConfig
from s2contact.refine.evaluate import EvalConfig
from s2contact.train.filters import FilterConfig
from s2contact.train.semi import SemiConfig
from s2contact.train.trainer import TRAIN_PRESETS, TrainConfig

TRAIN_SET = ("synth_perturbed_contactpose", "train")
UNLABELLED_SET = ("synth_ho3d", "train")  # the semi-supervised stage's frames (no contact labels)
# each evaluation set's (dataset, split), `EVAL_SETS` below
EVAL_SET_PAIRS = {
    "perturbed": ("synth_perturbed_contactpose", "test"),
    "contactpose": ("synth_contactpose", "test"),
    "ho3d": ("synth_ho3d", "evaluation"),
    "dexycb": ("synth_dexycb", "s0_test"),
}


@dataclass(frozen=True)
class SweepProfile:
    """Dataset profile, training and evaluation settings of one sweep size: `train`/`eval` for
    the supervised stage and grasp sets, `semi_train`/`semi` for the semi-supervised stage,
    `image_eval` for image-based sets."""

    name: str
    data: str
    train: TrainConfig
    eval: EvalConfig
    semi_train: TrainConfig
    semi: SemiConfig
    image_eval: EvalConfig
    sets: Mapping[str, SetSize] = field(default_factory=dict)  # "dataset/split" -> a size other than `data`'s


def _image(iterations: int) -> object:
    return replace(REFINE_CONFIGS["image"], iterations=iterations)


# Table 5's recalibrated row (the profiles' default is the paper's thresholds): on 400 frames spread
# over world v2's paper-size HO-3D-like training split, the paper's t_dist kept 78 % of the converged
# seed-0 teacher's refined candidates but its t_pen and t_SSIM kept 13 % and 5 %, so they were raised
# to the candidates' median (rounded up), `s2contact.train.filters.calibrated`:
# python -m bench.studies.filter_stats --profile converged --teacher-row "ho3d:GCN-Contact w/o semi"
# --frames 400 (commit c226b63, results/filter_stats_converged_teacher.csv; the converged-quick
# teacher's 19.70 and 0.420 of c03e4e7 are in results/archive/c03e4e7-filter-stats-converged-quick-teacher/,
# world v1's 28.96 and 0.454 of 183c9ee in results/archive/183c9ee-filter-stats-v1/)
RECALIBRATED_FILTERS = FilterConfig(t_pen=22.22, t_ssim=0.430)

# the committed world-v1 records' profile, kept to read them until `converged` replaces them (issue 26,
# item 6): trains past the plateau of the convergence study (bench.studies.convergence: about
# 100-130 real steps at the paper's lr 1e-3; its committed CSV labels them 400-500,
# docs/training.md) for 400 steps (warm-up + cosine) on the quick world's 102 training grasps, and
# refines with the paper's settings and its 2,048 object points (512 move the oracle's end from the
# truth from 8.3 to 11.9 mm: results/ceiling/); the pseudo-label thresholds are the paper's (Table 5
# adds a row with RECALIBRATED_FILTERS)
CONVERGED_QUICK = SweepProfile(
    "converged-quick",
    "quick",
    TrainConfig(epochs=16, batch_size=16, obj_points=512, max_steps_per_epoch=25, lr_schedule="cosine", warmup_steps=20),
    EvalConfig(batch_size=32, refine=REFINE_CONFIGS["contactpose"]),
    # one epoch of 100 steps: the teacher labels the 2,400 frames once (the paper does not say how
    # often it relabels; a pass in each of 4 epochs of 25 steps made the stage 26.6 of sweep all's
    # 36.2 hours at 3 seeds on 2 cores, results/power/converged-f368148/)
    TrainConfig(epochs=1, batch_size=16, obj_points=512, max_steps_per_epoch=100),
    SemiConfig(obj_points=512),
    EvalConfig(batch_size=32, refine=REFINE_CONFIGS["image"], hand_object_metrics=True),
    {
        # the semi-supervised stage acts on the paper-size HO-3D-like training split (60 sequences
        # of 40 frames, 2,400 frames), as the paper uses HO-3D's whole training split
        set_key(*UNLABELLED_SET): SetSize(profile="paper"),
        # test sets from the paper-size world, sized by the power study (python -m
        # bench.studies.power, results/power/converged-210843d/: at 3 seeds, 767 Perturbed samples and
        # 368 HO-3D-like frames bring the MDDs to the issue's 1.2 mm and 0.35 mm); ContactPose's
        # 354 grasps and 200 DexYCB-like frames cost little beside them
        set_key(*EVAL_SET_PAIRS["perturbed"]): SetSize(profile="paper", samples=800),
        set_key(*EVAL_SET_PAIRS["ho3d"]): SetSize(profile="paper", samples=400),
        set_key(*EVAL_SET_PAIRS["contactpose"]): SetSize(profile="paper"),
        set_key(*EVAL_SET_PAIRS["dexycb"]): SetSize(profile="paper", samples=200),
    },
)

SWEEP_PROFILES = {
    "smoke": SweepProfile(
        "smoke",
        "smoke",
        TrainConfig(epochs=1, batch_size=4, obj_points=256, max_steps_per_epoch=2),
        EvalConfig(batch_size=8, obj_points=256, refine=replace(REFINE_CONFIGS["contactpose"], iterations=5, restarts=2)),
        TrainConfig(epochs=1, batch_size=4, obj_points=256, max_steps_per_epoch=2),
        SemiConfig(refine=_image(5), obj_points=256, label_batch_size=8),
        EvalConfig(batch_size=8, obj_points=256, refine=_image(5), hand_object_metrics=True),
    ),
    "quick": SweepProfile(
        "quick",
        "quick",
        TrainConfig(epochs=4, batch_size=16, obj_points=512, max_steps_per_epoch=28),
        EvalConfig(batch_size=32, obj_points=512, refine=replace(REFINE_CONFIGS["contactpose"], iterations=100, restarts=2)),
        TrainConfig(epochs=2, batch_size=16, obj_points=512, max_steps_per_epoch=20),
        SemiConfig(refine=_image(100), obj_points=512),
        EvalConfig(batch_size=32, obj_points=512, refine=_image(100), hand_object_metrics=True),
    ),
    "converged-quick": CONVERGED_QUICK,
    # `converged-quick` trained on the paper-size world's 1,414 training grasps (x 16 perturbations) for
    # 800 steps in 8 epochs of 100, where the data-scaling study's validation NLL stops paying
    # (bench.studies.data_scaling, docs/training.md "The converged profile"); an epoch of 100 steps
    # keeps its validation on the 800 test samples a small share of it
    "converged": replace(
        CONVERGED_QUICK,
        name="converged",
        train=replace(CONVERGED_QUICK.train, epochs=8, max_steps_per_epoch=100),
        sets={set_key(*TRAIN_SET): SetSize(profile="paper"), **CONVERGED_QUICK.sets},
    ),
    "paper": SweepProfile(
        "paper",
        "paper",
        TRAIN_PRESETS["s2contact"],
        EvalConfig(),
        TRAIN_PRESETS["s2contact"],
        SemiConfig(),
        EvalConfig(refine=REFINE_CONFIGS["image"], hand_object_metrics=True),
    ),
}


@dataclass(frozen=True)
class EvalSet:
    """A dataset split to evaluate on; `image` sets use the profile's image-based evaluation;
    `refine` overrides its refinement settings (`RefineConfig` fields)."""

    dataset: str
    split: str
    image: bool = False
    refine: Mapping[str, Any] = field(default_factory=dict)


def preset_overrides(preset: RefineConfig) -> dict[str, Any]:
    """The fields in which refinement preset `preset` differs from the default (`RefineConfig()`),
    as an evaluation set's overrides: the profile keeps its iteration count."""
    default = RefineConfig()
    return {f.name: getattr(preset, f.name) for f in fields(RefineConfig) if getattr(preset, f.name) != getattr(default, f.name)}


EVAL_SETS = {
    "perturbed": EvalSet(*EVAL_SET_PAIRS["perturbed"]),
    # ContactPose refines the captured grasp (the paper's mm-scale refinement) with ContactOpt's `fine`
    # preset, as both public codes do: one restart at the capture, small steps, no hand term, sharpened
    # targets (docs/world.md); the targets are each model's predicted contact, as the paper's column
    # differs by backbone
    "contactpose": EvalSet(*EVAL_SET_PAIRS["contactpose"], refine=preset_overrides(REFINE_CONFIGS["fine"])),
    "ho3d": EvalSet(*EVAL_SET_PAIRS["ho3d"], image=True),
    "dexycb": EvalSet(*EVAL_SET_PAIRS["dexycb"], image=True),
}


@dataclass(frozen=True)
class Variant:
    """One row: a backbone and its config overrides; `trained=False` is the untrained reference, and
    no backbone (`ORACLE`) refines towards the true contact: the ceiling of refinement."""

    name: str
    backbone: str | None
    model: dict = field(default_factory=dict)
    trained: bool = True
    published_row: str | None = None  # the paper's row this variant reproduces
    semi: dict | None = None  # semi-supervised stage: overrides of the profile's SemiConfig ({} = as is)
    note: str | None = None  # why the row deviates from the paper's setting (the caption states it)


ORACLE = Variant("ground-truth contact (oracle)", None, trained=False)  # a row of every table that refines


@dataclass(frozen=True)
class Column:
    """A table column: the run metric it shows, its header, and the paper's column beside it."""

    metric: str
    header: str
    published: str | None = None
    better: str = "min"
    beside: bool = False  # the other alignment convention, shown next to the headline hand error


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
    reference_rows: tuple[tuple[str, str | None], ...] = ()  # (row, paper row): from the runs' before-refinement metrics
    published_only: tuple[str, ...] = ()  # paper rows shown with their published numbers only (not reproduced here)
    transpose: bool = False  # the paper prints datasets as rows and models as column groups (Table 1)
    swept: tuple[str, str] | None = None  # an ablation: (the model parameter its rows vary, its figure's axis label)

    def specs(self, profile: SweepProfile, seeds: int, overrides: Mapping[str, Any] | None = None) -> list[RunSpec]:
        """The runs of this experiment at `profile` with `overrides` (`bench.core.run_config`), for seeds
        0 .. seeds − 1."""
        check_model_keys(overrides or {}, [v.backbone for v in self.variants if v.backbone is not None])
        configs = {v.name: run_config(v, profile, self.eval_sets).with_overrides(overrides or {}) for v in self.variants}
        return [RunSpec(self.name, v.name, configs[v.name], seed) for v in self.variants for seed in range(seeds)]


def run_config(variant: Variant, profile: SweepProfile, eval_sets: tuple[str, ...]) -> RunConfig:
    """The typed config of one row at `profile` (stages a row does not use are None)."""
    sets = [EVAL_SETS[name] for name in eval_sets]
    image = [name for name, s in zip(eval_sets, sets) if s.image]
    cfg = RunConfig(
        backbone=variant.backbone,
        model=dict(variant.model),
        data_profile=profile.data,
        train_set=TRAIN_SET,
        train=profile.train if variant.trained else None,
        eval=profile.eval,
        eval_sets={name: (s.dataset, s.split) for name, s in zip(eval_sets, sets)},
        image_eval=profile.image_eval if image else None,
        image_eval_sets=tuple(image),
        eval_set_refine={name: dict(s.refine) for name, s in zip(eval_sets, sets) if s.refine},
        semi=None if variant.semi is None else with_overrides(profile.semi, variant.semi),
        semi_train=None if variant.semi is None else profile.semi_train,
        unlabelled_set=None if variant.semi is None else UNLABELLED_SET,
    )
    read = {set_key(*pair) for pair in cfg.datasets()}
    return replace(cfg, set_sizes={k: v for k, v in profile.sets.items() if k in read})


def _hand_columns(prefix: str, paper_prefix: str, label: str, unaligned: bool = False) -> tuple[Column, ...]:
    """Joint and mesh error beside the paper's; `unaligned`: the headline is without Procrustes
    alignment (the paper's ContactPose convention) and the aligned errors follow as `beside` columns."""
    sep, headline = ("_" if paper_prefix else ""), ("_unaligned" if unaligned else "")
    cols = tuple(
        Column(f"{prefix}_{part}{headline}_mm", f"{label} {part}".strip(), f"{paper_prefix}{sep}{part}") for part in ("joint", "mesh")
    )
    if unaligned:
        cols += tuple(Column(f"{prefix}_{part}_mm", f"{label} {part} (PA)".strip(), None, beside=True) for part in ("joint", "mesh"))
    return cols


_HO3D_COLUMNS = (*_hand_columns("ho3d", "ho3d", "HO-3D"), Column("ho3d_add_avg", "HO-3D ADD-0.1D", "ho3d_add_avg", better="max"))
# the objects of the paper's Tables 2 and 3 (procedural stand-ins of the YCB objects)
_ADD_OBJECTS = (("mustard_bottle", "bottle"), ("potted_meat_can", "can"), ("bleach_cleanser", "bleach"))


def _contact_columns(prefix: str) -> tuple[Column, ...]:
    return (
        Column(f"{prefix}_coverage", "cover", "coverage", better="max"),
        Column(f"{prefix}_intersection_cm3", "inter", "intersection_mean"),
        Column(f"{prefix}_intersection_cm3_sample_std", "inter std", "intersection_std"),
    )


def _image_columns(prefix: str) -> tuple[Column, ...]:
    """Tables 2 and 3: hand error, ADD-0.1D per object and average, coverage, intersection."""
    return (
        *_hand_columns(prefix, "", ""),
        *(Column(f"{prefix}_add_{name}", f"ADD {short}", f"add_{short}", better="max") for name, short in _ADD_OBJECTS),
        Column(f"{prefix}_add_avg", "ADD avg", "add_avg", better="max"),
        *_contact_columns(prefix),
    )


_CONTACT_F1 = Column("contactpose_contact_f1", "contact F1", None, better="max")  # measured only: the contact map itself
_ABLATION_COLUMNS = (*_hand_columns("contactpose", "contactpose", "ContactPose", unaligned=True), _CONTACT_F1, *_HO3D_COLUMNS)


def _ablation(name: str, letter: str, what: str, swept: tuple[str, str], variants: tuple[Variant, ...]) -> Experiment:
    return Experiment(
        name,
        f"Table 4{letter}: GCN-Contact {what}",
        f"table4{letter}_{name}",
        "table4_ablation",
        f"GCN-Contact design choices (Table 4{letter}): {what}. Hand errors in mm: ContactPose without alignment (the paper's "
        "Table 1 convention; Procrustes-aligned (PA) beside), HO-3D after Procrustes alignment.",
        (*variants, ORACLE),
        _ABLATION_COLUMNS,
        ("contactpose", "ho3d"),
        reference_rows=(("before refinement", None),),
        swept=swept,
    )


EXPERIMENTS: Registry[Experiment] = Registry("experiment", hint="(python -m bench.sweep --list)")


def register(exp: Experiment) -> Experiment:
    """Add `exp` to `EXPERIMENTS` under its name (a plugin's own table: ``--import MODULE``), so that
    the sweep, the status and the reports find it; a name taken already raises. Returns `exp`."""
    return EXPERIMENTS.register(exp.name, exp)


register(
    Experiment(
        "contactpose",
        "Table 1: contact models + refinement on (Perturbed) ContactPose",
        "table1_contactpose",
        "table1_contactpose",
        "Hand error (mm) after contact-driven refinement (Table 1), without alignment as the paper reports it (its 82.947 mm "
        "Perturbed ContactPose start is the unaligned error); Procrustes-aligned (PA) beside. ContactPose refines the true "
        "grasp, its first restart unperturbed: the error is how far refinement moves a correct hand.",
        (
            Variant("Baseline", "pointnet2", published_row="Baseline"),
            Variant("DGCNN", "dgcnn", published_row="DGCNN"),
            Variant("GCN-Contact", "gcn_contact", published_row="GCN-Contact"),
            Variant("PointNet", "pointnet"),
            Variant("GCN-Contact combined", "gcn_contact_combined"),
            # the floor a trained row must clear: the same network with its initial weights (issue 10's 3-sigma check)
            Variant("untrained GCN-Contact", "gcn_contact", trained=False),
            ORACLE,
        ),
        (
            *_hand_columns("perturbed", "perturbed", "Perturbed", unaligned=True),
            *_hand_columns("contactpose", "contactpose", "ContactPose", unaligned=True),
        ),
        ("perturbed", "contactpose"),
        reference_rows=(("before refinement", "before refinement"),),
        transpose=True,
    )
)
register(
    _ablation(
        "ablation_k",
        "a",
        "number of neighbours K, no dilation",
        ("k", "$K$ (neighbours)"),
        (
            *(Variant(f"K={k}", "gcn_contact", {"k": k, "d": 1}, published_row=f"K={k}") for k in (5, 10, 15)),
            Variant("untrained K=10", "gcn_contact", {"k": 10, "d": 1}, trained=False),
        ),
    )
)
register(
    _ablation(
        "ablation_d",
        "b",
        "dilation d with K = 10",
        ("d", "$d$ (dilation)"),
        tuple(Variant(f"d={d}", "gcn_contact", {"k": 10, "d": d}, published_row=f"d={d}") for d in (2, 4, 6)),
    )
)
register(
    _ablation(
        "ablation_combined",
        "c",
        "one combined K-NN (K*), d = 4",
        ("k", "$K^*$ (combined neighbours)"),
        tuple(Variant(f"K*={k}", "gcn_contact_combined", {"k": k, "d": 4}, published_row=f"K*={k}") for k in (5, 10, 25)),
    )
)


_GCN = {"k": 10, "d": 4}  # the paper's GCN-Contact (the defaults, spelled out)
_RECALIBRATED = {"t_pen": RECALIBRATED_FILTERS.t_pen, "t_ssim": RECALIBRATED_FILTERS.t_ssim}
register(
    Experiment(
        "ho3d",
        "Table 2: refining image-based estimates on HO-3D, with and without semi-supervision",
        "table2_ho3d",
        "table2_ho3d",
        "Refining image-based hand-object estimates on HO-3D (Table 2): hand error (mm, Procrustes-aligned), object ADD-0.1D (%), "
        "contact coverage (%), intersection volume (cm³, mean and spread over frames). Every row refines with the same image-based "
        "DiffContact settings; Liu et al. is the paper's number only.",
        (
            Variant("ContactOpt", "pointnet2", published_row="ContactOpt"),
            Variant("GCN-Contact w/o semi", "gcn_contact", _GCN),
            Variant("S2Contact", "gcn_contact", _GCN, published_row="S2Contact", semi={}),
            ORACLE,
        ),
        _image_columns("ho3d"),
        ("ho3d",),
        reference_rows=(("Initial Pose", "Initial Pose"),),
        published_only=("Liu et al.",),
    )
)
register(
    Experiment(
        "dexycb",
        "Table 3: cross-dataset generalisation on DexYCB (the HO-3D models, three shared objects)",
        "table3_dexycb",
        "table3_dexycb",
        "Cross-dataset generalisation on DexYCB (Table 3): the models of Table 2, with and without semi-supervision on HO-3D, "
        "refining DexYCB-like image-based estimates of the three shared objects.",
        (
            Variant("w/o semi-supervised", "gcn_contact", _GCN, published_row="w/o semi-supervised"),
            Variant("semi-supervised", "gcn_contact", _GCN, published_row="semi-supervised", semi={}),
            ORACLE,
        ),
        _image_columns("dexycb"),
        ("dexycb",),
        reference_rows=(("Initial Pose", None),),
    )
)
register(
    Experiment(
        "ablation_ssl",
        "Table 5: pseudo-label filters and the consistency loss under semi-supervision on HO-3D",
        "table5_ablation_ssl",
        "table5_ablation_ssl",
        "Filtering constraints and the consistency loss of the semi-supervised stage on HO-3D (Table 5).",
        (
            Variant("w/o semi", "gcn_contact", _GCN, published_row="w/o semi"),
            Variant("w/ semi", "gcn_contact", _GCN, published_row="w/ semi", semi={}),
            Variant(
                "w/ semi, recalibrated thresholds",
                "gcn_contact",
                _GCN,
                semi={"filters": _RECALIBRATED},
                note=(
                    "placed at the median of the teacher's refined candidates, "
                    "of which the paper's values kept 14.75 and 5 % (all three together 0.25 %)"
                ),
            ),
            Variant("w/o L_Cham", "gcn_contact", _GCN, published_row="w/o L_Cham", semi={"filters": {"chamfer": False}}),
            Variant("w/o L_SDF", "gcn_contact", _GCN, published_row="w/o L_SDF", semi={"filters": {"penetration": False}}),
            Variant("w/o L_cont", "gcn_contact", _GCN, published_row="w/o L_cont", semi={"consistency_weight": 0.0}),
            Variant("w/o L_SSIM", "gcn_contact", _GCN, published_row="w/o L_SSIM", semi={"filters": {"ssim": False}}),
            ORACLE,
        ),
        (*_hand_columns("ho3d", "", ""), Column("ho3d_add_avg", "ADD-0.1D", "add_avg", better="max"), *_contact_columns("ho3d")),
        ("ho3d",),
        reference_rows=(("before refinement", None),),
    )
)


def get_experiment(name: str) -> Experiment:
    """The registered experiment `name`; KeyError naming the registered ones for an unknown name."""
    return EXPERIMENTS[name]


__all__ = [
    *(
        "EVAL_SETS",
        "EXPERIMENTS",
        "ORACLE",
        "RECALIBRATED_FILTERS",
        "SWEEP_PROFILES",
        "Column",
        "EvalSet",
        "Experiment",
        "SweepProfile",
        "Variant",
    ),
    *("get_experiment", "register", "run_config"),
]
