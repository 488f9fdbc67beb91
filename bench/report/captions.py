"""What a generated table's caption states beyond the paper's: every way its numbers differ from the
paper's setting (world, test-set sizes, profile, seeds, recalibrated thresholds, simulated rows, the
hand-error convention) and how to read them (precision, bold, the smallest difference they resolve)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields

from bench.core.configs import with_overrides
from bench.core.experiments import ORACLE, SweepProfile
from bench.report.layout import PaperLayout
from bench.report.names import DATASETS
from bench.report.paper_table import SHORT_LABELS, SPREAD, TYPOS, Frames, row_labels
from bench.report.tables import latex_escape
from s2contact.train.filters import FilterConfig

# LaTeX names of the pseudo-label thresholds (s2contact.train.filters.FilterConfig fields)
THRESHOLDS = {"t_dist": r"$t_{dist}$", "t_pen": r"$t_{pen}$", "t_ssim": r"$t_{SSIM}$"}
CITATION = r"S$^2$Contact (Tse et al., ECCV 2022)"


@dataclass(frozen=True)
class Facts:
    """What the runs behind a table were: profile, seeds, world, test samples per evaluation set and
    the minimum detectable difference of the headline comparison per column header."""

    profile: SweepProfile
    seeds: int
    synthetic: bool = True
    samples: Mapping[str, int] = field(default_factory=dict)
    mdd: Mapping[str, float] = field(default_factory=dict)
    worlds: tuple[str, ...] = ()  # the world variants of the runs (s2contact.data.world); () when unknown


def _sets(frames: Frames) -> list[str]:
    return list(dict.fromkeys(s for exp, _ in frames for s in exp.eval_sets))


def world(frames: Frames, facts: Facts) -> str:
    """Which data, and how many test samples per set."""
    size = {s: f" {facts.samples[s]}" if s in facts.samples else " (size not recorded)" for s in _sets(frames)}
    sizes = ", ".join(rf"\emph{{{DATASETS.get(s, s)}}}{n}" for s, n in size.items())
    if facts.synthetic:
        variant = f"world {', '.join(facts.worlds)}, " if facts.worlds else ""
        profile = latex_escape(facts.profile.data)
        where = f"this harness's synthetic stand-ins of the datasets ({variant}data profile {profile}), not the real ones"
    else:
        where = "the real datasets (--data)"
    return f"Ours: measured on {where}; test samples: {sizes}."


def protocol(facts: Facts) -> str:
    """Profile, seeds and how a value is rounded."""
    return (
        f"Profile {latex_escape(facts.profile.name)}, {facts.seeds} seed(s); each value is the mean over seeds rounded to the first "
        "significant digit of its standard error (the paper's precision where the seeds agree or there is one); the CSV "
        "beside keeps mean, std and seeds."
    )


def bold_rule(layout: PaperLayout, frames: Frames) -> str:
    within = f" within each of {', '.join(b.tag for b in layout.blocks)}" if len(frames) > 1 else ""
    return (
        f"Bold: in the paper's numbers as the paper prints it; in ours, the best trained model of each column{within} at the "
        "shown precision (ties all bold), never a reference row."
    )


def thresholds(frames: Frames, profile: SweepProfile) -> str:
    """The pseudo-label thresholds of the semi-supervised rows: the profile's, and each row's own
    where they differ from the paper's, with the reason the row states (`Variant.note`)."""
    rows = [v for exp, _ in frames for v in exp.variants if v.semi is not None]
    if not rows:
        return ""
    paper = FilterConfig()

    def changed(used: FilterConfig) -> str:
        pairs = [
            (THRESHOLDS.get(f.name, latex_escape(f.name)), getattr(used, f.name), getattr(paper, f.name))
            for f in fields(FilterConfig)
            if isinstance(getattr(paper, f.name), float) and getattr(used, f.name) != getattr(paper, f.name)
        ]
        if not pairs:
            return ""
        return f"{' and '.join(f'{n} = {u:g}' for n, u, _ in pairs)} (the paper: {' and '.join(f'{p:g}' for _, _, p in pairs)})"

    default = changed(profile.semi.filters)
    out = [
        f"The semi-supervised rows filter pseudo labels with {default} (profile {latex_escape(profile.name)})."
        if default
        else "The semi-supervised rows filter pseudo labels with the paper's thresholds."
    ]
    for v in {v.name: v for v in rows}.values():
        own = changed(with_overrides(profile.semi, v.semi or {}).filters)
        if own and own != default:
            out.append(f"{latex_escape(v.name)} uses {own}" + (f": {latex_escape(v.note)}." if v.note else "."))
    return " ".join(out)


def simulated(layout: PaperLayout, frames: Frames) -> str:
    """Rows whose measured values come from a simulation, and rows that are the paper's numbers only."""
    labels = row_labels(layout)
    out = [f"{labels.get(row, row)}: {what}." for row, what in layout.simulated]
    only = [labels.get(r, latex_escape(r)) for exp, _ in frames for r in exp.published_only]
    if only:
        out.append(f"{', '.join(only)}: the paper's numbers only (not reproduced).")
    return " ".join(out)


# the unit of each kind of column other than the hand errors, named as a caption states it
UNITS = (("add_", r"ADD-0.1D in \%"), ("coverage", r"coverage in \%"), ("intersection", "intersection in cm$^3$"))


