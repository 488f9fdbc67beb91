"""The numbers of the paper's Tables 1-5, as published, for table builders to join with measured values.

Source: Tse et al., "S2Contact: Graph-based Network for 3D Hand-Object Contact Estimation with
Semi-Supervised Learning", ECCV 2022; transcribed from the paper's LaTeX. Each number is one
`Published` (table, row, column, value, printed text); `published(table)` gives one table as a
DataFrame (index ``row`` in the paper's order, columns in the order below, NaN where the paper prints
"-").

Units: hand errors (``*joint``, ``*mesh``) are mean end-point errors in mm (lower is better);
``add_*`` is the object ADD-0.1D score in % (higher is better); ``coverage`` is contact coverage in %
(higher is better); ``intersection_mean`` / ``intersection_std`` are the hand-object intersection volume
in cm³ (the paper's "mean ± std"; lower is better). `UNITS` and `better` say the same per column.

Tables, rows and columns (rows named as below; `bench.report.layout` holds the labels the paper prints):

``table1_contactpose`` (Table 1, hand error in mm, refining ContactPose grasps; the paper's layout is
transposed, datasets as rows and models as column groups):
    rows ``Baseline`` (PointNet++ contact model of ContactOpt), ``DGCNN``, ``GCN-Contact`` ("Ours");
    columns ``perturbed_joint``, ``perturbed_mesh`` (Perturbed ContactPose: large errors),
    ``contactpose_joint``, ``contactpose_mesh`` (ContactPose: small errors).
``table2_ho3d`` (Table 2, refining image-based estimates on HO-3D):
    rows ``Initial Pose`` (Hasson et al.), ``ContactOpt``, ``Liu et al.``, ``S2Contact`` ("Ours");
    columns ``joint``, ``mesh``, ``add_bottle``, ``add_can``, ``add_bleach``, ``add_avg``, ``coverage``,
    ``intersection_mean``, ``intersection_std``.
``table3_dexycb`` (Table 3, cross-dataset generalisation on DexYCB; same columns as Table 2):
    rows ``w/o semi-supervised``, ``semi-supervised``.
``table4_ablation`` (Table 4, GCN-Contact design choices):
    rows (a) ``K=5``, ``K=10``, ``K=15`` (K neighbours, no dilation), (b) ``d=2``, ``d=4``, ``d=6``
    (dilation with K=10), (c) ``K*=5``, ``K*=10``, ``K*=25`` (one combined K-NN, d=4);
    columns ``contactpose_joint``, ``contactpose_mesh`` (ContactPose), ``ho3d_joint``, ``ho3d_mesh``,
    ``ho3d_add_avg`` (HO-3D without semi-supervised learning; the paper's "add-0.1d").
``table5_ablation_ssl`` (Table 5, pseudo-label filtering constraints, semi-supervised on HO-3D):
    rows ``w/o semi``, ``w/ semi``, ``w/o L_Cham``, ``w/o L_SDF``, ``w/o L_cont``, ``w/o L_SSIM``;
    columns ``joint``, ``mesh``, ``add_avg`` (the paper's "add-0.1d"), ``coverage``,
    ``intersection_mean``, ``intersection_std``.

Cross-checks that hold in the paper: Table 1 GCN-Contact ContactPose = Table 4 ``d=4`` ContactPose;
Table 4 ``d=4`` HO-3D = Table 5 ``w/o semi``; Table 2 S2Contact = Table 5 ``w/ semi`` rounded to one
decimal; every ``add_avg`` with per-object scores is their mean to the printed precision.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import pandas as pd


@dataclass(frozen=True)
class Published:
    """One published number: `value` as a float, `printed` as the paper prints it (for its precision)."""

    table: str
    row: str
    column: str
    value: float
    printed: str = ""
    bold: bool = False  # printed in bold by the paper (`PublishedTable.bold`)

    @property
    def decimals(self) -> int:
        text = self.printed or repr(self.value)
        return len(text.split(".")[1]) if "." in text else 0


_HO_COLUMNS = (
    "joint",
    "mesh",
    "add_bottle",
    "add_can",
    "add_bleach",
    "add_avg",
    "coverage",
    "intersection_mean",
    "intersection_std",
)


@dataclass(frozen=True)
class PublishedTable:
    """One table of the paper as printed: its `number`, its `columns`, each row's cells in column order
    (`grid`: "-" where the paper has none, "a±b" for the intersection volume's mean and std), and the
    rows it prints in bold (`bold`: every cell of each, as its LaTeX has \\textbf on all of them and on no
    other cell; reproduced as printed, never recomputed)."""

    number: int
    columns: tuple[str, ...]
    grid: dict[str, tuple[str, ...]]
    bold: tuple[str, ...]


PUBLISHED_TABLES: dict[str, PublishedTable] = {
    "table1_contactpose": PublishedTable(
        1,
        ("perturbed_joint", "perturbed_mesh", "contactpose_joint", "contactpose_mesh"),
        {
            "Baseline": ("32.988", "33.147", "8.880", "8.769"),
            # DGCNN's ContactPose mesh error is printed as 32.988 -- the Baseline's Perturbed ContactPose
            # joint error, and ~4x its own joint error (8.767); it looks like a copy-paste typo in the paper.
            # Transcribed as printed.
            "DGCNN": ("32.592", "32.762", "8.767", "32.988"),
            "GCN-Contact": ("29.442", "30.635", "5.878", "5.765"),
        },
        ("GCN-Contact",),
    ),
    "table2_ho3d": PublishedTable(
        2,
        _HO_COLUMNS,
        {
            "Initial Pose": ("11.1", "11.0", "-", "-", "-", "74.5", "4.4", "15.3±21.1"),
            "ContactOpt": ("9.7", "9.7", "-", "-", "-", "75.5", "14.7", "6.0±6.7"),
            "Liu et al.": ("9.9", "9.5", "69.6", "53.2", "86.9", "69.9", "-", "-"),
            "S2Contact": ("8.7", "8.9", "79.1", "71.8", "93.3", "81.4", "19.2", "3.5±1.8"),
        },
        ("S2Contact",),
    ),
    "table3_dexycb": PublishedTable(
        3,
        _HO_COLUMNS,
        {
            "w/o semi-supervised": ("13.0", "13.7", "76.9", "46.2", "68.4", "63.8", "4.1", "16.0±12.3"),
            "semi-supervised": ("11.8", "12.1", "83.6", "53.7", "74.2", "70.5", "9.3", "10.5±7.9"),
        },
        ("semi-supervised",),
    ),
    "table4_ablation": PublishedTable(
        4,
        ("contactpose_joint", "contactpose_mesh", "ho3d_joint", "ho3d_mesh", "ho3d_add_avg"),
        {
            "K=5": ("8.252", "8.134", "12.69", "12.86", "66.33"),
            "K=10": ("6.691", "6.562", "11.81", "11.91", "68.71"),
            "K=15": ("6.715", "6.617", "11.85", "11.92", "68.70"),
            "d=2": ("5.959", "5.865", "10.91", "10.86", "70.25"),
            "d=4": ("5.878", "5.765", "9.92", "9.79", "72.81"),
            "d=6": ("5.911", "5.805", "9.95", "9.79", "72.81"),
            "K*=5": ("8.451", "8.369", "12.91", "12.86", "68.86"),
            "K*=10": ("8.359", "8.251", "11.55", "11.97", "69.10"),
            "K*=25": ("8.369", "8.286", "11.57", "11.97", "69.06"),
        },
        ("K=10", "d=4", "K*=10"),  # K*=10 only, not its tie 11.97 with K*=25
    ),
    "table5_ablation_ssl": PublishedTable(
        5,
        ("joint", "mesh", "add_avg", "coverage", "intersection_mean", "intersection_std"),
        {
            "w/o semi": ("9.92", "9.79", "72.81", "12.1", "8.3±10.5"),
            "w/ semi": ("8.74", "8.86", "81.37", "19.2", "3.5±1.8"),
            "w/o L_Cham": ("8.53", "8.48", "80.11", "13.1", "6.9±6.2"),
            "w/o L_SDF": ("8.61", "8.59", "80.90", "14.7", "5.5±6.0"),
            "w/o L_cont": ("9.28", "9.19", "75.92", "13.9", "4.8±3.1"),
            "w/o L_SSIM": ("9.71", "9.57", "73.33", "16.3", "3.7±2.6"),
        },
        ("w/ semi",),  # although w/o L_Cham's hand errors are lower
    ),
}

# Numbers the paper gives in its text, not in a table, as (table, row, column, printed): Sec. 5.2's mean
# joint end-point error of Perturbed ContactPose before refinement, shown in Table 1's "before refinement" row.
TEXT_VALUES: tuple[tuple[str, str, str, str], ...] = (("table1_contactpose", "before refinement", "perturbed_joint", "82.947"),)
PERTURBED_CONTACTPOSE_INITIAL_JOINT_MM = float(TEXT_VALUES[0][3])


def _entries() -> tuple[Published, ...]:
    out: list[Published] = []
    for table, t in PUBLISHED_TABLES.items():
        columns = t.columns
        for row, cells in t.grid.items():
            cells = list(cells)
            if columns[-2:] == ("intersection_mean", "intersection_std"):
                inter = cells.pop()
                cells += inter.split("±") if inter != "-" else ["-", "-"]
            assert len(cells) == len(columns), (table, row)
            bold = row in t.bold
            out += [Published(table, row, c, float(x), x, bold) for c, x in zip(columns, cells) if x != "-"]
    return tuple(out) + tuple(Published(table, row, c, float(t), t) for table, row, c, t in TEXT_VALUES)


PUBLISHED: tuple[Published, ...] = _entries()


def _check(table: str) -> str:
    if table not in PUBLISHED_TABLES:
        raise KeyError(f"unknown table {table!r}; published tables: {', '.join(PUBLISHED_TABLES)}")
    return table


def published(table: str) -> pd.DataFrame:
    """One table: index ``row`` (the paper's order), its `PublishedTable.columns`, NaN where the paper has "-"."""
    t = PUBLISHED_TABLES[_check(table)]
    rows = list(dict.fromkeys([*t.grid, *(row for name, row, _, _ in TEXT_VALUES if name == table)]))
    df = pd.DataFrame(math.nan, index=pd.Index(rows, name="row"), columns=list(t.columns), dtype=float)
    for p in PUBLISHED:
        if p.table == table:
            df.at[p.row, p.column] = p.value
    return df


def lookup(table: str, row: str | None, column: str) -> Published | None:
    """The paper's number at (`row`, `column`) of `table`, or None where it prints none."""
    return next((p for p in PUBLISHED if p.table == table and p.row == row and p.column == column), None)


UNITS: dict[str, str] = {
    "joint": "mm",
    "mesh": "mm",
    "add": "%",
    "coverage": "%",
    "intersection": "cm³",
}


def unit(column: str) -> str:
    """The unit of a column: mm, % or cm³."""
    for key, u in UNITS.items():
        if column.endswith(key) or f"{key}_" in column or column.startswith(key):
            return u
    raise KeyError(f"no unit for column {column!r}")


def better(column: str) -> str:
    """``"min"`` when lower is better (hand errors, intersection volume), ``"max"`` otherwise (ADD, coverage)."""
    return "max" if unit(column) == "%" else "min"