def convention(frames: Frames) -> str:
    """Which hand errors are Procrustes-aligned (the paper reports ContactPose without alignment), and
    the units of the other columns the table has."""
    unaligned = {}
    for exp, _ in frames:
        for c in exp.columns:
            if c.published and not c.beside and "_joint" in c.metric:
                unaligned.setdefault(c.metric.partition("_")[0], "unaligned" in c.metric)
    parts = [rf"\emph{{{DATASETS.get(s, s)}}} {'without alignment' if u else 'after Procrustes alignment'}" for s, u in unaligned.items()]
    kinds = {c.metric.partition("_")[2] for exp, _ in frames for c in exp.columns if c.published}
    units = [unit for prefix, unit in UNITS if any(k.startswith(prefix) for k in kinds)]
    return f"Hand errors in mm: {', '.join(parts)}, as the paper reports them" + (f"; {', '.join(units)}." if units else ".")


def spread(frames: Frames) -> str:
    """What "±" after a measured mean is: the spread over test frames, as the paper prints it."""
    if not any(c.metric.endswith(SPREAD) for exp, _ in frames for c in exp.columns):
        return ""
    return (
        r"Ours after $\pm$: the standard deviation over test frames (as the paper's), averaged over seeds and shown at "
        "its mean's precision; the spread over seeds is in the CSV."
    )


def mdd_text(value: float) -> str:
    """A minimum detectable difference as a caption prints it: two significant digits (none dropped),
    whole units from 10 up; a zero interval says that every sample agrees, not that any difference shows."""
    if value == 0:
        return "n/a (both rows agree on every sample)"
    return f"{value:.0f}" if abs(value) >= 10 else f"{value:#.2g}".rstrip(".")


def power(layout: PaperLayout, facts: Facts) -> str:
    """The minimum detectable difference of the headline comparison, per column."""
    shown = {k: v for k, v in facts.mdd.items() if v == v}
    if not layout.contrast or not shown:
        return ""
    labels = row_labels(layout)
    a, b = (labels.get(r, r) for r in layout.contrast)
    values = ", ".join(f"{latex_escape(k)} {mdd_text(v)}" for k, v in shown.items())
    return (
        f"Minimum detectable difference between {a} and {b} (paired bootstrap over samples and seeds, 95 \\%, "
        f"bench.report.bootstrap): {values}."
    )


def typo(frames: Frames, layout: PaperLayout) -> str:
    return "".join(rf" $^\dagger$ {why}." for (table, _, _), why in TYPOS.items() if table == layout.table)


def main_caption(layout: PaperLayout, frames: Frames, facts: Facts) -> str:
    """The sentences after the paper's caption."""
    cell = "ours on the first line of each row, the paper's numbers as printed below" if layout.stacked else "ours (paper, as printed)"
    parts = [
        f"Each cell: {cell}; paper: {CITATION}, Table {layout.number}.",
        world(frames, facts),
        protocol(facts),
        convention(frames),
        spread(frames),
        thresholds(frames, facts.profile),
        simulated(layout, frames),
        bold_rule(layout, frames),
        power(layout, facts),
    ]
    return " ".join(p for p in parts if p) + typo(frames, layout)


def _at_truth(frames: Frames, row: str) -> str:
    """Where input row `row` has no hand error (the set refines the true hand itself), said so."""
    zero = {
        c.metric.partition("_")[0]
        for exp, df in frames
        if "row" in df
        for c in exp.columns
        if "_joint" in c.metric and not c.beside and c.metric in df and (df.loc[df["row"] == row, c.metric] == 0).any()
    }
    sets = ", ".join(rf"\emph{{{DATASETS.get(s, s)}}}" for s in sorted(zero))
    return f" (on {sets} the true hand itself, hence 0)" if zero else ""


def references(frames: Frames) -> str:
    """What each reference row of the frames' experiments is (the companion holds them all)."""
    variants = [v for exp, _ in frames for v in exp.variants]
    inputs = dict.fromkeys(name for exp, _ in frames for name, _ in exp.reference_rows)
    shown = []
    if any(v.name == ORACLE.name for v in variants):
        shown.append(f"{SHORT_LABELS[ORACLE.name]}: refinement towards the ground-truth contact, the ceiling")
    shown += [f"{latex_escape(name)}: the input refinement starts from{_at_truth(frames, name)}" for name in inputs]
    if any(not v.trained and v.backbone is not None for v in variants):
        shown.append("untrained: the network with its initial weights, the floor")
    return f"References: {'; '.join(shown)}." if shown else ""


def companion_caption(layout: PaperLayout, frames: Frames, facts: Facts) -> str:
    """The companion's caption: what it adds to the paper's table, and the same deviations."""
    aligned = any(c.beside and "_joint" in c.metric for exp, _ in frames for c in exp.columns)
    parts = [
        f"Every measured row and column of Table {layout.number} (ours only), with the rows the paper does not have "
        f"(other networks and references) and the columns it does not print" + ("; PA: after Procrustes alignment." if aligned else "."),
        references(frames),
        world(frames, facts),
        protocol(facts),
        spread(frames),
        thresholds(frames, facts.profile),
        simulated(layout, frames),
        "Bold: the best trained network of each column within a block at the shown precision (ties all bold), never a reference.",
    ]
    return " ".join(p for p in parts if p)
